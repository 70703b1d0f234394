use std::fs::File;
use std::io::{BufRead, BufReader, Read, Seek, SeekFrom};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use rmap_geom::{Point3, Pose};

use crate::{Error, Format, Location, Result};

/// How to read an input.
#[derive(Debug, Clone)]
pub struct ReadOptions {
    /// The format; `None` tells it from the path.
    pub format: Option<Format>,
    /// Make a non-finite point an error instead of dropping and counting it.
    pub strict: bool,
    /// The most points one [`Chunk`] holds (memory is bounded by this when streaming).
    pub chunk_size: usize,
    /// For scan folders: read only the scans whose number lies in this range.
    pub scans: Option<Range<usize>>,
    /// The record layout of raw `.bin` files; `None` guesses it (KITTI's 4 floats, or
    /// nuScenes' 5 for `*.pcd.bin`) and checks the guess where it can.
    pub bin_layout: Option<BinLayout>,
    /// LAS: keep the file's units instead of converting feet to metres.
    pub keep_units: bool,
    /// Keep each point's line or byte offset in [`Chunk::locations`]. Off by default: the
    /// callers that report a point by its place re-read the input with it on the error path.
    pub locate: bool,
    /// Place the scans by these poses instead of the input's own (`--poses`): each scan's
    /// points are taken as the format stores them (its sensor frame) and moved by its pose;
    /// its origin is the pose's translation. See [`crate::pair_inputs`].
    pub poses: Option<crate::ScanPoses>,
}

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions {
            format: None,
            strict: false,
            chunk_size: 1 << 16,
            scans: None,
            bin_layout: None,
            keep_units: false,
            locate: false,
            poses: None,
        }
    }
}

/// The record layout of a raw binary point file: `floats` little-endian float32 values a
/// point, x, y, z at the given positions (KITTI: 4 floats, x y z reflectance).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BinLayout {
    /// Float32 values in one record.
    pub floats: usize,
    /// The positions of x, y and z in a record.
    pub xyz: [usize; 3],
}

impl BinLayout {
    /// KITTI Velodyne: x y z reflectance.
    pub const KITTI: BinLayout = BinLayout { floats: 4, xyz: [0, 1, 2] };
    /// nuScenes `*.pcd.bin`: x y z intensity ring.
    pub const NUSCENES: BinLayout = BinLayout { floats: 5, xyz: [0, 1, 2] };
    /// mmdetection3d ScanNet / SUN RGB-D: x y z r g b.
    pub const XYZRGB: BinLayout = BinLayout { floats: 6, xyz: [0, 1, 2] };

    /// `floats` values a record, x, y, z first.
    pub fn leading_xyz(floats: usize) -> Option<BinLayout> {
        (3..=MAX_BIN_FLOATS).contains(&floats).then_some(BinLayout { floats, xyz: [0, 1, 2] })
    }

    /// Bytes in one record.
    pub fn record_bytes(self) -> usize {
        self.floats * 4
    }

    /// Parse `f32xN` (x, y, z first), e.g. `f32x5`.
    pub fn parse_layout(s: &str) -> std::result::Result<BinLayout, String> {
        let n = s.trim().strip_prefix("f32x").and_then(|n| n.parse::<usize>().ok());
        n.and_then(BinLayout::leading_xyz).ok_or_else(|| {
            format!("{s:?} is not a layout: f32xN with N from 3 to {MAX_BIN_FLOATS}, e.g. f32x4 (KITTI), f32x5 (nuScenes), f32x6 (x y z r g b)")
        })
    }

