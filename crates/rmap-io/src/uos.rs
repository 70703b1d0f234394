//! 3DTK / Osnabrück `uos` scans: a folder of `scanNNN.3d` point files with a
//! `scanNNN.pose` (or `scanNNN.frames`) each, or a single `.3d` file.
//!
//! 3DTK works in centimetres in a left-handed frame (x right, y up, z forward). We map
//! a 3DTK point `p` to ours (metres, right-handed, z up) with `C·p/100`, where
//! `C` sends (x, y, z) to (z, −x, y): 3DTK's forward becomes our x, its right our −y,
//! its up our z. `det C = −1`, which is exactly the change of handedness. A 3DTK pose
//! `world = R·p + t` becomes `world' = (C·R·Cᵀ)·p' + C·t/100` in our frame.
//!
//! The rotation of a `.pose` file is 3DTK's `EulerToMatrix4` (include/slam6d/globals.icc):
//! `R = Rx(θx)·Ry(θy)·Rz(θz)` with the usual right-hand rotation matrices, angles read
//! in degrees (src/scanio/helper.cc `readPoseHelper`).

use std::path::Path;

use rmap_geom::{Matrix3, Matrix4, Point3, Pose, Vector3, pose_from_matrix};

use crate::folder::{ScanFile, list_scans};
use crate::reader::{Backend, Chunk, Ctx, Details, Input, ScanInfo};
use crate::text::{Line, Lines, fields, is_sep};
use crate::{Error, Location, ReadOptions, Result};

pub(crate) use crate::number::parse as parse_number;

/// The first `N` numbers of a text line in one pass (`#` starts a comment; whitespace,
/// comma or semicolon separate): the values, how many were found (fewer at the line's
/// end), and the index where the rest of the line starts.
///
/// One pass instead of splitting then parsing: the split was a third of the reading time.
#[inline]
pub(crate) fn leading_numbers<const N: usize>(
    line: &[u8],
) -> Result<([f64; N], usize, usize), &'static str> {
    let mut v = [0.0f64; N];
    let mut i = 0;
    for (k, slot) in v.iter_mut().enumerate() {
        while i < line.len() && is_sep(line[i]) {
            i += 1;
        }
        if i == line.len() || line[i] == b'#' {
            return Ok((v, k, i));
        }
        let (x, n) =
            crate::number::parse_partial(&line[i..]).ok_or("a coordinate is not a number")?;
        i += n;
        if i < line.len() && !is_sep(line[i]) && line[i] != b'#' {
            return Err("a coordinate is not a number");
        }
        *slot = x;
    }
    Ok((v, N, i))
}

/// The number of fields left in `rest` (up to a `#` comment).
#[inline]
pub(crate) fn count_fields(rest: &[u8]) -> usize {
    let mut n = 0;
    let mut in_field = false;
    for &b in rest {
        if b == b'#' {
            break;
        }
        let sep = is_sep(b);
        if !sep && !in_field {
            n += 1;
        }
        in_field = !sep;
    }
    n
}

/// The first three numbers of a text line (extra fields ignored).
#[inline]
pub(crate) fn parse_xyz(line: &[u8]) -> Line {
    match leading_numbers::<3>(line) {
        Ok((_, 0, _)) => Line::Blank,
        Ok((v, 3, _)) => Line::Point(Point3::new(v[0], v[1], v[2])),
        Ok(_) => Line::Bad("fewer than three coordinates"),
        Err(why) => Line::Bad(why),
    }
}

/// 3DTK's axis change: 3DTK (x right, y up, z forward) → ours (x forward, y left, z up).
pub(crate) fn axis_map() -> Matrix3 {
    Matrix3::new(
        0.0, 0.0, 1.0, //
        -1.0, 0.0, 0.0, //
        0.0, 1.0, 0.0,
    )
}

