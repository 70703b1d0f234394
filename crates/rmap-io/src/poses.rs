//! Trajectories: pose files that place the scans of other inputs (`--poses`).
//!
//! Three formats, each a text file of one pose a line (docs/FORMATS.md states the frames):
//!
//! * TUM: `timestamp tx ty tz qx qy qz qw`, `#` comments; `world = R(q)·p + t`.
//! * KITTI odometry: 12 numbers, the row-major 3×4 `[R | t]` of `world = R·p + t` (camera
//!   frame); with a calibration, `Tr⁻¹ · P · Tr` (the pose in the velodyne frame).
//! * Stanford `.conf`: `bmesh FILE tx ty tz qx qy qz qw` (and `camera ...` lines, ignored);
//!   `world = R(q)ᵀ·p + t`, paired with the scans by file name.
//!
//! Parsing ([`parse_poses`], giving [`RawPose`]s as written) is kept apart from validation
//! ([`Trajectory::from_raw`]: finite numbers, a quaternion long enough to normalise, a
//! rotation block that is orthonormal within [`ORTHONORMAL_TOLERANCE`]).

use std::collections::HashMap;
use std::fmt;
use std::io::{BufReader, Write};
use std::path::Path;
use std::str::FromStr;
use std::sync::Arc;

use nalgebra::{Quaternion, Rotation3, UnitQuaternion};
use rmap_geom::{Matrix3, Pose, Vector3};

use crate::reader::{Ctx, Warnings};
use crate::text::Lines;
use crate::{Error, Format, Location, ReadOptions, Reader, Result};

/// The largest entry of `RᵀR − I` a KITTI rotation block (or a calibration's `Tr`) may
/// have: text written with 6 significant digits is within about 1e-6; a scaled matrix
/// (a similarity from monocular SLAM, scale 1.001 and up) is not a rigid pose.
pub const ORTHONORMAL_TOLERANCE: f64 = 1e-4;

/// The shortest quaternion that is normalised: below it the direction is mostly rounding
/// (and `0 0 0 0` is a placeholder, not a rotation).
pub const MIN_QUATERNION_NORM: f64 = 1e-3;

/// A pose file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PosesFormat {
    /// TUM RGB-D: `timestamp tx ty tz qx qy qz qw`.
    Tum,
    /// KITTI odometry: 12 numbers, row-major 3×4.
    Kitti,
    /// Stanford `.conf`: `bmesh FILE tx ty tz qx qy qz qw`.
    Conf,
}

impl PosesFormat {
    /// The format's name (`tum`, `kitti`, `conf`).
    pub fn name(self) -> &'static str {
        match self {
            PosesFormat::Tum => "tum",
            PosesFormat::Kitti => "kitti",
            PosesFormat::Conf => "conf",
        }
    }

    fn columns(self) -> usize {
        match self {
            PosesFormat::Tum => 8,
            PosesFormat::Kitti => 12,
            PosesFormat::Conf => 9,
        }
    }
}

impl fmt::Display for PosesFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for PosesFormat {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<PosesFormat, String> {
        match s.to_ascii_lowercase().as_str() {
            "tum" => Ok(PosesFormat::Tum),
            "kitti" => Ok(PosesFormat::Kitti),
            "conf" | "stanford" => Ok(PosesFormat::Conf),
            other => Err(format!("unknown poses format {other:?} (one of tum, kitti, conf)")),
        }
    }
}

/// What is wrong with a poses file (the message of [`Error::Poses`]).
#[non_exhaustive]
#[derive(Debug, Clone, PartialEq)]
pub enum PoseProblem {
    /// No pose line at all.
    Empty,
    /// The format could not be told from the first pose line.
    UnknownFormat {
        /// Fields on that line.
        found: usize,
    },
    /// A line with the wrong number of fields.
    Columns {
        /// The format.
        format: PosesFormat,
        /// Fields a line of it holds.
        expected: usize,
        /// Fields found.
        found: usize,
    },
    /// A field that is not a number.
    NotANumber {
        /// The field.
        field: String,
    },
    /// NaN or ±Inf.
    NonFinite,
    /// A quaternion too short to normalise.
    ShortQuaternion {
        /// Its norm.
        norm: f64,
    },
    /// A rotation block that is not orthonormal within [`ORTHONORMAL_TOLERANCE`].
    NotOrthonormal {
        /// The largest entry of `RᵀR − I`.
        deviation: f64,
    },
    /// A rotation block with a negative determinant (a reflection).
    Reflection,
    /// A `.conf` line that is neither `bmesh` nor `camera`.
    Keyword {
        /// Its first word.
        word: String,
    },
    /// A `.conf` naming one file twice.
    DuplicateFile {
        /// The file.
        file: String,
        /// The line of its first pose.
        first: u64,
    },
    /// A calibration file without a usable `Tr`.
    NoCalibration,
    /// Poses paired by order with a different number of scans.
    CountMismatch {
        /// Poses in the file.
        poses: usize,
        /// Scans in the inputs.
        scans: usize,
    },
    /// A scan the `.conf` has no line for.
    NoPoseFor {
        /// The scan's file name.
        scan: String,
    },
}