    /// Parse a field list such as `x,y,z,_,_` or `intensity,x,y,z`: one name per float32
    /// of a record; x, y and z must each appear once, the other names are ignored.
    pub fn parse_fields(s: &str) -> std::result::Result<BinLayout, String> {
        let names: Vec<&str> = s.split(',').map(str::trim).collect();
        if !(3..=MAX_BIN_FLOATS).contains(&names.len()) {
            return Err(format!(
                "{s:?}: a record holds 3 to {MAX_BIN_FLOATS} fields, not {}",
                names.len()
            ));
        }
        let mut xyz = [0; 3];
        for (k, axis) in ["x", "y", "z"].into_iter().enumerate() {
            let at: Vec<usize> = (0..names.len()).filter(|&i| names[i] == axis).collect();
            match at[..] {
                [i] => xyz[k] = i,
                [] => return Err(format!("{s:?} has no field {axis:?}")),
                _ => return Err(format!("{s:?} names {axis:?} twice")),
            }
        }
        Ok(BinLayout { floats: names.len(), xyz })
    }
}

impl std::fmt::Display for BinLayout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.xyz == [0, 1, 2] {
            return write!(f, "f32x{}", self.floats);
        }
        let names: Vec<&str> = (0..self.floats)
            .map(|i| match self.xyz.iter().position(|&a| a == i) {
                Some(0) => "x",
                Some(1) => "y",
                Some(2) => "z",
                _ => "_",
            })
            .collect();
        f.write_str(&names.join(","))
    }
}

/// The most float32 values a raw binary record may hold.
const MAX_BIN_FLOATS: usize = 64;

/// Things a reader noticed that do not stop it (a header that under-declares its records, a
/// unit converted, a layout guessed). The binary prints each as one `rmap: warning:` line.
///
/// Shared by the backends of one [`Reader`] (cloned contexts push into the same list).
#[derive(Debug, Clone, Default)]
pub(crate) struct Warnings(Arc<Mutex<Vec<String>>>);

impl Warnings {
    pub(crate) fn push(&self, msg: String) {
        if let Ok(mut w) = self.0.lock() {
            w.push(msg);
        }
    }

    fn take(&self) -> Vec<String> {
        self.0.lock().map(|mut w| std::mem::take(&mut *w)).unwrap_or_default()
    }
}

/// One scan of an input: its name, and where its sensor was.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanInfo {
    /// Position of the scan in the input (0-based).
    pub index: usize,
    /// The scan's name (file name, node id, ...).
    pub name: String,
    /// The sensor origin in the world frame (metres); `(0,0,0)` when not
    /// [`ScanInfo::origin_known`].
    pub origin: Point3,
    /// The sensor pose (sensor → world) when the format carries one.
    pub pose: Option<Pose>,
    /// Whether `origin` is where the sensor really stood: stored in the file (PCD
    /// VIEWPOINT, a PLY `comment sensor_origin`), given by a pose (3DTK, graphs), or fixed
    /// by the format (KITTI and 3DTK scans are in the sensor's own frame). `false` for
    /// LAS, plain XYZ text and PLY/PCD without one: casting rays from `(0,0,0)` would
    /// then be a guess (`rmap insert` asks for `--origin` or `--no-rays`).
    pub origin_known: bool,
}

impl ScanInfo {
    /// One scan of a single-file input whose sensor origin the file does not give.
    pub(crate) fn unknown_origin(name: &str) -> ScanInfo {
        ScanInfo {
            index: 0,
            name: name.to_owned(),
            origin: Point3::origin(),
            pose: None,
            origin_known: false,
        }
    }
}

/// A batch of points of one scan, in the world frame.
#[derive(Debug, Clone, Default)]
pub struct Chunk {
    /// Index of the scan (into [`Reader::scans`]) the points belong to.
    pub scan: usize,
    /// The finite points, in metres, world frame.
    pub points: Vec<Point3>,
    /// Points dropped from this batch as non-finite.
    pub skipped: u64,
    /// With [`ReadOptions::locate`]: where each of `points` is in the input, in order
    /// ([`Location::None`] where the backend cannot tell, e.g. a compressed body).
    pub locations: Option<Vec<Location>>,
}

impl Chunk {
    /// Keep a finite point; drop and count a non-finite one (an error under `strict`).
    #[inline]
    pub(crate) fn push(
        &mut self,
        p: Point3,
        ctx: &Ctx,
        at: impl FnOnce() -> Location,
    ) -> Result<()> {
        if p.x.is_finite() && p.y.is_finite() && p.z.is_finite() {
            self.points.push(p);
            if let Some(l) = &mut self.locations {
                l.push(at());
            }
        } else if ctx.strict {
            return Err(
                ctx.invalid(at(), "non-finite coordinate (NaN or Inf) rejected by --strict")
            );
        } else {
            self.skipped += 1;
        }
        Ok(())
    }
}