/// A 3DTK point (centimetres, left-handed) in our frame (metres, right-handed, z up).
#[inline]
pub(crate) fn point_from_3dtk(x: f64, y: f64, z: f64) -> Point3 {
    Point3::new(z / 100.0, -x / 100.0, y / 100.0)
}

/// The rotation block of 3DTK's `EulerToMatrix4(rPos, rPosTheta)`, angles in radians:
/// `Rx(θx)·Ry(θy)·Rz(θz)`.
pub(crate) fn euler_to_matrix3(theta: [f64; 3]) -> Matrix3 {
    let (sx, cx) = theta[0].sin_cos();
    let (sy, cy) = theta[1].sin_cos();
    let (sz, cz) = theta[2].sin_cos();
    // globals.icc writes alignxf column-major; these are its entries 0..10 in rows.
    Matrix3::new(
        cy * cz,
        -cy * sz,
        sy,
        sx * sy * cz + cx * sz,
        -sx * sy * sz + cx * cz,
        -sx * cy,
        -cx * sy * cz + sx * sz,
        cx * sy * sz + sx * cz,
        cx * cy,
    )
}

/// A 3DTK pose (rotation in 3DTK's frame, translation in cm) as our [`Pose`].
///
/// `None` when the result is not a rigid transform (non-finite, or a reflection).
pub(crate) fn pose_from_3dtk(r: &Matrix3, t_cm: &Vector3) -> Option<Pose> {
    let c = axis_map();
    let r = c * r * c.transpose();
    let t = c * t_cm / 100.0;
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
    pose_from_matrix(&m)
}

/// Our point (metres, x forward, y left, z up) in 3DTK's frame (cm, x right, y up,
/// z forward): the inverse of [`point_from_3dtk`], (x, y, z) → 100·(−y, z, x).
#[inline]
pub(crate) fn point_to_3dtk(p: &Point3) -> Point3 {
    Point3::new(-p.y * 100.0, p.z * 100.0, p.x * 100.0)
}

/// Our [`Pose`] as a 3DTK `.pose` file holds it: translation in cm and angles (rx, ry, rz)
/// in degrees with R = Rx·Ry·Rz ([`euler_to_matrix3`]), both in 3DTK's frame; the inverse
/// of [`pose_from_3dtk`].
pub(crate) fn pose_to_3dtk(pose: &Pose) -> ([f64; 3], [f64; 3]) {
    let c = axis_map().transpose();
    let r = c * pose.rotation.to_rotation_matrix().matrix() * c.transpose();
    let t = point_to_3dtk(&Point3::from(pose.translation.vector));
    let ry = r[(0, 2)].clamp(-1.0, 1.0).asin();
    let (rx, rz) = if r[(0, 2)].abs() < 1.0 - 1e-12 {
        ((-r[(1, 2)]).atan2(r[(2, 2)]), (-r[(0, 1)]).atan2(r[(0, 0)]))
    } else {
        // Gimbal lock: put the whole remaining rotation into rx.
        (r[(2, 1)].atan2(r[(1, 1)]), 0.0)
    };
    // Avoid printing −0.
    let clean = |v: f64| if v == 0.0 { 0.0 } else { v };
    (
        [clean(t.x), clean(t.y), clean(t.z)],
        [clean(rx.to_degrees()), clean(ry.to_degrees()), clean(rz.to_degrees())],
    )
}

/// Which numbers of a pose file [`read_numbers`] keeps.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Keep {
    /// The first `n` (the rest of the file is not read).
    First(usize),
    /// Those of the last line that holds any.
    LastLine,
}