impl fmt::Display for PoseProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PoseProblem::Empty => f.write_str("no poses (empty file?)"),
            PoseProblem::UnknownFormat { found } => write!(
                f,
                "cannot tell the poses format from {found} fields (TUM has 8, KITTI 12, a .conf line starts with bmesh or camera); name it with --poses-format"
            ),
            PoseProblem::Columns { format, expected, found } => {
                write!(f, "{found} fields, a {format} pose has {expected}")
            }
            PoseProblem::NotANumber { field } => write!(f, "{field:?} is not a number"),
            PoseProblem::NonFinite => f.write_str("non-finite number (NaN or Inf) in a pose"),
            PoseProblem::ShortQuaternion { norm } => write!(
                f,
                "quaternion of norm {norm} (below {MIN_QUATERNION_NORM}) is no rotation"
            ),
            PoseProblem::NotOrthonormal { deviation } => write!(
                f,
                "rotation not orthonormal: RᵀR differs from I by {deviation:.3e} (tolerance {ORTHONORMAL_TOLERANCE:e}; a scaled pose?)"
            ),
            PoseProblem::Reflection => {
                f.write_str("rotation block has a negative determinant (a reflection)")
            }
            PoseProblem::Keyword { word } => {
                write!(f, "{word:?}: a .conf line starts with bmesh or camera")
            }
            PoseProblem::DuplicateFile { file, first } => {
                write!(f, "{file} has a pose already (line {first})")
            }
            PoseProblem::NoCalibration => f.write_str(
                "no calibration: expected a line `Tr: ` (KITTI odometry calib.txt) or `Tr_velo_to_cam: ` with 12 numbers, or `R: ` (9) and `T: ` (3) lines",
            ),
            PoseProblem::CountMismatch { poses, scans } => {
                let s = if *scans == 1 { "" } else { "s" };
                write!(f, "{poses} poses for {scans} scan{s} in the inputs (they pair in order)")
            }
            PoseProblem::NoPoseFor { scan } => write!(f, "no bmesh line for scan {scan}"),
        }
    }
}

/// One pose as written in its file, before validation.
#[derive(Debug, Clone, PartialEq)]
pub enum RawPose {
    /// A TUM line.
    Tum {
        /// Seconds.
        timestamp: f64,
        /// Translation.
        t: [f64; 3],
        /// Quaternion `x y z w`, as written (not normalised).
        q: [f64; 4],
    },
    /// A KITTI line: row-major 3×4.
    Kitti {
        /// The 12 numbers.
        m: [f64; 12],
    },
    /// A `.conf` `bmesh` line.
    Conf {
        /// The scan file it places.
        file: String,
        /// Translation.
        t: [f64; 3],
        /// Quaternion `x y z w`, as written.
        q: [f64; 4],
    },
}

/// A [`RawPose`] and its line.
#[derive(Debug, Clone, PartialEq)]
pub struct RawRecord {
    /// 1-based line.
    pub line: u64,
    /// The pose as written.
    pub pose: RawPose,
}

/// One validated pose of a trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseRecord {
    /// 1-based line in the poses file.
    pub line: u64,
    /// The scan file it places (`.conf` only).
    pub file: Option<String>,
    /// The timestamp (TUM only).
    pub timestamp: Option<f64>,
    /// Sensor → world, rmap's frame.
    pub pose: Pose,
}

/// A validated poses file.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// The file's display name (for errors).
    pub source: String,
    /// Its format.
    pub format: PosesFormat,
    /// Its poses, in file order.
    pub poses: Vec<PoseRecord>,
}