/// A whole scan: its info and its points in the world frame.
#[derive(Debug, Clone)]
pub struct Scan {
    /// Name, origin and pose.
    pub info: ScanInfo,
    /// Finite points, metres, world frame.
    pub points: Vec<Point3>,
    /// Non-finite points dropped.
    pub skipped: u64,
}

/// What a backend knows about its input beyond the points, for `rmap stats`.
pub type Details = Vec<(String, String)>;

/// The context every backend reports errors in.
#[derive(Debug, Clone)]
pub(crate) struct Ctx {
    /// The input's display name (its path, or `<stdin>`).
    pub name: String,
    /// See [`ReadOptions::strict`].
    pub strict: bool,
    /// Where the backend's warnings go (see [`Reader::take_warnings`]).
    pub warnings: Warnings,
}

impl Ctx {
    /// Note something the user should know, naming the input: `"{name}: {msg}"`.
    pub(crate) fn warn(&self, msg: impl std::fmt::Display) {
        self.warnings.push(format!("{}: {msg}", self.name));
    }

    /// A header that declares fewer records than the file holds: a warning naming both
    /// counts, or an error under `strict`.
    pub(crate) fn lying_header(&self, at: Location, msg: impl std::fmt::Display) -> Result<()> {
        if self.strict {
            return Err(self.invalid(at, format!("{msg} (rejected by --strict)")));
        }
        // `at` prints as ": line 7"; the warning reads "name: line 7: msg".
        match at {
            Location::None => self.warn(msg),
            _ => self.warn(format!("{}: {msg}", at.to_string().trim_start_matches(": "))),
        }
        Ok(())
    }

    pub(crate) fn invalid(&self, at: Location, msg: impl Into<String>) -> Error {
        Error::invalid(&self.name, at, msg)
    }

    pub(crate) fn io(&self, err: std::io::Error) -> Error {
        Error::io(&self.name, err)
    }
}

/// The input a backend reads: a path (files and folders) or a stream (stdin).
pub(crate) enum Input {
    Path(PathBuf),
    Stream(Box<dyn BufRead + Send>),
}

impl Input {
    /// The input as a buffered byte stream.
    pub(crate) fn into_read(self, ctx: &Ctx) -> Result<Box<dyn BufRead + Send>> {
        self.into_read_buffered(ctx, 1 << 20)
    }

    /// [`Input::into_read`] with a file's buffer of `capacity` bytes (a stream keeps its own).
    pub(crate) fn into_read_buffered(
        self,
        ctx: &Ctx,
        capacity: usize,
    ) -> Result<Box<dyn BufRead + Send>> {
        match self {
            Input::Path(p) => Ok(Box::new(BufReader::with_capacity(capacity, open(&p, ctx)?))),
            Input::Stream(s) => Ok(s),
        }
    }

    /// The input as a seekable file, for formats read in more than one pass (graphs, LAS):
    /// a regular file is opened; a stream, or a path that is a pipe or device (`<(...)`, a
    /// FIFO: it can neither seek nor tell its length), is copied to a temporary file in the
    /// system's temporary folder (`TMPDIR`), unlinked at once, so memory stays bounded and
    /// nothing is left behind, even by a killed run.
    pub(crate) fn into_file(self, ctx: &Ctx) -> Result<File> {
        let mut stream: Box<dyn Read + Send> = match self {
            Input::Path(p) if is_regular_file(&p) => return open(&p, ctx),
            // A missing path is opened too, so that its error is the one `open` gives.
            Input::Path(p) => Box::new(open(&p, ctx)?),
            Input::Stream(s) => Box::new(s),
        };
        let dir = std::env::temp_dir();
        let why = |e: std::io::Error| {
            let msg = format!("copying to a temporary file in {}: {e}", dir.display());
            ctx.io(std::io::Error::new(e.kind(), msg))
        };
        let mut file = tempfile::Builder::new()
            .prefix(".rmap-tmp-")
            .tempfile_in(&dir)
            .map_err(why)?
            .into_file();
        std::io::copy(&mut stream, &mut file).map_err(why)?;
        file.seek(SeekFrom::Start(0)).map_err(why)?;
        Ok(file)
    }
}

