//! 3DTK `riegl_txt` scans: a folder of `scanNNN.txt` point files, each with its pose as a
//! 4×4 matrix in `scanNNN.dat`. Follows 3DTK's src/scanio/scan_io_riegl_txt.cc:
//!
//! * `readScan`: the file starts with the point count (`data_file >> count`), then seven
//!   numbers per point, `x y z range theta phi reflectance` in metres in Riegl's frame.
//!   3DTK shuffles them into its own frame in cm as `(−100·y, 100·z, 100·x)`; through our
//!   3DTK map (see [`crate::uos`]) that is the identity: Riegl's frame is ours.
//! * `readPose`: sixteen numbers in file order (`inMatrix`, row-major, metres, Riegl
//!   frame), permuted and sign-flipped into 3DTK's column-major `tMatrix`, turned into
//!   Euler angles by `Matrix4ToEuler`, the translation scaled to cm; 3DTK later rebuilds
//!   the matrix with `EulerToMatrix4`. We do the same steps, then map the pose to our frame.
//!
//! Stricter than 3DTK, which stops silently at the first unreadable token: a point line
//! must hold exactly seven fields, and the point count must match the points read.

use rmap_geom::{Matrix3, Point3, Pose, Vector3};

use crate::folder::{ScanFile, list_scans};
use crate::reader::{Ctx, Details, Input};
use crate::text::fields;
use crate::uos::{
    Keep, ScanFolder, ScanText, count_fields, euler_to_matrix3, is_blank, leading_numbers,
    missing_pose, point_from_3dtk, pose_from_3dtk, read_numbers,
};
use crate::{Error, Location, ReadOptions, Result};

/// Columns of a riegl_txt point line.
const COLUMNS: usize = 7;

/// 3DTK's `Matrix4ToEuler` (include/slam6d/globals.icc) on a column-major 4×4 matrix:
/// the Euler angles (θx, θy, θz) and the translation.
pub(crate) fn matrix4_to_euler(m: &[f64; 16]) -> ([f64; 3], [f64; 3]) {
    // asin of a value a rounding error past ±1 would be NaN; 3DTK does not clamp.
    let s = m[8].clamp(-1.0, 1.0);
    let ty = if m[0] > 0.0 { s.asin() } else { std::f64::consts::PI - s.asin() };
    let c = ty.cos();
    let (tx, tz) = if c.abs() > 0.005 {
        ((-m[9] / c).atan2(m[10] / c), (-m[4] / c).atan2(m[0] / c))
    } else {
        // Gimbal lock: 3DTK sets the x angle to zero.
        (0.0, m[1].atan2(m[5]))
    };
    ([tx, ty, tz], [m[12], m[13], m[14]])
}

/// The permutation of scan_io_riegl_txt.cc `readPose`: `tMatrix` from `inMatrix`.
fn riegl_to_3dtk(m: &[f64; 16]) -> [f64; 16] {
    [
        m[5], -m[9], -m[1], -m[13], //
        -m[6], m[10], m[2], m[14], //
        -m[4], m[8], m[0], m[12], //
        -m[7], m[11], m[3], m[15],
    ]
}

/// Read `scanNNN.dat` (a 4×4 matrix, 16 numbers) into our pose, the way 3DTK does.
pub(crate) fn read_riegl_pose(path: &std::path::Path) -> Result<Pose> {
    let name = path.display().to_string();
    let nums = read_numbers(path, Keep::First(16))?;
    if nums.len() < 16 {
        let at = nums.last().map_or(Location::None, |&(_, l)| Location::Line(l));
        return Err(Error::invalid(
            &name,
            at,
            format!("pose matrix: expected 16 numbers, found {}", nums.len()),
        ));
    }
    let mut m = [0.0; 16];
    for (k, &(v, line)) in nums.iter().take(16).enumerate() {
        if !v.is_finite() {
            return Err(Error::invalid(
                &name,
                Location::Line(line),
                "pose matrix: non-finite value",
            ));
        }
        m[k] = v;
    }
    let (theta, pos) = matrix4_to_euler(&riegl_to_3dtk(&m));
    let r: Matrix3 = euler_to_matrix3(theta);
    let t = Vector3::new(100.0 * pos[0], 100.0 * pos[1], 100.0 * pos[2]);
    pose_from_3dtk(&r, &t)
        .ok_or_else(|| Error::invalid(&name, Location::None, "pose is not a rigid transform"))
}

/// A riegl point (metres, Riegl frame) in our frame, through 3DTK's shuffle.
#[inline]
fn point_from_riegl(x: f64, y: f64, z: f64) -> Point3 {
    // scan_io_riegl_txt.cc readScan: tmp = p[2]; p[2] = 100 p[0]; p[0] = −100 p[1]; p[1] = 100 tmp.
    point_from_3dtk(-100.0 * y, 100.0 * z, 100.0 * x)
}

/// The `.txt` line format: a count line, then seven columns per point.
#[derive(Default)]
pub(crate) struct RieglText {
    /// The declared point count and its line, once read.
    count: Option<(u64, u64)>,
    points: u64,
}