fn poses_error(name: &str, at: Location, problem: PoseProblem) -> Error {
    Error::Poses { name: name.to_owned(), at, problem }
}

fn number(field: &str, name: &str, line: u64) -> Result<f64> {
    let v = field.parse::<f64>().map_err(|_| {
        poses_error(name, Location::Line(line), PoseProblem::NotANumber { field: field.to_owned() })
    })?;
    if !v.is_finite() {
        return Err(poses_error(name, Location::Line(line), PoseProblem::NonFinite));
    }
    Ok(v)
}

fn numbers<const N: usize>(fields: &[&str], name: &str, line: u64) -> Result<[f64; N]> {
    let mut v = [0.0; N];
    for (slot, f) in v.iter_mut().zip(fields) {
        *slot = number(f, name, line)?;
    }
    Ok(v)
}

/// The fields of a line: whitespace (or comma) separated, up to a `#` comment.
fn split_fields(line: &str) -> Vec<&str> {
    let line = line.split('#').next().unwrap_or("");
    line.split(|c: char| c.is_whitespace() || c == ',').filter(|f| !f.is_empty()).collect()
}

/// Tell the format from the first pose line's fields.
fn detect(fields: &[&str]) -> Option<PosesFormat> {
    match fields.first().copied() {
        Some("bmesh" | "camera") => Some(PosesFormat::Conf),
        _ => match fields.len() {
            8 => Some(PosesFormat::Tum),
            12 => Some(PosesFormat::Kitti),
            _ => None,
        },
    }
}

/// Parse a poses file's text as written (`format` `None`: told from its first pose line).
pub fn parse_poses(
    read: impl std::io::BufRead + Send + 'static,
    name: &str,
    format: Option<PosesFormat>,
) -> Result<(PosesFormat, Vec<RawRecord>)> {
    let ctx = Ctx { name: name.to_owned(), strict: true, warnings: Warnings::default() };
    let mut lines = Lines::new(Box::new(read));
    let mut format = format;
    let mut out = Vec::new();
    while let Some(bytes) = lines.next_line(&ctx)? {
        let bytes = bytes.to_vec();
        let line = lines.line;
        let text = std::str::from_utf8(&bytes)
            .map_err(|_| ctx.invalid(Location::Line(line), "not UTF-8 text"))?;
        let fields = split_fields(text);
        if fields.is_empty() {
            continue;
        }
        let fmt = match format {
            Some(f) => f,
            None => {
                let f = detect(&fields).ok_or_else(|| {
                    poses_error(
                        name,
                        Location::Line(line),
                        PoseProblem::UnknownFormat { found: fields.len() },
                    )
                })?;
                format = Some(f);
                f
            }
        };
        if fmt == PosesFormat::Conf {
            match fields[0] {
                "camera" => continue,
                "bmesh" => {}
                word => {
                    return Err(poses_error(
                        name,
                        Location::Line(line),
                        PoseProblem::Keyword { word: word.to_owned() },
                    ));
                }
            }
        }
        if fields.len() != fmt.columns() {
            return Err(poses_error(
                name,
                Location::Line(line),
                PoseProblem::Columns { format: fmt, expected: fmt.columns(), found: fields.len() },
            ));
        }
        let pose = match fmt {
            PosesFormat::Tum => {
                let v: [f64; 8] = numbers(&fields, name, line)?;
                RawPose::Tum { timestamp: v[0], t: [v[1], v[2], v[3]], q: [v[4], v[5], v[6], v[7]] }
            }
            PosesFormat::Kitti => RawPose::Kitti { m: numbers(&fields, name, line)? },
            PosesFormat::Conf => {
                let v: [f64; 7] = numbers(&fields[2..], name, line)?;
                RawPose::Conf {
                    file: fields[1].to_owned(),
                    t: [v[0], v[1], v[2]],
                    q: [v[3], v[4], v[5], v[6]],
                }
            }
        };
        out.push(RawRecord { line, pose });
    }
    match format {
        Some(f) if !out.is_empty() => Ok((f, out)),
        _ => Err(poses_error(name, Location::Line(lines.line.max(1)), PoseProblem::Empty)),
    }
}