/// Why a path cannot be read, in words that tell a missing file from a broken or looping
/// symbolic link (`io::ErrorKind::NotFound` alone prints "entity not found" for all three).
fn describe_missing(path: &Path, err: std::io::Error) -> std::io::Error {
    let is_link = std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_symlink());
    let msg = match err.kind() {
        std::io::ErrorKind::NotFound if is_link => {
            "broken symbolic link (its target does not exist)".to_owned()
        }
        std::io::ErrorKind::NotFound => "no such file or directory".to_owned(),
        // ELOOP has no stable ErrorKind: the system's text, without "(os error 40)".
        _ => {
            let text = err.to_string();
            let text = text.split(" (os error").next().unwrap_or(&text).to_owned();
            let mut text = text.chars();
            let first = text.next().map(|c| c.to_lowercase().to_string()).unwrap_or_default();
            let text = first + text.as_str();
            if is_link { format!("{text} (a symlink loop?)") } else { text }
        }
    };
    std::io::Error::new(err.kind(), msg)
}

/// The first `n` bytes of the regular file at `path` (fewer if it is shorter), to tell its
/// format by: `None` for anything else — a pipe (`<(...)`, a FIFO), a device, a folder —
/// or a file that cannot be read. A pipe is never read here: bytes taken from it to look at
/// would be gone for the reader that comes next, which would then read the input without
/// its first line or with a cut number.
///
/// ```
/// let dir = std::env::temp_dir().join(format!("rmap-doc-head-{}", std::process::id()));
/// std::fs::create_dir_all(&dir).unwrap();
/// let f = dir.join("a.xyz");
/// std::fs::write(&f, "1 2 3\n").unwrap();
/// assert_eq!(rmap_io::file_head(&f, 3).as_deref(), Some(&b"1 2"[..]));
/// assert_eq!(rmap_io::file_head(&f, 99).as_deref(), Some(&b"1 2 3\n"[..]));
/// assert_eq!(rmap_io::file_head(&dir, 3), None);
/// assert_eq!(rmap_io::file_head(&dir.join("missing"), 3), None);
/// std::fs::remove_dir_all(&dir).unwrap();
/// ```
pub fn file_head(path: &Path, n: usize) -> Option<Vec<u8>> {
    // Asked of the name, before any open: opening a named pipe waits for its writer, and a
    // reader that closes it unread can make the writer fail.
    if !is_regular_file(path) {
        return None;
    }
    let file = File::open(path).ok()?;
    let mut head = Vec::with_capacity(n);
    file.take(n as u64).read_to_end(&mut head).ok()?;
    Some(head)
}

/// Whether `path` names a regular file (a link followed): not a pipe, a device or a folder.
pub(crate) fn is_regular_file(path: &Path) -> bool {
    std::fs::metadata(path).is_ok_and(|m| m.is_file())
}

/// Open a file for reading, naming it in the error.
pub(crate) fn open(path: &Path, ctx: &Ctx) -> Result<File> {
    File::open(path).map_err(|e| ctx.io(e))
}