/// Whitespace-separated numbers of a small text file (a pose), each with its 1-based line.
///
/// Read line by line through the capped [`Lines`] reader, keeping only what `keep` asks
/// for: a wrong file given as a pose (a scan, a binary file) costs no more than a line.
pub(crate) fn read_numbers(path: &Path, keep: Keep) -> Result<Vec<(f64, u64)>> {
    let name = path.display().to_string();
    let ctx = Ctx { name: name.clone(), strict: false, warnings: Default::default() };
    let file = crate::reader::open(path, &ctx)?;
    let mut lines = Lines::new(Box::new(std::io::BufReader::new(file)));
    let mut out = Vec::new();
    loop {
        let n = lines.line + 1;
        let Some(line) = lines.next_line(&ctx)? else { break };
        let mut fresh = true;
        for tok in line.split(|b| b.is_ascii_whitespace()).filter(|t| !t.is_empty()) {
            let v = std::str::from_utf8(tok).ok().and_then(|t| t.parse::<f64>().ok());
            let Some(v) = v else {
                let tok = String::from_utf8_lossy(tok);
                return Err(Error::invalid(
                    &name,
                    Location::Line(n),
                    format!("{tok:?} is not a number"),
                ));
            };
            match keep {
                Keep::First(k) if out.len() >= k => return Ok(out),
                Keep::LastLine if fresh => out.clear(),
                _ => {}
            }
            fresh = false;
            out.push((v, n));
        }
    }
    Ok(out)
}

/// The first `want` numbers of `nums` as finite values, or an error naming what is missing.
fn take_finite<const N: usize>(nums: &[(f64, u64)], name: &str, what: &str) -> Result<[f64; N]> {
    if nums.len() < N {
        let at = nums.last().map_or(Location::None, |&(_, l)| Location::Line(l));
        return Err(Error::invalid(
            name,
            at,
            format!("{what}: expected {N} numbers, found {}", nums.len()),
        ));
    }
    let mut v = [0.0; N];
    for (k, &(x, line)) in nums.iter().take(N).enumerate() {
        if !x.is_finite() {
            return Err(Error::invalid(
                name,
                Location::Line(line),
                format!("{what}: non-finite value"),
            ));
        }
        v[k] = x;
    }
    Ok(v)
}

/// Read `scanNNN.pose`: `x y z` (cm), then `θx θy θz` (degrees), as 3DTK's readPoseHelper.
pub(crate) fn read_pose(path: &Path) -> Result<Pose> {
    let name = path.display().to_string();
    let nums = read_numbers(path, Keep::First(6))?;
    let v: [f64; 6] = take_finite(&nums, &name, "pose (x y z in cm, then θx θy θz in degrees)")?;
    let r = euler_to_matrix3([v[3].to_radians(), v[4].to_radians(), v[5].to_radians()]);
    pose_from_3dtk(&r, &Vector3::new(v[0], v[1], v[2]))
        .ok_or_else(|| Error::invalid(&name, Location::None, "pose is not a rigid transform"))
}

/// Read `scanNNN.frames`: one 4×4 column-major matrix (cm) plus a type number per line;
/// the last line wins, as in 3DTK's readPoseHelper.
pub(crate) fn read_frames(path: &Path) -> Result<Pose> {
    let name = path.display().to_string();
    let nums = read_numbers(path, Keep::LastLine)?;
    let Some(&(_, last)) = nums.last() else {
        return Err(Error::invalid(&name, Location::None, "no frames (empty file)"));
    };
    let line: Vec<(f64, u64)> = nums.into_iter().filter(|&(_, l)| l == last).collect();
    let v: [f64; 16] =
        take_finite(&line, &name, "frame (16 matrix entries, column-major, then a type)")?;
    let m = Matrix4::from_column_slice(&v);
    let r: Matrix3 = m.fixed_view::<3, 3>(0, 0).into_owned();
    let t = Vector3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
    let bottom_ok = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]]
        .iter()
        .zip([0.0, 0.0, 0.0, 1.0])
        .all(|(a, b)| (a - b).abs() <= 1e-6);
    pose_from_3dtk(&r, &t).filter(|_| bottom_ok).ok_or_else(|| {
        Error::invalid(&name, Location::Line(last), "last frame is not a rigid transform")
    })
}