/// A unit quaternion from `x y z w`, normalised; an error when too short.
fn unit_quaternion(q: [f64; 4], name: &str, line: u64) -> Result<UnitQuaternion<f64>> {
    let q = Quaternion::new(q[3], q[0], q[1], q[2]);
    let norm = q.norm();
    if norm < MIN_QUATERNION_NORM {
        return Err(poses_error(name, Location::Line(line), PoseProblem::ShortQuaternion { norm }));
    }
    Ok(UnitQuaternion::from_quaternion(q))
}

/// The rotation of an (almost) orthonormal 3×3 block: checked against
/// [`ORTHONORMAL_TOLERANCE`], then made exactly orthonormal (the nearest rotation).
fn rotation(r: &Matrix3, name: &str, line: u64) -> Result<UnitQuaternion<f64>> {
    let at = Location::Line(line);
    let deviation = (r.transpose() * r - Matrix3::identity()).abs().max();
    if deviation > ORTHONORMAL_TOLERANCE {
        return Err(poses_error(name, at, PoseProblem::NotOrthonormal { deviation }));
    }
    if r.determinant() < 0.0 {
        return Err(poses_error(name, at, PoseProblem::Reflection));
    }
    let rot = Rotation3::from_matrix_eps(r, 1e-15, 100, Rotation3::identity());
    Ok(UnitQuaternion::from_rotation_matrix(&rot))
}

/// The pose of a row-major 3×4 `[R | t]`.
fn pose_3x4(m: &[f64; 12], name: &str, line: u64) -> Result<Pose> {
    let r = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    let q = rotation(&r, name, line)?;
    Ok(Pose::from_parts(Vector3::new(m[3], m[7], m[11]).into(), q))
}

impl Trajectory {
    /// Read and validate a poses file. `calib` (KITTI only) is a calibration file whose
    /// `Tr` (velodyne → camera) turns each camera pose `P` into `Tr⁻¹ · P · Tr`.
    pub fn read(
        path: impl AsRef<Path>,
        format: Option<PosesFormat>,
        calib: Option<&Path>,
    ) -> Result<Trajectory> {
        let path = path.as_ref();
        let name = path.display().to_string();
        let file = std::fs::File::open(path).map_err(|e| Error::io(&name, e))?;
        let (format, raw) = parse_poses(BufReader::new(file), &name, format)?;
        let tr = match calib {
            Some(c) if format == PosesFormat::Kitti => Some(read_kitti_calib(c)?),
            Some(c) => {
                return Err(Error::invalid(
                    &c.display().to_string(),
                    Location::None,
                    format!("--calib applies to KITTI poses; {name} holds {format} poses"),
                ));
            }
            None => None,
        };
        Trajectory::from_raw(&name, format, &raw, tr.as_ref())
    }

    /// Validate parsed records (see the module's notes); `tr` as for [`Trajectory::read`].
    pub fn from_raw(
        name: &str,
        format: PosesFormat,
        raw: &[RawRecord],
        tr: Option<&Pose>,
    ) -> Result<Trajectory> {
        let mut poses = Vec::with_capacity(raw.len());
        let mut files: HashMap<&str, u64> = HashMap::new();
        for r in raw {
            let line = r.line;
            let rec = match &r.pose {
                RawPose::Tum { timestamp, t, q } => PoseRecord {
                    line,
                    file: None,
                    timestamp: Some(*timestamp),
                    pose: Pose::from_parts(
                        Vector3::from(*t).into(),
                        unit_quaternion(*q, name, line)?,
                    ),
                },
                RawPose::Kitti { m } => {
                    let p = pose_3x4(m, name, line)?;
                    let pose = match tr {
                        Some(tr) => tr.inverse() * p * tr,
                        None => p,
                    };
                    PoseRecord { line, file: None, timestamp: None, pose }
                }
                RawPose::Conf { file, t, q } => {
                    if let Some(&first) = files.get(file.as_str()) {
                        return Err(poses_error(
                            name,
                            Location::Line(line),
                            PoseProblem::DuplicateFile { file: file.clone(), first },
                        ));
                    }
                    files.insert(file, line);
                    // Stanford's rotation maps world to scan: the scan's points are
                    // rotated by its inverse (checked on the bunny views, see FORMATS.md).
                    let q = unit_quaternion(*q, name, line)?.inverse();
                    PoseRecord {
                        line,
                        file: Some(file.clone()),
                        timestamp: None,
                        pose: Pose::from_parts(Vector3::from(*t).into(), q),
                    }
                }
            };
            poses.push(rec);
        }
        if poses.is_empty() {
            return Err(poses_error(name, Location::None, PoseProblem::Empty));
        }
        Ok(Trajectory { source: name.to_owned(), format, poses })
    }

