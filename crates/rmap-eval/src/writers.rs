//! Writing simulated scans as files other tools read: PLY, PCD, or a 3DTK
//! folder with poses. Every file is written to a temporary name beside its
//! target and renamed into place, so a failed run leaves no half-written file.

use std::io::Write;
use std::path::{Path, PathBuf};

use rmap_geom::{Matrix3, Point3, Pose};

use crate::error::{Error, Result};
use crate::lidar::SimScan;

/// An output file format for scans.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ScanFormat {
    /// One binary little-endian PLY per scan (`scanNNN.ply`), points in the
    /// world frame (f64), the sensor origin in a `comment sensor_origin x y z` line.
    Ply,
    /// One binary PCD per scan (`scanNNN.pcd`), points in the world frame (f64)
    /// and the sensor pose in the `VIEWPOINT` line (PCL's convention: the
    /// viewpoint says where the sensor stood, it does not move the points).
    Pcd,
    /// A 3DTK folder: `scanNNN.3d` (sensor frame, cm, 3DTK's left-handed
    /// x right, y up, z forward) and `scanNNN.pose` (cm, degrees).
    Uos,
}

impl ScanFormat {
    /// Parse `ply`, `pcd` or `3dtk` (also `uos`).
    pub fn parse(s: &str) -> Result<ScanFormat> {
        match s.to_ascii_lowercase().as_str() {
            "ply" => Ok(ScanFormat::Ply),
            "pcd" => Ok(ScanFormat::Pcd),
            "3dtk" | "uos" => Ok(ScanFormat::Uos),
            _ => Err(Error::Invalid(format!(
                "unknown scan format {s:?} (expected ply, pcd or 3dtk)"
            ))),
        }
    }
}

/// The frame PLY and PCD scans are written in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ScanFrame {
    /// The world frame, each file saying where its sensor stood (PLY `comment
    /// sensor_origin`, PCD `VIEWPOINT`).
    #[default]
    World,
    /// Each scan in its sensor's frame, carrying no pose; the trajectory beside them in
    /// `poses.tum` and `poses.kitti` (read them with `--poses`).
    Sensor,
}

/// The trajectory files written beside scans in their sensor frame.
pub const POSES_FILES: [&str; 2] = ["poses.tum", "poses.kitti"];

/// Write `scans` into folder `dir` (created if missing) in `format`; returns
/// the files written, in scan order. All files appear together, or none does.
pub fn write_scans(dir: &Path, scans: &[SimScan], format: ScanFormat) -> Result<Vec<PathBuf>> {
    write_scans_in(dir, scans, format, ScanFrame::World)
}

/// [`write_scans`] in a chosen frame. In [`ScanFrame::Sensor`] the trajectory is written
/// too, as `poses.tum` (timestamp = scan number, in seconds) and `poses.kitti` (each
/// scan's sensor → world pose as the 3×4 `[R | t]`, to read without `--calib`), after the
/// scans. 3DTK scans are always in the sensor frame with their own pose files.
pub fn write_scans_in(
    dir: &Path,
    scans: &[SimScan],
    format: ScanFormat,
    frame: ScanFrame,
) -> Result<Vec<PathBuf>> {
    if format == ScanFormat::Uos && frame == ScanFrame::Sensor {
        return Err(Error::Invalid(
            "3DTK scans are always written in the sensor frame, with their .pose files".into(),
        ));
    }
    let sensor = frame == ScanFrame::Sensor;
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let mut written = Vec::new();
    let mut files = Vec::new();
    let mut add = |path: PathBuf, body: &dyn Fn(&mut dyn Write) -> std::io::Result<()>| {
        let mut out = rmap_io::AtomicFile::create(&path).map_err(|e| io_error(&path, e))?;
        body(&mut out).map_err(|e| io_error(&path, rmap_io::Error::io(out.name(), e)))?;
        files.push(out);
        written.push(path);
        Ok::<(), Error>(())
    };
    for s in scans {
        let stem = format!("scan{:03}", s.index);
        match format {
            ScanFormat::Ply => add(dir.join(format!("{stem}.ply")), &|w| write_ply(w, s, sensor))?,
            ScanFormat::Pcd => add(dir.join(format!("{stem}.pcd")), &|w| write_pcd(w, s, sensor))?,
            ScanFormat::Uos => {
                add(dir.join(format!("{stem}.3d")), &|w| write_3d(w, s))?;
                add(dir.join(format!("{stem}.pose")), &|w| {
                    let (t, r) = pose_to_uos(&s.pose);
                    writeln!(w, "{:.6} {:.6} {:.6}", t[0], t[1], t[2])?;
                    writeln!(w, "{:.9} {:.9} {:.9}", r[0], r[1], r[2])
                })?;
            }
        }
    }
    if sensor {
        add(dir.join(POSES_FILES[0]), &|w| {
            rmap_io::write_tum(w, scans.iter().map(|s| (s.index as f64, &s.pose)))
        })?;
        add(dir.join(POSES_FILES[1]), &|w| rmap_io::write_kitti(w, scans.iter().map(|s| &s.pose)))?;
    }
    rmap_io::commit_all(files).map_err(|e| io_error(dir, e))?;
    Ok(written)
}