/// The pose of a uos scan: `.frames` (last matrix) wins over `.pose`.
/// `Ok(None)` when neither exists.
fn find_pose(scan: &ScanFile) -> Result<Option<(Pose, &'static str)>> {
    let frames = scan.sibling("frames");
    if frames.is_file() {
        return Ok(Some((read_frames(&frames)?, "frames")));
    }
    let pose = scan.sibling("pose");
    if pose.is_file() {
        return Ok(Some((read_pose(&pose)?, "pose")));
    }
    Ok(None)
}

/// How one scan text file turns into points (uos `.3d`, riegl `.txt`).
pub(crate) trait ScanText: Send {
    /// A new file begins.
    fn start(&mut self);
    /// One line (1-based number `at`): a point in the sensor frame (our axes, metres),
    /// or `None` for a line without one (blank, comment, header, count).
    fn line(&mut self, line: &[u8], at: u64, ctx: &Ctx) -> Result<Option<Point3>>;
    /// The file ended after `lines` lines.
    fn finish(&mut self, lines: u64, ctx: &Ctx) -> Result<()>;
    /// Format details for `rmap stats`.
    fn details(&self) -> Details;
}

/// One scan still to read: where its points come from, and the name errors use.
struct Pending {
    input: Option<Input>,
    name: String,
}

/// The scan being read.
struct Current {
    index: usize,
    lines: Lines,
    ctx: Ctx,
}

/// A sequence of scan text files (a folder, or one file or stream), read one after the other.
pub(crate) struct ScanFolder<T: ScanText> {
    text: T,
    strict: bool,
    warnings: crate::reader::Warnings,
    pending: Vec<Pending>,
    scans: Vec<ScanInfo>,
    pose_sources: Vec<&'static str>,
    next: usize,
    current: Option<Current>,
    /// A folder: `ReadOptions::scans` picked its files (see [`Backend::applies_scan_range`]).
    pub(crate) folder: bool,
}

impl<T: ScanText> ScanFolder<T> {
    pub(crate) fn new(text: T, ctx: &Ctx) -> Self {
        ScanFolder {
            text,
            strict: ctx.strict,
            warnings: ctx.warnings.clone(),
            pending: Vec::new(),
            scans: Vec::new(),
            pose_sources: Vec::new(),
            next: 0,
            current: None,
            folder: false,
        }
    }

    pub(crate) fn push_scan(
        &mut self,
        input: Input,
        name: String,
        scan_name: String,
        pose: Option<(Pose, &'static str)>,
    ) {
        let index = self.scans.len();
        let origin = pose.map_or(Point3::origin(), |(p, _)| p.translation.vector.into());
        // 3DTK scans are in the scanner's frame: without a pose the sensor is at the origin.
        self.scans.push(ScanInfo {
            index,
            name: scan_name,
            origin,
            pose: pose.map(|(p, _)| p),
            origin_known: true,
        });
        self.pose_sources.push(pose.map_or("none", |(_, s)| s));
        self.pending.push(Pending { input: Some(input), name });
    }

    /// Open the next scan file; `false` when none is left.
    fn open_next(&mut self) -> Result<bool> {
        let Some(p) = self.pending.get_mut(self.next) else { return Ok(false) };
        let ctx =
            Ctx { name: p.name.clone(), strict: self.strict, warnings: self.warnings.clone() };
        let input = p.input.take().ok_or_else(|| ctx.invalid(Location::None, "scan read twice"))?;
        let lines = Lines::new(input.into_read(&ctx)?);
        self.text.start();
        self.current = Some(Current { index: self.next, lines, ctx });
        self.next += 1;
        Ok(true)
    }
}

impl<T: ScanText> Backend for ScanFolder<T> {
    fn read_chunk(&mut self, chunk: &mut Chunk, max: usize) -> Result<bool> {
        loop {
            if self.current.is_none() && !self.open_next()? {
                return Ok(false);
            }
            let Some(cur) = self.current.as_mut() else { return Ok(false) };
            chunk.scan = cur.index;
            while chunk.points.len() < max {
                // The number of the line about to be read (`line` borrows `cur.lines`).
                let at = cur.lines.line + 1;
                let Some(line) = cur.lines.next_line(&cur.ctx)? else {
                    self.text.finish(at - 1, &cur.ctx)?;
                    self.current = None;
                    break;
                };
                if let Some(p) = self.text.line(line, at, &cur.ctx)? {
                    chunk.push(p, &cur.ctx, || Location::Line(at))?;
                }
            }
            // A scan's points never share a chunk with the next scan's.
            if !chunk.points.is_empty() || chunk.skipped > 0 {
                return Ok(true);
            }
        }
    }