/// One format's reader. Private: [`Reader`] is the one public face of all of them.
pub(crate) trait Backend: Send {
    /// Append up to `max` points of ONE scan to `chunk` (in that scan's sensor frame, or
    /// the world frame when [`Backend::points_in_world_frame`]; right-handed metres) and set
    /// `chunk.scan`. `Ok(false)` at the end of the input.
    /// A scan may span several chunks; chunks come in scan order.
    fn read_chunk(&mut self, chunk: &mut Chunk, max: usize) -> Result<bool>;
    /// The scans met so far (all of them once the input is exhausted).
    fn scans(&self) -> &[ScanInfo];
    /// Format details for `rmap stats`.
    fn details(&self) -> Details;
    /// True when `read_chunk` already yields world-frame points, the pose only telling
    /// where the sensor stood (PCD's VIEWPOINT): the reader then leaves them as they are.
    fn points_in_world_frame(&self) -> bool {
        false
    }
    /// True when the backend applies [`ReadOptions::scans`] itself (graphs, scan folders);
    /// otherwise the input is one scan, numbered 0, and the reader applies the range.
    fn applies_scan_range(&self) -> bool {
        false
    }
    /// How many scans the input holds before [`ReadOptions::scans`] picks some, when
    /// known (for saying that a range selects none of them).
    fn scans_in_input(&self) -> Option<usize> {
        None
    }
    /// How many scans will be read, when known before reading: 1 for a single-scan
    /// input (the default for backends that do not pick scans themselves).
    fn scans_known(&self) -> Option<usize> {
        (!self.applies_scan_range()).then_some(1)
    }
    /// At most how many more points the scan being read holds, when the input tells
    /// (a raw binary file by its size): [`ScanIter`] reads them into one buffer of that size.
    fn points_ahead(&self) -> Option<usize> {
        None
    }
}

/// Reads any supported point-cloud input, in chunks, in the world frame.
///
/// ```no_run
/// use rmap_io::{Chunk, ReadOptions, Reader};
/// let mut reader = Reader::from_path("scan.ply", &ReadOptions::default())?;
/// let mut chunk = Chunk::default();
/// let mut n = 0;
/// while reader.read_chunk(&mut chunk)? {
///     n += chunk.points.len();
/// }
/// println!("{n} points in {} scans", reader.scans().len());
/// # Ok::<(), rmap_io::Error>(())
/// ```
pub struct Reader {
    backend: Box<dyn Backend>,
    format: Format,
    name: String,
    chunk_size: usize,
    skipped: u64,
    /// `skipped` by scan index, so that a folder's warning can name its files.
    skipped_by_scan: Vec<u64>,
    points: u64,
    warnings: Warnings,
    /// `ReadOptions::scans`, to say when it selects nothing.
    range: Option<Range<usize>>,
    /// The range excludes the one scan of a single-scan input: nothing is read.
    excluded: bool,
    locate: bool,
    /// `ReadOptions::poses`, and the scans with those poses in place of the backend's.
    poses: Option<crate::ScanPoses>,
    posed: Vec<ScanInfo>,
    /// Whether the warning that `--poses` replaces the input's own poses was given.
    replaced_warned: bool,
}

impl Reader {
    /// Open a file or scan folder; `-` reads standard input (the format then comes from
    /// `opts.format`, or defaults to plain XYZ text).
    pub fn from_path(path: impl AsRef<Path>, opts: &ReadOptions) -> Result<Reader> {
        let path = path.as_ref();
        if path == Path::new("-") {
            let stdin: Box<dyn BufRead + Send> =
                Box::new(BufReader::with_capacity(1 << 20, std::io::stdin()));
            return Reader::new(stdin, "<stdin>", opts.format.unwrap_or(Format::Xyz), opts);
        }
        let name = path.display().to_string();
        if let Err(e) = std::fs::metadata(path) {
            return Err(Error::io(&name, describe_missing(path, e)));
        }
        let format = match opts.format {
            Some(f) => f,
            None => Format::from_path(path)?,
        };
        Reader::open(Input::Path(path.to_owned()), name, format, opts)
    }

    /// Read a stream in a given format; `name` is used in errors.
    ///
    /// Folder formats (uos, riegl_txt) need a path and are rejected here.
    pub fn new(
        read: impl BufRead + Send + 'static,
        name: &str,
        format: Format,
        opts: &ReadOptions,
    ) -> Result<Reader> {
        Reader::open(Input::Stream(Box::new(read)), name.to_owned(), format, opts)
    }