    /// Whether scans pair with poses by file name (`.conf`), not by order.
    pub fn by_name(&self) -> bool {
        self.format == PosesFormat::Conf
    }

    /// The pose of the scan `index` (0-based over all inputs, order pairing) or named
    /// `scan` (`.conf` pairing: by its file name).
    pub fn pose_for(&self, index: usize, scan: &str) -> Result<Pose> {
        if self.by_name() {
            let file = Path::new(scan).file_name().map_or(scan.into(), |n| n.to_string_lossy());
            let found = self.poses.iter().find(|p| {
                p.file.as_deref().is_some_and(|f| {
                    Path::new(f).file_name().is_some_and(|n| n.to_string_lossy() == file)
                })
            });
            return found.map(|p| p.pose).ok_or_else(|| {
                poses_error(
                    &self.source,
                    Location::None,
                    PoseProblem::NoPoseFor { scan: file.into_owned() },
                )
            });
        }
        self.poses.get(index).map(|p| p.pose).ok_or_else(|| {
            poses_error(
                &self.source,
                Location::None,
                PoseProblem::CountMismatch { poses: self.poses.len(), scans: index + 1 },
            )
        })
    }
}

/// Read a KITTI calibration file's velodyne → camera transform `Tr`: the odometry
/// `calib.txt` line `Tr: r11 r12 r13 t1 r21 ... t3`, a `Tr_velo_to_cam:` line of the same
/// shape, or the raw data's `calib_velo_to_cam.txt` (`R:` 9 numbers, `T:` 3).
pub fn read_kitti_calib(path: &Path) -> Result<Pose> {
    let name = path.display().to_string();
    let file = std::fs::File::open(path).map_err(|e| Error::io(&name, e))?;
    let ctx = Ctx { name: name.clone(), strict: true, warnings: Warnings::default() };
    let mut lines = Lines::new(Box::new(BufReader::new(file)));
    // The raw data's `R:` (with its line) and `T:`.
    let mut r: Option<(u64, [f64; 9])> = None;
    let mut t: Option<[f64; 3]> = None;
    while let Some(bytes) = lines.next_line(&ctx)? {
        let text = String::from_utf8_lossy(bytes).into_owned();
        let line = lines.line;
        let Some((key, rest)) = text.split_once(':') else { continue };
        let fields = split_fields(rest);
        let want = match key.trim() {
            "Tr" | "Tr_velo_to_cam" => 12,
            "R" => 9,
            "T" => 3,
            _ => continue,
        };
        if fields.len() != want {
            return Err(poses_error(
                &name,
                Location::Line(line),
                PoseProblem::Columns {
                    format: PosesFormat::Kitti,
                    expected: want,
                    found: fields.len(),
                },
            ));
        }
        match want {
            12 => return pose_3x4(&numbers(&fields, &name, line)?, &name, line),
            9 => r = Some((line, numbers(&fields, &name, line)?)),
            _ => t = Some(numbers(&fields, &name, line)?),
        }
    }
    match (r, t) {
        (Some((line, r)), Some(t)) => pose_3x4(
            &[r[0], r[1], r[2], t[0], r[3], r[4], r[5], t[1], r[6], r[7], r[8], t[2]],
            &name,
            line,
        ),
        _ => Err(poses_error(&name, Location::None, PoseProblem::NoCalibration)),
    }
}

/// Poses to place one input's scans by, overriding the input's own
/// ([`ReadOptions::poses`]): a trajectory and where this input's share of it starts.
#[derive(Debug, Clone)]
pub struct ScanPoses {
    trajectory: Arc<Trajectory>,
    first: usize,
}

impl ScanPoses {
    /// The poses for an input whose first scan is scan `first` of all inputs (ignored
    /// when the trajectory pairs by name).
    pub fn new(trajectory: Arc<Trajectory>, first: usize) -> ScanPoses {
        ScanPoses { trajectory, first }
    }

    /// The trajectory.
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    /// The pose of this input's scan `k`, named `name`.
    pub(crate) fn pose(&self, k: usize, name: &str) -> Result<Pose> {
        self.trajectory.pose_for(self.first + k, name)
    }
}