impl ScanText for RieglText {
    fn start(&mut self) {
        self.count = None;
        self.points = 0;
    }

    #[inline]
    fn line(&mut self, line: &[u8], at: u64, ctx: &Ctx) -> Result<Option<Point3>> {
        if is_blank(line) {
            return Ok(None);
        }
        if self.count.is_none() {
            let mut f = fields(line);
            let n = f.next().and_then(|c| std::str::from_utf8(c).ok()?.parse::<u64>().ok());
            return match (n, f.next()) {
                (Some(n), None) => {
                    self.count = Some((n, at));
                    Ok(None)
                }
                _ => Err(ctx.invalid(
                    Location::Line(at),
                    "expected the point count alone on the first line",
                )),
            };
        }
        let (v, k, rest) =
            leading_numbers::<3>(line).map_err(|why| ctx.invalid(Location::Line(at), why))?;
        let n = k + count_fields(&line[rest..]);
        if n != COLUMNS {
            return Err(ctx.invalid(
                Location::Line(at),
                format!(
                    "expected {COLUMNS} columns (x y z range theta phi reflectance), found {n}"
                ),
            ));
        }
        self.points += 1;
        Ok(Some(point_from_riegl(v[0], v[1], v[2])))
    }

    fn finish(&mut self, lines: u64, ctx: &Ctx) -> Result<()> {
        match self.count {
            None => Err(ctx.invalid(Location::Line(lines), "no point count (empty file?)")),
            Some((n, at)) if n != self.points => Err(ctx.invalid(
                Location::Line(at),
                format!("point count says {n}, the file holds {}", self.points),
            )),
            Some(_) => Ok(()),
        }
    }

    fn details(&self) -> Details {
        vec![("columns".to_owned(), "x y z range theta phi reflectance".to_owned())]
    }
}

/// The riegl_txt backend.
pub(crate) type RieglBackend = ScanFolder<RieglText>;

/// Open a riegl_txt input: a folder (every scan needs its `.dat` pose), one `.txt` file
/// (its sibling `.dat` is used when present), or a stream (no pose).
pub(crate) fn open_riegl(input: Input, ctx: Ctx, opts: &ReadOptions) -> Result<RieglBackend> {
    let mut b = ScanFolder::new(RieglText::default(), &ctx);
    match input {
        Input::Path(path) if path.is_dir() => {
            b.folder = true;
            for scan in list_scans(&path, "txt", opts.scans.as_ref())? {
                let dat = scan.sibling("dat");
                if !dat.is_file() {
                    return Err(missing_pose(&dat));
                }
                let pose = read_riegl_pose(&dat)?;
                let name = scan.path.display().to_string();
                b.push_scan(Input::Path(scan.path.clone()), name, scan.stem(), Some((pose, "dat")));
            }
        }
        Input::Path(path) => {
            let scan = ScanFile { number: 0, path: path.clone() };
            let dat = scan.sibling("dat");
            let pose = if dat.is_file() { Some((read_riegl_pose(&dat)?, "dat")) } else { None };
            b.push_scan(Input::Path(path), ctx.name.clone(), scan.stem(), pose);
        }
        stream @ Input::Stream(_) => b.push_scan(stream, ctx.name.clone(), ctx.name.clone(), None),
    }
    Ok(b)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rmap_geom::Matrix4;

    #[test]
    fn riegl_frame_is_ours() {
        assert_eq!(point_from_riegl(1.0, 2.0, 3.0), Point3::new(1.0, 2.0, 3.0));
    }

    #[test]
    fn matrix4_to_euler_inverts_euler_to_matrix4() {
        for theta in [[0.1, 0.2, 0.3], [-2.0, 1.2, 3.0], [0.5, 2.0, -1.0]] {
            let r = euler_to_matrix3(theta);
            let mut m = [0.0; 16];
            m[..3].copy_from_slice(r.column(0).as_slice());
            m[4..7].copy_from_slice(r.column(1).as_slice());
            m[8..11].copy_from_slice(r.column(2).as_slice());
            m[15] = 1.0;
            let (back, _) = matrix4_to_euler(&m);
            assert!((euler_to_matrix3(back) - r).norm() < 1e-9, "{theta:?} -> {back:?}");
        }
    }

    /// Through all of 3DTK's steps, a Riegl pose matrix (row-major, metres) comes out
    /// as itself in our frame, since Riegl's frame is ours.
    #[test]
    fn pose_round_trips_through_3dtk() {
        let dir = tempfile::tempdir().unwrap();
        let want = Pose::new(Vector3::new(3.0, -4.5, 1.25), Vector3::new(0.1, -0.3, 2.5));
        let m: Matrix4 = want.to_homogeneous();
        let text: String = (0..4)
            .map(|r| {
                (0..4).map(|c| format!("{:.12}", m[(r, c)])).collect::<Vec<_>>().join(" ") + "\n"
            })
            .collect();
        let path = dir.path().join("scan000.dat");
        std::fs::write(&path, text).unwrap();
        let got = read_riegl_pose(&path).unwrap();
        assert!((got.to_homogeneous() - m).norm() < 1e-9, "{got:?}");
    }
}