    fn open(input: Input, name: String, format: Format, opts: &ReadOptions) -> Result<Reader> {
        let warnings = Warnings::default();
        let ctx = Ctx { name: name.clone(), strict: opts.strict, warnings: warnings.clone() };
        let backend = crate::backends::open(format, input, ctx, opts)?;
        let excluded =
            !backend.applies_scan_range() && opts.scans.as_ref().is_some_and(|r| !r.contains(&0));
        let mut reader = Reader {
            backend,
            format,
            name,
            chunk_size: opts.chunk_size.max(1),
            skipped: 0,
            skipped_by_scan: Vec::new(),
            points: 0,
            warnings,
            range: opts.scans.clone(),
            excluded,
            locate: opts.locate,
            poses: opts.poses.clone(),
            posed: Vec::new(),
            replaced_warned: false,
        };
        reader.sync_poses()?;
        Ok(reader)
    }

    /// With [`ReadOptions::poses`]: give the scans the backend has met since the last call
    /// their poses from the trajectory.
    fn sync_poses(&mut self) -> Result<()> {
        let Some(poses) = &self.poses else { return Ok(()) };
        let met = self.backend.scans();
        for info in &met[self.posed.len()..] {
            let k = self.posed.len();
            let pose = poses.pose(k, &info.name)?;
            // The input's own pose, or an origin other than its sensor frame's, is replaced.
            let own = info.pose.is_some() || (info.origin_known && info.origin != Point3::origin());
            if own && !self.replaced_warned {
                self.replaced_warned = true;
                let scan =
                    if info.name == self.name { String::new() } else { format!("{}: ", info.name) };
                self.warnings.push(format!(
                    "{}: {scan}--poses replaces the pose the input gives (for every scan of it)",
                    self.name
                ));
            }
            self.posed.push(ScanInfo {
                origin: pose.translation.vector.into(),
                pose: Some(pose),
                origin_known: true,
                ..info.clone()
            });
        }
        Ok(())
    }

    /// How many scans the input holds, when its reader knows before reading them (a
    /// single-scan file, a folder's listed files, a `.graph`'s nodes).
    pub fn scans_known(&self) -> Option<usize> {
        if self.excluded { Some(0) } else { self.backend.scans_known() }
    }

    /// The format being read.
    pub fn format(&self) -> Format {
        self.format
    }

    /// The input's display name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The scans met so far (all once [`Reader::read_chunk`] has returned `false`).
    pub fn scans(&self) -> &[ScanInfo] {
        if self.excluded {
            &[]
        } else if self.poses.is_some() {
            &self.posed
        } else {
            self.backend.scans()
        }
    }

    /// Format details (header fields, encodings, scale and offset...).
    pub fn details(&self) -> Details {
        self.backend.details()
    }

    /// The warnings noticed since the last call, each one line naming the input (a header
    /// that declares fewer records than the file holds, a unit converted to metres, a record
    /// layout guessed). Callers print them; the reader never writes to stderr itself.
    pub fn take_warnings(&mut self) -> Vec<String> {
        self.warnings.take()
    }

    /// Finite points returned so far.
    pub fn points_read(&self) -> u64 {
        self.points
    }

    /// Non-finite points dropped so far.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Non-finite points dropped so far, by scan: `(scan name, count)` for each scan that
    /// dropped any, in scan order. A folder's files are its scans, so this names them.
    pub fn skipped_by_scan(&self) -> Vec<(&str, u64)> {
        let scans = self.scans();
        let name = |i: usize| scans.get(i).map_or(self.name.as_str(), |s| s.name.as_str());
        let by_scan = self.skipped_by_scan.iter().enumerate();
        by_scan.filter(|&(_, &k)| k > 0).map(|(i, &k)| (name(i), k)).collect()
    }