/// How many scans an input holds, as [`Reader`] will read it with `opts`: 1 for a file of a
/// single-scan format (without opening it), else the count its reader knows on opening
/// (folders list their files, a `.graph` indexes its nodes), else by reading it through
/// (a `.log` graph).
pub fn count_scans(path: impl AsRef<Path>, opts: &ReadOptions) -> Result<usize> {
    let path = path.as_ref();
    let single = |f: Format| !matches!(f, Format::Graph | Format::GraphLog);
    if path == Path::new("-") {
        let format = opts.format.unwrap_or(Format::Xyz);
        if single(format) {
            return Ok(1);
        }
        return Err(Error::invalid(
            "<stdin>",
            Location::None,
            "--poses: the scans of a graph on stdin cannot be counted before reading; give its path",
        ));
    }
    if path.is_file() {
        let format = match opts.format {
            Some(f) => f,
            None => Format::from_path(path)?,
        };
        if single(format) {
            return Ok(1);
        }
    }
    let opts = ReadOptions { poses: None, ..opts.clone() };
    let mut reader = Reader::from_path(path, &opts)?;
    if let Some(n) = reader.scans_known() {
        return Ok(n);
    }
    let mut chunk = crate::Chunk::default();
    while reader.read_chunk(&mut chunk)? {}
    Ok(reader.scans().len())
}

/// One [`ReadOptions`] per input: `base` with the share of `trajectory` that places the
/// input's scans. By-order pairing counts the scans of every input first
/// ([`count_scans`]) and fails, naming both counts, when they differ from the poses.
pub fn pair_inputs(
    trajectory: Trajectory,
    inputs: &[impl AsRef<Path>],
    base: &ReadOptions,
) -> Result<Vec<ReadOptions>> {
    let trajectory = Arc::new(trajectory);
    let mut out = Vec::with_capacity(inputs.len());
    let mut first = 0;
    for path in inputs {
        let n = if trajectory.by_name() { 0 } else { count_scans(path, base)? };
        out.push(ReadOptions {
            poses: Some(ScanPoses::new(trajectory.clone(), first)),
            ..base.clone()
        });
        first += n;
    }
    if !trajectory.by_name() && first != trajectory.poses.len() {
        return Err(poses_error(
            &trajectory.source,
            Location::None,
            PoseProblem::CountMismatch { poses: trajectory.poses.len(), scans: first },
        ));
    }
    Ok(out)
}

/// Write poses as TUM lines `timestamp tx ty tz qx qy qz qw` (shortest round-trip decimals,
/// so reading them back gives the same numbers), after a `#` header line.
pub fn write_tum<'a>(
    w: &mut dyn Write,
    poses: impl IntoIterator<Item = (f64, &'a Pose)>,
) -> std::io::Result<()> {
    writeln!(w, "# timestamp tx ty tz qx qy qz qw")?;
    for (time, p) in poses {
        let t = p.translation.vector;
        let q = p.rotation;
        writeln!(w, "{time} {} {} {} {} {} {} {}", t.x, t.y, t.z, q.i, q.j, q.k, q.w)?;
    }
    Ok(())
}