    fn scans(&self) -> &[ScanInfo] {
        &self.scans
    }

    fn applies_scan_range(&self) -> bool {
        self.folder
    }

    fn scans_known(&self) -> Option<usize> {
        Some(self.scans.len())
    }

    fn details(&self) -> Details {
        let mut d = vec![("scans".to_owned(), self.scans.len().to_string())];
        let poses: Vec<String> = self
            .scans
            .iter()
            .zip(&self.pose_sources)
            .map(|(s, src)| format!("{}:{src}", s.name))
            .collect();
        d.push(("pose_sources".to_owned(), poses.join(" ")));
        d.extend(self.text.details());
        d
    }
}

/// How many unparsable lines 3DTK's readASCII (src/scanio/helper.cc) skips at the top
/// of a file before it gives up.
const MAX_HEADER_LINES: u32 = 10;

/// The `.3d` line format: `x y z` (uos), `x y z reflectance` (uosr), `x y z r g b`
/// (uos_rgb); extra columns are ignored. Up to ten unparsable lines at the top (such as
/// the optional `W x H` line) are skipped as a header.
#[derive(Default)]
pub(crate) struct UosText {
    header_left: u32,
    seen_point: bool,
    header_lines: u64,
    first_header: Option<String>,
}

impl ScanText for UosText {
    fn start(&mut self) {
        self.header_left = MAX_HEADER_LINES;
        self.seen_point = false;
    }

    #[inline]
    fn line(&mut self, line: &[u8], at: u64, ctx: &Ctx) -> Result<Option<Point3>> {
        match parse_xyz(line) {
            Line::Blank => Ok(None),
            Line::Point(p) => {
                self.seen_point = true;
                Ok(Some(point_from_3dtk(p.x, p.y, p.z)))
            }
            Line::Bad(_) if !self.seen_point && self.header_left > 0 => {
                self.header_left -= 1;
                self.header_lines += 1;
                if self.first_header.is_none() {
                    self.first_header = Some(String::from_utf8_lossy(line).trim().to_owned());
                }
                Ok(None)
            }
            Line::Bad(why) if !self.seen_point => Err(ctx.invalid(
                Location::Line(at),
                format!(
                    "{why}; no point in the first {MAX_HEADER_LINES} lines (not a uos .3d file?)"
                ),
            )),
            Line::Bad(why) => Err(ctx.invalid(Location::Line(at), why)),
        }
    }

    fn finish(&mut self, lines: u64, ctx: &Ctx) -> Result<()> {
        if self.seen_point {
            Ok(())
        } else {
            Err(ctx.invalid(Location::Line(lines), "no points (empty .3d file?)"))
        }
    }