    /// Why the input gave no finite point, once [`Reader::read_chunk`] has returned
    /// `false`: one line naming the input (`"x.xyz: no finite points (3 non-finite
    /// dropped)"`, or that `--scan-range` selects none of its scans). `None` when it gave points.
    ///
    /// Commands that build something from the points make this an error; `rmap stats`
    /// prints it as a warning.
    pub fn no_points_reason(&self) -> Option<String> {
        if self.points > 0 {
            return None;
        }
        let name = &self.name;
        if let Some(r) = &self.range
            && self.scans().is_empty()
        {
            let total = self.backend.scans_in_input().unwrap_or(self.backend.scans().len());
            return Some(format!(
                "--scan-range {}..{} selects no scan of {name} (it has {total})",
                r.start, r.end
            ));
        }
        Some(match self.skipped {
            0 => format!("{name}: no points"),
            k => format!("{name}: no finite points ({k} non-finite dropped)"),
        })
    }

    /// Replace `chunk`'s contents with the next batch of points (world frame).
    /// Returns `false` at the end of the input.
    pub fn read_chunk(&mut self, chunk: &mut Chunk) -> Result<bool> {
        self.read_chunk_of(chunk, self.chunk_size)
    }

    /// [`Reader::read_chunk`] of at most `max` points.
    fn read_chunk_of(&mut self, chunk: &mut Chunk, max: usize) -> Result<bool> {
        chunk.points.clear();
        chunk.skipped = 0;
        if self.excluded {
            return Ok(false);
        }
        match (&mut chunk.locations, self.locate) {
            (Some(l), true) => l.clear(),
            (l, true) => *l = Some(Vec::new()),
            (l, false) => *l = None,
        }
        loop {
            // Every backend call starts from zero skipped, so that a backend can tell
            // "read something" by a non-empty chunk: a count carried over from the call
            // before looked like progress at the end of the input, and an input of only
            // non-finite points looped forever.
            let carried = std::mem::take(&mut chunk.skipped);
            let more = self.backend.read_chunk(chunk, max);
            let now = chunk.skipped;
            chunk.skipped += carried;
            self.skipped += now;
            if now > 0 {
                if self.skipped_by_scan.len() <= chunk.scan {
                    self.skipped_by_scan.resize(chunk.scan + 1, 0);
                }
                self.skipped_by_scan[chunk.scan] += now;
            }
            if !more? {
                return Ok(false);
            }
            // A batch of only non-finite points: read on, its count carried in `chunk.skipped`.
            if chunk.points.is_empty() && now > 0 {
                continue;
            }
            break;
        }
        self.points += chunk.points.len() as u64;
        // Poses from `--poses` move the points as the backend gives them (every backend
        // leaves them unposed then); the backend's own only when it has not applied them.
        let pose = if self.poses.is_some() {
            self.sync_poses()?;
            self.posed.get(chunk.scan).and_then(|s| s.pose)
        } else {
            let own = self.backend.scans().get(chunk.scan).and_then(|s| s.pose);
            own.filter(|_| !self.backend.points_in_world_frame())
        };
        if let Some(pose) = pose {
            for p in &mut chunk.points {
                *p = pose * *p;
            }
        }
        Ok(true)
    }

    /// The input as whole scans, one at a time.
    pub fn scans_iter(self) -> ScanIter {
        ScanIter { reader: self, pending: None, spare: Vec::new(), done: false }
    }
}

/// Iterator over the whole scans of a [`Reader`]; see [`Reader::scans_iter`].
pub struct ScanIter {
    reader: Reader,
    pending: Option<Chunk>,
    /// A chunk buffer emptied into a scan, for the next chunk.
    spare: Vec<Point3>,
    done: bool,
}

impl ScanIter {
    /// The reader underneath (for its scan list and details).
    pub fn reader(&self) -> &Reader {
        &self.reader
    }

    /// See [`Reader::take_warnings`].
    pub fn take_warnings(&mut self) -> Vec<String> {
        self.reader.take_warnings()
    }
}

impl Iterator for ScanIter {
    type Item = Result<Scan>;