/// Write poses as KITTI lines: the row-major 3×4 `[R | t]` of each (shortest round-trip
/// decimals).
pub fn write_kitti<'a>(
    w: &mut dyn Write,
    poses: impl IntoIterator<Item = &'a Pose>,
) -> std::io::Result<()> {
    for p in poses {
        let m = p.to_homogeneous();
        let v: Vec<String> = (0..3)
            .flat_map(|r| (0..4).map(move |c| (r, c)))
            .map(|(r, c)| m[(r, c)].to_string())
            .collect();
        writeln!(w, "{}", v.join(" "))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rmap_geom::Point3;
    use std::io::Cursor;

    fn parse(text: &str, f: Option<PosesFormat>) -> Result<Trajectory> {
        let (f, raw) = parse_poses(Cursor::new(text.to_owned()), "p.txt", f)?;
        Trajectory::from_raw("p.txt", f, &raw, None)
    }

    fn problem(e: Error) -> (Location, PoseProblem) {
        match e {
            Error::Poses { at, problem, .. } => (at, problem),
            other => panic!("not a poses error: {other}"),
        }
    }

    fn sample_poses() -> Vec<Pose> {
        vec![
            Pose::identity(),
            Pose::new(Vector3::new(1.5, -2.0, 0.25), Vector3::new(0.1, -0.2, 0.3)),
            Pose::new(Vector3::new(-40.0, 7.0, 3.0), Vector3::new(0.0, 0.0, 2.9)),
        ]
    }

    #[test]
    fn tum_and_kitti_round_trip_exactly() {
        let poses = sample_poses();
        let mut tum = Vec::new();
        write_tum(&mut tum, poses.iter().enumerate().map(|(i, p)| (i as f64 * 0.1, p))).unwrap();
        let mut kitti = Vec::new();
        write_kitti(&mut kitti, &poses).unwrap();
        let x = Point3::new(3.0, -1.0, 0.5);
        for (text, format) in [(tum, PosesFormat::Tum), (kitti, PosesFormat::Kitti)] {
            let t = parse(std::str::from_utf8(&text).unwrap(), None).unwrap();
            assert_eq!(t.format, format);
            assert_eq!(t.poses.len(), 3);
            for (got, want) in t.poses.iter().zip(&poses) {
                assert!((got.pose * x - want * x).norm() < 1e-12, "{format}");
            }
        }
    }

    #[test]
    fn tum_quaternion_order_is_xyzw() {
        // 90° about z: q = (0, 0, sin 45°, cos 45°), x goes to y.
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let t = parse(&format!("# c\n0 1 2 3 0 0 {s} {s}\n"), None).unwrap();
        let p = t.poses[0].pose * Point3::new(1.0, 0.0, 0.0);
        assert!((p - Point3::new(1.0, 3.0, 3.0)).norm() < 1e-12);
        assert_eq!(t.poses[0].line, 2);
        assert_eq!(t.poses[0].timestamp, Some(0.0));
        // Normalised: a quaternion of norm 2 is the same rotation.
        let t = parse("0 0 0 0 0 0 2 0\n", None).unwrap();
        let p = t.poses[0].pose * Point3::new(1.0, 0.0, 0.0);
        assert!((p - Point3::new(-1.0, 0.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn kitti_calibration_conjugates() {
        // Tr maps velodyne (x forward, z up) to camera (z forward, y down).
        let tr_m = [0.0, -1.0, 0.0, 0.1, 0.0, 0.0, -1.0, -0.2, 1.0, 0.0, 0.0, 0.3];
        let tr = pose_3x4(&tr_m, "c", 1).unwrap();
        // A camera pose: 2 m forward along the camera's z.
        let p = pose_3x4(&[1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 2.0], "p", 1)
            .unwrap();
        let t = Trajectory::from_raw(
            "p",
            PosesFormat::Kitti,
            &[RawRecord {
                line: 1,
                pose: RawPose::Kitti {
                    m: [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 2.0],
                },
            }],
            Some(&tr),
        )
        .unwrap();
        let v = Point3::new(5.0, 1.0, -1.0);
        assert!((t.poses[0].pose * v - tr.inverse() * (p * (tr * v))).norm() < 1e-12);
        // In the velodyne frame the motion is 2 m along x (forward).
        assert!((t.poses[0].pose * Point3::origin() - Point3::new(2.0, 0.0, 0.0)).norm() < 1e-12);
        let dir = tempfile::tempdir().unwrap();
        let c = dir.path().join("calib.txt");
        let line: Vec<String> = tr_m.iter().map(|v| v.to_string()).collect();
        std::fs::write(&c, format!("P0: 1 0 0 0 0 1 0 0 0 0 1 0\nTr: {}\n", line.join(" ")))
            .unwrap();
        let read = read_kitti_calib(&c).unwrap();
        assert!((read * v - tr * v).norm() < 1e-12);
        std::fs::write(&c, "R: 0 -1 0 0 0 -1 1 0 0\nT: 0.1 -0.2 0.3\n").unwrap();
        assert!((read_kitti_calib(&c).unwrap() * v - tr * v).norm() < 1e-12);
        std::fs::write(&c, "P0: 1 0 0 0 0 1 0 0 0 0 1 0\n").unwrap();
        assert_eq!(problem(read_kitti_calib(&c).unwrap_err()).1, PoseProblem::NoCalibration);
    }

    #[test]
    fn conf_pairs_by_name_with_the_conjugate() {
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let t = parse(
            &format!(
                "camera 0 0 1 0 0 0 1\nbmesh a.ply 0 0 0 0 0 0 1\nbmesh b.ply 1 0 0 0 0 {s} {s}\n"
            ),
            None,
        )
        .unwrap();
        assert_eq!(t.format, PosesFormat::Conf);
        assert_eq!(t.poses.len(), 2);
        // R(q) is +90° about z; the scan's points turn by −90°: x goes to −y.
        let p = t.pose_for(0, "dir/b.ply").unwrap() * Point3::new(1.0, 0.0, 0.0);
        assert!((p - Point3::new(1.0, -1.0, 0.0)).norm() < 1e-12);
        assert_eq!(
            problem(t.pose_for(0, "c.ply").unwrap_err()).1,
            PoseProblem::NoPoseFor { scan: "c.ply".into() }
        );
        let e = parse("bmesh a.ply 0 0 0 0 0 0 1\nbmesh a.ply 0 0 0 0 0 0 1\n", None).unwrap_err();
        assert_eq!(
            problem(e),
            (Location::Line(2), PoseProblem::DuplicateFile { file: "a.ply".into(), first: 1 })
        );
        let e = parse("bmesh a.ply 0 0 0 0 0 0 1\nmesh b.ply 0 0 0 0 0 0 1\n", None).unwrap_err();
        assert_eq!(problem(e), (Location::Line(2), PoseProblem::Keyword { word: "mesh".into() }));
    }

    #[test]
    fn bad_poses_name_their_line() {
        /// Text, format named, the line of the error, and what the problem must be.
        type Case = (&'static str, Option<PosesFormat>, u64, fn(&PoseProblem) -> bool);
        let cases: &[Case] = &[
            ("", None, 1, |p| *p == PoseProblem::Empty),
            ("# only a comment\n\n", None, 2, |p| *p == PoseProblem::Empty),
            ("0 0 0 0 0 0 0 1\n1 nan 0 0 0 0 0 1\n", None, 2, |p| *p == PoseProblem::NonFinite),
            ("0 0 0 0 0 0 0 1\n1 0 0 0 0 0 1\n", None, 2, |p| {
                matches!(p, PoseProblem::Columns { expected: 8, found: 7, .. })
            }),
            ("1 2 3\n", None, 1, |p| *p == PoseProblem::UnknownFormat { found: 3 }),
            ("0 0 0 0 0 0 0 x1\n", None, 1, |p| matches!(p, PoseProblem::NotANumber { .. })),
            ("0 0 0 0 0 0 0 0\n", None, 1, |p| matches!(p, PoseProblem::ShortQuaternion { .. })),
            ("0 0 0 0 1e-4 0 0 0\n", None, 1, |p| matches!(p, PoseProblem::ShortQuaternion { .. })),
            (
                "1 0 0 0 0 1 0 0 0 0 1.01 0\n",
                None,
                1,
                |p| matches!(p, PoseProblem::NotOrthonormal { deviation } if (*deviation - 0.0201).abs() < 1e-9),
            ),
            ("-1 0 0 0 0 1 0 0 0 0 1 0\n", None, 1, |p| *p == PoseProblem::Reflection),
            ("0 0 0 0 0 0 0 1\n", Some(PosesFormat::Kitti), 1, |p| {
                matches!(p, PoseProblem::Columns { expected: 12, found: 8, .. })
            }),
            ("1 0 0 0 0 1 0 0 0 0 1 inf\n", None, 1, |p| *p == PoseProblem::NonFinite),
        ];
        for (text, f, line, want) in cases {
            let (at, p) = problem(parse(text, *f).unwrap_err());
            assert!(want(&p), "{text:?}: {p:?}");
            assert_eq!(at, Location::Line(*line), "{text:?}");
        }
        // Within the tolerance: accepted, and made exactly orthonormal.
        let t = parse("1.00001 0 0 0 0 1 0 0 0 0 0.99999 0\n", None).unwrap();
        let r = t.poses[0].pose.rotation.to_rotation_matrix();
        assert!((r.matrix().transpose() * r.matrix() - Matrix3::identity()).norm() < 1e-12);
    }

    #[test]
    fn errors_are_one_line_naming_file_and_line() {
        let e = parse("0 0 0 0 0 0 0 1\n1 nan 0 0 0 0 0 1\n", None).unwrap_err().to_string();
        assert_eq!(e, "p.txt: line 2: non-finite number (NaN or Inf) in a pose");
        assert!(!e.contains('\n'));
    }
}
