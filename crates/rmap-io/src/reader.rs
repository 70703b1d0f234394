use std::fs::File;
use std::io::{BufRead, BufReader};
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
}

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions { format: None, strict: false, chunk_size: 1 << 16, scans: None }
    }
}

/// Things a reader noticed that do not stop it (a header that under-declares its records, a
/// unit converted, a layout guessed). The binary prints each as one `rmap: warning:` line.
///
/// Shared by the backends of one [`Reader`] (cloned contexts push into the same list).
#[derive(Debug, Clone, Default)]
pub(crate) struct Warnings(Arc<Mutex<Vec<String>>>);

// Until every backend warns, some builds use only part of this.
#[allow(dead_code)]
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
    /// The sensor origin in the world frame (metres).
    pub origin: Point3,
    /// The sensor pose (sensor → world) when the format carries one.
    pub pose: Option<Pose>,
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
    #[allow(dead_code)]
    pub(crate) fn warn(&self, msg: impl std::fmt::Display) {
        self.warnings.push(format!("{}: {msg}", self.name));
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
        match self {
            Input::Path(p) => Ok(Box::new(BufReader::with_capacity(1 << 20, open(&p, ctx)?))),
            Input::Stream(s) => Ok(s),
        }
    }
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
    points: u64,
    warnings: Warnings,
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
        if !path.exists() {
            return Err(Error::io(&name, std::io::Error::from(std::io::ErrorKind::NotFound)));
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
        Ok(Reader {
            backend,
            format,
            name,
            chunk_size: opts.chunk_size.max(1),
            skipped: 0,
            points: 0,
            warnings,
        })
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
        self.backend.scans()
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

    /// Replace `chunk`'s contents with the next batch of points (world frame).
    /// Returns `false` at the end of the input.
    pub fn read_chunk(&mut self, chunk: &mut Chunk) -> Result<bool> {
        chunk.points.clear();
        chunk.skipped = 0;
        loop {
            let before = chunk.skipped;
            if !self.backend.read_chunk(chunk, self.chunk_size)? {
                return Ok(false);
            }
            self.skipped += chunk.skipped - before;
            // A batch of only non-finite points: read on, its count carried in `chunk.skipped`.
            if chunk.points.is_empty() && chunk.skipped > 0 {
                continue;
            }
            break;
        }
        self.points += chunk.points.len() as u64;
        let pose = self.backend.scans().get(chunk.scan).and_then(|s| s.pose);
        if let Some(pose) = pose.filter(|_| !self.backend.points_in_world_frame()) {
            for p in &mut chunk.points {
                *p = pose * *p;
            }
        }
        Ok(true)
    }

    /// The input as whole scans, one at a time.
    pub fn scans_iter(self) -> ScanIter {
        ScanIter { reader: self, pending: None, done: false }
    }
}

/// Iterator over the whole scans of a [`Reader`]; see [`Reader::scans_iter`].
pub struct ScanIter {
    reader: Reader,
    pending: Option<Chunk>,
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
            let mut chunk = Chunk::default();
            match self.reader.read_chunk(&mut chunk) {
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
        });
        Scan { info, points: chunk.points, skipped: chunk.skipped }
    }
}

/// Read a whole input into memory as scans (a convenience for small inputs and tests).
pub fn read_all(path: impl AsRef<Path>, opts: &ReadOptions) -> Result<Vec<Scan>> {
    Reader::from_path(path, opts)?.scans_iter().collect()
}