    fn details(&self) -> Details {
        let mut d = vec![("header_lines".to_owned(), self.header_lines.to_string())];
        if let Some(h) = &self.first_header {
            d.push(("header".to_owned(), h.clone()));
        }
        d
    }
}

/// The uos backend.
pub(crate) type UosBackend = ScanFolder<UosText>;

/// Open a uos input: a scan folder (every scan needs a pose), one `.3d` file (its
/// sibling `.frames`/`.pose` is used when present), or a stream (no pose).
pub(crate) fn open_uos(input: Input, ctx: Ctx, opts: &ReadOptions) -> Result<UosBackend> {
    let mut b = ScanFolder::new(UosText::default(), &ctx);
    match input {
        Input::Path(path) if path.is_dir() => {
            b.folder = true;
            for scan in list_scans(&path, "3d", opts.scans.as_ref())? {
                // With `--poses` the scans are placed by those: no pose file is needed.
                let pose = match find_pose(&scan)? {
                    None if opts.poses.is_none() => {
                        return Err(missing_pose(&scan.sibling("pose")));
                    }
                    pose => pose,
                };
                let name = scan.path.display().to_string();
                b.push_scan(Input::Path(scan.path.clone()), name, scan.stem(), pose);
            }
        }
        Input::Path(path) => {
            let scan = ScanFile { number: 0, path: path.clone() };
            let pose = find_pose(&scan)?;
            b.push_scan(Input::Path(path), ctx.name.clone(), scan.stem(), pose);
        }
        stream @ Input::Stream(_) => b.push_scan(stream, ctx.name.clone(), ctx.name.clone(), None),
    }
    Ok(b)
}

/// The error for a scan folder's missing pose file.
pub(crate) fn missing_pose(path: &Path) -> Error {
    Error::invalid(
        &path.display().to_string(),
        Location::None,
        "pose file missing (every scan of a folder needs its pose)",
    )
}

/// Whether a line has any field (used by the riegl reader for its count line).
pub(crate) fn is_blank(line: &[u8]) -> bool {
    fields(line).next().is_none()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    fn rx(a: f64) -> Matrix3 {
        *Rotation3::from_axis_angle(&Vector3::x_axis(), a).matrix()
    }
    fn ry(a: f64) -> Matrix3 {
        *Rotation3::from_axis_angle(&Vector3::y_axis(), a).matrix()
    }
    fn rz(a: f64) -> Matrix3 {
        *Rotation3::from_axis_angle(&Vector3::z_axis(), a).matrix()
    }

    #[test]
    fn euler_is_rx_ry_rz() {
        let t = [0.3, -1.1, 2.2];
        let want = rx(t[0]) * ry(t[1]) * rz(t[2]);
        assert!((euler_to_matrix3(t) - want).norm() < 1e-12);
    }

    #[test]
    fn poses_written_for_3dtk_read_back() {
        for (yaw, pitch, roll) in [(0.3, 0.0, 0.0), (-2.0, 0.1, -0.2), (3.0, -0.4, 0.5)] {
            let p = Pose::new(Vector3::new(12.5, -3.0, 1.9), Vector3::new(roll, pitch, yaw));
            let (t, r) = pose_to_3dtk(&p);
            let q = pose_from_3dtk(&euler_to_matrix3(r.map(f64::to_radians)), &t.into())
                .expect("a rigid pose");
            let x = Point3::new(4.0, -7.0, 2.0);
            assert!((p * x - q * x).norm() < 1e-9, "{yaw} {pitch} {roll}");
        }
        // A pure yaw about our z is a rotation about 3DTK's y.
        let (_, r) = pose_to_3dtk(&Pose::new(Vector3::zeros(), Vector3::new(0.0, 0.0, 0.5)));
        assert!(
            r[0].abs() < 1e-9
                && r[2].abs() < 1e-9
                && (r[1].abs() - 0.5f64.to_degrees()).abs() < 1e-9
        );
    }

    #[test]
    fn points_written_for_3dtk_read_back() {
        let u = point_to_3dtk(&Point3::new(1.0, 2.0, 3.0));
        assert_eq!((u.x, u.y, u.z), (-200.0, 300.0, 100.0));
        assert_eq!(point_from_3dtk(u.x, u.y, u.z), Point3::new(1.0, 2.0, 3.0));
    }

    #[test]
    fn axis_map_flips_handedness_and_units() {
        assert_eq!(axis_map().determinant(), -1.0);
        // 3DTK forward (z) is our x, its right (x) our −y, its up (y) our z.
        assert_eq!(point_from_3dtk(0.0, 0.0, 100.0), Point3::new(1.0, 0.0, 0.0));
        assert_eq!(point_from_3dtk(100.0, 0.0, 0.0), Point3::new(0.0, -1.0, 0.0));
        assert_eq!(point_from_3dtk(0.0, 100.0, 0.0), Point3::new(0.0, 0.0, 1.0));
    }

    #[test]
    fn pose_commutes_with_axis_map() {
        // world = R·p + t in 3DTK, mapped, equals our pose applied to the mapped point.
        let r = euler_to_matrix3([0.2, 0.7, -0.4]);
        let t = Vector3::new(12.0, -30.0, 250.0);
        let pose = pose_from_3dtk(&r, &t).unwrap();
        let p = Vector3::new(55.0, -7.0, 310.0);
        let w = r * p + t;
        let want = point_from_3dtk(w.x, w.y, w.z);
        let got = pose * point_from_3dtk(p.x, p.y, p.z);
        assert!((want - got).norm() < 1e-12, "{want} vs {got}");
    }

    #[test]
    fn one_pass_number_parsing() {
        let p = |l: &[u8]| parse_xyz(l);
        assert_eq!(p(b"1 2 3"), Line::Point(Point3::new(1.0, 2.0, 3.0)));
        assert_eq!(p(b"\t-1.5e2,+2;3.25\r"), Line::Point(Point3::new(-150.0, 2.0, 3.25)));
        assert_eq!(p(b"  1 2 3 # c"), Line::Point(Point3::new(1.0, 2.0, 3.0)));
        assert_eq!(p(b"1 2 3#c"), Line::Point(Point3::new(1.0, 2.0, 3.0)));
        assert_eq!(p(b"1 2 3 x y"), Line::Point(Point3::new(1.0, 2.0, 3.0)));
        assert_eq!(p(b"   # only"), Line::Blank);
        assert_eq!(p(b""), Line::Blank);
        assert!(matches!(p(b"1 2"), Line::Bad(_)));
        assert!(matches!(p(b"1 2 # 3"), Line::Bad(_)));
        assert!(matches!(p(b"1 2x 3"), Line::Bad(_)));
        assert!(matches!(p(b"1 . 3"), Line::Bad(_)));
        assert!(matches!(p(b"1 - 3"), Line::Bad(_)));
        assert!(matches!(p(b"81360 x 1"), Line::Bad(_)));
        match p(b"nan inf -infinity") {
            Line::Point(q) => {
                assert!(q.x.is_nan() && q.y == f64::INFINITY && q.z == f64::NEG_INFINITY)
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(count_fields(b" a  b,c # d e"), 3);
        assert_eq!(count_fields(b""), 0);
        let (_, k, rest) = leading_numbers::<3>(b"1 2 3 4 5 6 7").unwrap();
        assert_eq!((k, count_fields(&b"1 2 3 4 5 6 7"[rest..])), (3, 4));
    }

    #[test]
    fn header_lines_are_tolerated_up_to_ten() {
        let ctx = Ctx { name: "t".into(), strict: false, warnings: Default::default() };
        let mut u = UosText::default();
        u.start();
        assert_eq!(u.line(b"81360 x 1", 1, &ctx).unwrap(), None);
        assert_eq!(u.line(b"# comment", 2, &ctx).unwrap(), None);
        let p = u.line(b"100 200 300 17", 3, &ctx).unwrap().unwrap();
        assert_eq!(p, Point3::new(3.0, -1.0, 2.0));
        assert!(u.line(b"1 2", 4, &ctx).is_err());
        let mut u = UosText::default();
        u.start();
        for i in 0..10 {
            assert_eq!(u.line(b"garbage", i + 1, &ctx).unwrap(), None);
        }
        let err = u.line(b"garbage", 11, &ctx).unwrap_err().to_string();
        assert!(err.contains("line 11"), "{err}");
    }
}