/// A scan's points in the frame it is written in.
fn frame_points(s: &SimScan, sensor: bool) -> Vec<Point3> {
    if sensor {
        let inv = s.pose.inverse();
        s.points.iter().map(|p| inv * p).collect()
    } else {
        s.points.clone()
    }
}

/// An rmap-io error as this crate's (naming its file; `path` for any other error).
pub(crate) fn io_error(path: &Path, e: rmap_io::Error) -> Error {
    match e {
        rmap_io::Error::Io { name, err, .. } => Error::io(name, err),
        other => Error::io(path, std::io::Error::other(other.to_string())),
    }
}

/// Write `path` whole or not at all, through [`rmap_io::AtomicFile`] (a temporary
/// sibling renamed into place on success; a link followed, a device written through).
pub fn atomic_write(
    path: &Path,
    body: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<()> {
    commit(stage(path, body)?, path)
}

/// Open `path` and write it with `body`, not committed: it appears when the caller commits
/// it ([`rmap_io::AtomicFile::commit`], or with others through [`rmap_io::commit_all`]).
pub fn stage(
    path: &Path,
    body: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<rmap_io::AtomicFile> {
    let mut out = rmap_io::AtomicFile::create(path).map_err(|e| io_error(path, e))?;
    body(&mut out).map_err(|e| io_error(path, rmap_io::Error::io(out.name(), e)))?;
    Ok(out)
}

/// Commit one output staged by [`stage`].
pub(crate) fn commit(out: rmap_io::AtomicFile, path: &Path) -> Result<()> {
    out.commit().map_err(|e| io_error(path, e))
}

fn write_ply(w: &mut dyn Write, s: &SimScan, sensor: bool) -> std::io::Result<()> {
    let o = s.origin();
    let frame = if sensor {
        "comment sensor frame: the pose is in poses.tum and poses.kitti\n".to_owned()
    } else {
        format!("comment sensor_origin {:.6} {:.6} {:.6}\n", o.x, o.y, o.z)
    };
    write!(
        w,
        "ply\nformat binary_little_endian 1.0\ncomment rmap simulate scan {}\n\
         {frame}element vertex {}\n\
         property double x\nproperty double y\nproperty double z\nend_header\n",
        s.index,
        s.points.len()
    )?;
    for p in &frame_points(s, sensor) {
        for v in [p.x, p.y, p.z] {
            w.write_all(&v.to_le_bytes())?;
        }
    }
    Ok(())
}

fn write_pcd(w: &mut dyn Write, s: &SimScan, sensor: bool) -> std::io::Result<()> {
    let pose = if sensor { Pose::identity() } else { s.pose };
    let t = pose.translation.vector;
    let q = pose.rotation;
    let n = s.points.len();
    write!(
        w,
        "# .PCD v0.7 - rmap simulate scan {}\nVERSION 0.7\nFIELDS x y z\nSIZE 8 8 8\nTYPE F F F\nCOUNT 1 1 1\n\
         WIDTH {n}\nHEIGHT 1\nVIEWPOINT {:.6} {:.6} {:.6} {:.9} {:.9} {:.9} {:.9}\nPOINTS {n}\nDATA binary\n",
        s.index, t.x, t.y, t.z, q.w, q.i, q.j, q.k
    )?;
    for p in &frame_points(s, sensor) {
        for v in [p.x, p.y, p.z] {
            w.write_all(&v.to_le_bytes())?;
        }
    }
    Ok(())
}

fn write_3d(w: &mut dyn Write, s: &SimScan) -> std::io::Result<()> {
    let inv = s.pose.inverse();
    for p in &s.points {
        let u = to_uos(&(inv * p));
        writeln!(w, "{:.3} {:.3} {:.3}", u.x, u.y, u.z)?;
    }
    Ok(())
}

/// Our frame (metres, x forward, y left, z up) to 3DTK's (cm, x right, y up,
/// z forward): (x, y, z) → 100·(−y, z, x).
pub fn to_uos(p: &Point3) -> Point3 {
    Point3::new(-p.y * 100.0, p.z * 100.0, p.x * 100.0)
}

/// The change of basis of [`to_uos`] without the scale.
fn uos_basis() -> Matrix3 {
    Matrix3::new(0.0, -1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0)
}

/// A pose as 3DTK writes it: translation in cm and angles (rx, ry, rz) in
/// degrees with R = Rx·Ry·Rz, both in 3DTK's frame.
pub fn pose_to_uos(pose: &Pose) -> ([f64; 3], [f64; 3]) {
    let c = uos_basis();
    let r = c * pose.rotation.to_rotation_matrix().matrix() * c.transpose();
    let t = to_uos(&Point3::from(pose.translation.vector));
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

/// The inverse of [`pose_to_uos`]: a 3DTK pose back in our frame (for checks).
pub fn pose_from_uos(t: [f64; 3], r: [f64; 3]) -> Pose {
    use nalgebra::{Rotation3, UnitQuaternion, Vector3};
    let rot = Rotation3::from_axis_angle(&Vector3::x_axis(), r[0].to_radians())
        * Rotation3::from_axis_angle(&Vector3::y_axis(), r[1].to_radians())
        * Rotation3::from_axis_angle(&Vector3::z_axis(), r[2].to_radians());
    let c = uos_basis();
    let ours = c.transpose() * rot.matrix() * c;
    let tr = Vector3::new(t[2], -t[0], t[1]) / 100.0;
    Pose::from_parts(
        tr.into(),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(ours)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use rmap_geom::Vector3;

    #[test]
    fn uos_pose_round_trips() {
        for (yaw, pitch, roll) in [(0.3, 0.0, 0.0), (-2.0, 0.1, -0.2), (3.0, -0.4, 0.5)] {
            let p = Pose::new(Vector3::new(12.5, -3.0, 1.9), Vector3::new(roll, pitch, yaw));
            let (t, r) = pose_to_uos(&p);
            let q = pose_from_uos(t, r);
            let x = Point3::new(4.0, -7.0, 2.0);
            assert!((p * x - q * x).norm() < 1e-9, "{yaw} {pitch} {roll}");
        }
        // A pure yaw about our z is a rotation about 3DTK's y.
        let (_, r) = pose_to_uos(&Pose::new(Vector3::zeros(), Vector3::new(0.0, 0.0, 0.5)));
        assert!(
            r[0].abs() < 1e-9
                && r[2].abs() < 1e-9
                && (r[1].abs() - 0.5f64.to_degrees()).abs() < 1e-9
        );
    }

    #[test]
    fn the_3dtk_frame_is_x_right_y_up_z_forward() {
        let u = to_uos(&Point3::new(1.0, 2.0, 3.0));
        assert_eq!((u.x, u.y, u.z), (-200.0, 300.0, 100.0));
    }
}