    fn next(&mut self) -> Option<Result<Scan>> {
        if self.done {
            return None;
        }
        let mut scan: Option<Scan> = self.pending.take().map(|c| self.start(c));
        loop {
            let mut chunk = Chunk { points: std::mem::take(&mut self.spare), ..Chunk::default() };
            let mut max = self.reader.chunk_size;
            // A scan's first chunk becomes its buffer: where the input says how many points
            // are left, they are read in one go into a buffer of that size (neither grown
            // nor copied; a failed reservation only leaves the buffer to grow).
            if scan.is_none()
                && !self.reader.excluded
                && let Some(n) = self.reader.backend.points_ahead()
                && chunk.points.try_reserve_exact(n).is_ok()
            {
                max = max.max(n);
            }
            match self.reader.read_chunk_of(&mut chunk, max) {
                Err(e) => {
                    self.done = true;
                    return Some(Err(e));
                }
                Ok(false) => {
                    self.done = true;
                    // Non-finite points after the last finite one.
                    if let Some(s) = &mut scan {
                        s.skipped += chunk.skipped;
                    }
                    return scan.map(Ok);
                }
                Ok(true) => match &mut scan {
                    None => scan = Some(self.start(chunk)),
                    Some(s) if s.info.index == chunk.scan => {
                        s.points.append(&mut chunk.points);
                        s.skipped += chunk.skipped;
                        self.spare = chunk.points;
                    }
                    Some(_) => {
                        self.pending = Some(chunk);
                        return scan.map(Ok);
                    }
                },
            }
        }
    }
}

impl ScanIter {
    fn start(&self, chunk: Chunk) -> Scan {
        let info = self.reader.scans().get(chunk.scan).cloned().unwrap_or_else(|| ScanInfo {
            index: chunk.scan,
            name: self.reader.name().to_owned(),
            origin: Point3::origin(),
            pose: None,
            origin_known: false,
        });
        Scan { info, points: chunk.points, skipped: chunk.skipped }
    }
}

/// Where point `index` (0-based, among the finite points) of scan `scan` (an index into
/// [`Reader::scans`]) lies in the input: the input is read again with
/// [`ReadOptions::locate`], so this costs a second read and belongs on error paths.
/// `None` for stdin (it cannot be read twice), past the end, or where the backend cannot tell.
pub fn locate_point(
    path: impl AsRef<Path>,
    opts: &ReadOptions,
    scan: usize,
    index: usize,
) -> Result<Option<Location>> {
    let path = path.as_ref();
    if path == Path::new("-") {
        return Ok(None);
    }
    let opts = ReadOptions { locate: true, ..opts.clone() };
    let mut reader = Reader::from_path(path, &opts)?;
    let mut chunk = Chunk::default();
    let mut seen = 0usize;
    while reader.read_chunk(&mut chunk)? {
        if chunk.scan != scan {
            continue;
        }
        let n = chunk.points.len();
        if index < seen + n {
            let at = chunk.locations.as_ref().and_then(|l| l.get(index - seen).copied());
            return Ok(at.filter(|l| *l != Location::None));
        }
        seen += n;
    }
    Ok(None)
}

/// Read a whole input into memory as scans (a convenience for small inputs and tests).
pub fn read_all(path: impl AsRef<Path>, opts: &ReadOptions) -> Result<Vec<Scan>> {
    Reader::from_path(path, opts)?.scans_iter().collect()
}

#[cfg(test)]
mod locate_tests {
    use super::*;

    #[test]
    fn points_are_located_by_line_after_skipped_ones() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.xyz");
        std::fs::write(&p, "# header\n1 2 3\nnan 0 0\n\n4 5 6\n7 8 9\n").unwrap();
        let opts = ReadOptions { chunk_size: 1, ..ReadOptions::default() };
        let at = |i| locate_point(&p, &opts, 0, i).unwrap();
        assert_eq!(at(0), Some(Location::Line(2)));
        assert_eq!(at(1), Some(Location::Line(5)));
        assert_eq!(at(2), Some(Location::Line(6)));
        assert_eq!(at(3), None);
        // Off by default: no locations kept.
        let mut r = Reader::from_path(&p, &ReadOptions::default()).unwrap();
        let mut c = Chunk::default();
        assert!(r.read_chunk(&mut c).unwrap());
        assert!(c.locations.is_none());
    }
}
