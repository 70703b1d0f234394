//! Scan-folder and scan-graph readers (uos, riegl_txt, OctoMap .graph and .log) against
//! the real data in `RMAP_DATA` and against small hand-written fixtures.

use std::collections::HashMap;
use std::io::Cursor;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Rotation3, Vector3};
use rmap_io::{Format, ReadOptions, Reader, Scan, read_all};
use rmap_testdata::data_dir;

type Point3 = nalgebra::Point3<f64>;

/// 3DTK points of a `.3d` file, parsed here independently of the crate.
fn raw_3dtk_points(path: &Path) -> Vec<Vector3<f64>> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .filter_map(|l| {
            let v: Vec<f64> = l.split_whitespace().take(3).map(|t| t.parse().unwrap()).collect();
            (v.len() == 3).then(|| Vector3::new(v[0], v[1], v[2]))
        })
        .collect()
}

/// 3DTK's pose of a `.pose` file: R = Rx·Ry·Rz (degrees), t in cm — built here from
/// axis rotations, independently of the crate's closed-form matrix.
fn raw_3dtk_pose(path: &Path) -> (Matrix3<f64>, Vector3<f64>) {
    let v: Vec<f64> = std::fs::read_to_string(path)
        .unwrap()
        .split_whitespace()
        .map(|t| t.parse().unwrap())
        .collect();
    let r = |axis, deg: f64| *Rotation3::from_axis_angle(&axis, deg.to_radians()).matrix();
    let rot = r(Vector3::x_axis(), v[3]) * r(Vector3::y_axis(), v[4]) * r(Vector3::z_axis(), v[5]);
    (rot, Vector3::new(v[0], v[1], v[2]))
}

/// The documented axis map: 3DTK (x right, y up, z forward, cm) → ours (metres, z up).
fn to_ours(p: &Vector3<f64>) -> Point3 {
    Point3::new(p.z / 100.0, -p.x / 100.0, p.y / 100.0)
}

fn bounds(points: &[Point3]) -> (Point3, Point3) {
    let mut lo = Point3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY);
    let mut hi = -lo;
    for p in points {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (lo, hi)
}

/// Fraction of `query` points within `radius` of some `reference` point (voxel hash).
fn overlap(reference: &[Point3], query: &[Point3], radius: f64) -> f64 {
    let cell = |p: &Point3| {
        (
            (p.x / radius).floor() as i64,
            (p.y / radius).floor() as i64,
            (p.z / radius).floor() as i64,
        )
    };
    let mut grid: HashMap<(i64, i64, i64), Vec<Point3>> = HashMap::new();
    for p in reference {
        grid.entry(cell(p)).or_default().push(*p);
    }
    let r2 = radius * radius;
    let near = query
        .iter()
        .filter(|q| {
            let (cx, cy, cz) = cell(q);
            (-1..=1).any(|dx| {
                (-1..=1).any(|dy| {
                    (-1..=1).any(|dz| {
                        grid.get(&(cx + dx, cy + dy, cz + dz))
                            .is_some_and(|v| v.iter().any(|p| (p - *q).norm_squared() <= r2))
                    })
                })
            })
        })
        .count();
    near as f64 / query.len() as f64
}

/// The points of one `.3d` file in the sensor frame (read as a stream: no pose).
fn sensor_points(path: &Path) -> Vec<Point3> {
    let file = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    let r = Reader::new(file, "s", Format::Uos, &ReadOptions::default()).unwrap();
    let scans: Vec<Scan> = r.scans_iter().collect::<Result<_, _>>().unwrap();
    assert_eq!(scans.len(), 1);
    scans.into_iter().next().unwrap().points
}

#[test]
fn uos_folder_counts_names_and_origins() {
    let Some(data) = data_dir() else { return };
    let dir = data.join("uos_3dtk");
    let scans = read_all(&dir, &ReadOptions::default()).unwrap();
    assert_eq!(scans.len(), 3);
    for (i, s) in scans.iter().enumerate() {
        assert_eq!(s.info.index, i);
        assert_eq!(s.info.name, format!("scan{i:03}"));
        assert_eq!(s.points.len(), 81360, "{}", s.info.name);
        assert_eq!(s.skipped, 0);
        let (_, t) = raw_3dtk_pose(&dir.join(format!("scan{i:03}.pose")));
        let want = to_ours(&t);
        assert!(
            (s.info.origin - want).norm() < 1e-12,
            "{}: {} vs {want}",
            s.info.name,
            s.info.origin
        );
        assert!(s.info.pose.is_some());
    }
    // scan000's pose is the identity: its bounds are the raw file's, axis-mapped.
    let raw = raw_3dtk_points(&dir.join("scan000.3d"));
    let (lo, hi) = bounds(&raw.iter().map(to_ours).collect::<Vec<_>>());
    let (got_lo, got_hi) = bounds(&scans[0].points);
    assert!((got_lo - lo).norm() < 1e-9 && (got_hi - hi).norm() < 1e-9, "{got_lo} {got_hi}");
    // SOURCES.md: all points forward (3DTK z >= 0, our x >= 0), range <= 3276 cm.
    assert!(got_lo.x >= 0.0);
    assert!(scans[0].points.iter().all(|p| p.coords.norm() <= 32.77));
}

/// Each posed point equals 3DTK's own pipeline (R·p + t in 3DTK's frame), axis-mapped.
#[test]
fn uos_poses_match_3dtk_pipeline() {
    let Some(data) = data_dir() else { return };
    let dir = data.join("uos_3dtk");
    let scans = read_all(&dir, &ReadOptions::default()).unwrap();
    for s in &scans {
        let raw = raw_3dtk_points(&dir.join(format!("{}.3d", s.info.name)));
        let (r, t) = raw_3dtk_pose(&dir.join(format!("{}.pose", s.info.name)));
        assert_eq!(raw.len(), s.points.len());
        let worst = raw
            .iter()
            .zip(&s.points)
            .map(|(p, q)| (to_ours(&(r * p + t)) - q).norm())
            .fold(0.0, f64::max);
        assert!(worst < 1e-9, "{}: worst deviation {worst} m", s.info.name);
    }
}

#[test]
fn uos_scan_range_picks_scan_numbers() {
    let Some(data) = data_dir() else { return };
    let dir = data.join("uos_3dtk");
    let names = |range| {
        let opts = ReadOptions { scans: Some(range), ..ReadOptions::default() };
        read_all(&dir, &opts).unwrap().into_iter().map(|s| s.info.name).collect::<Vec<_>>()
    };
    assert_eq!(names(0..2), ["scan000", "scan001"]);
    assert_eq!(names(1..3), ["scan001", "scan002"]);
    assert_eq!(names(2..100), ["scan002"]);
    let opts = ReadOptions { scans: Some(5..9), ..ReadOptions::default() };
    let err = read_all(&dir, &opts).unwrap_err().to_string();
    assert!(err.contains("uos_3dtk") && err.contains("5..9"), "{err}");
}

/// The overlap check: with both poses applied, about 82% of scan001's points lie
/// within 10 cm of a scan000 point. A wrong axis map or a pose applied in the wrong
/// frame falls far below.
#[test]
fn uos_posed_scans_overlap() {
    let Some(data) = data_dir() else { return };
    let dir = data.join("uos_3dtk");
    let opts = ReadOptions { scans: Some(0..2), ..ReadOptions::default() };
    let scans = read_all(&dir, &opts).unwrap();
    let f = overlap(&scans[0].points, &scans[1].points, 0.10);
    println!("posed overlap scan001 -> scan000 within 10 cm: {f:.4}");
    assert!((0.78..=0.86).contains(&f), "overlap {f}");

    // Wrong frame: 3DTK's pose (rotation and cm translation) used unconjugated on our
    // axis-mapped points.
    let (r0, t0) = raw_3dtk_pose(&dir.join("scan000.pose"));
    let (r1, t1) = raw_3dtk_pose(&dir.join("scan001.pose"));
    let in_3dtk_frame = |pts: Vec<Point3>, r: Matrix3<f64>, t: Vector3<f64>| -> Vec<Point3> {
        pts.into_iter().map(|p| Point3::from(r * p.coords + t / 100.0)).collect()
    };
    let f_wrong_frame = overlap(
        &in_3dtk_frame(sensor_points(&dir.join("scan000.3d")), r0, t0),
        &in_3dtk_frame(sensor_points(&dir.join("scan001.3d")), r1, t1),
        0.10,
    );
    // Wrong axis map: points with y and z swapped, (x, z, y)/100, under our poses.
    let swapped = |name: &str, s: &Scan| -> Vec<Point3> {
        let pose = s.info.pose.unwrap();
        raw_3dtk_points(&dir.join(name))
            .iter()
            .map(|p| pose * Point3::new(p.x / 100.0, p.z / 100.0, p.y / 100.0))
            .collect()
    };
    let f_wrong_map =
        overlap(&swapped("scan000.3d", &scans[0]), &swapped("scan001.3d", &scans[1]), 0.10);
    // No pose at all (scan001 is 1.6 m ahead of scan000).
    let f_unposed = overlap(
        &sensor_points(&dir.join("scan000.3d")),
        &sensor_points(&dir.join("scan001.3d")),
        0.10,
    );
    println!(
        "wrong frame: {f_wrong_frame:.4}, wrong axis map: {f_wrong_map:.4}, unposed: {f_unposed:.4}"
    );
    assert!(f_wrong_frame < 0.6, "pose in the wrong frame still overlaps {f_wrong_frame}");
    assert!(f_wrong_map < 0.6, "wrong axis map still overlaps {f_wrong_map}");
    assert!(f_unposed < 0.6, "unposed still overlaps {f_unposed}");
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn uos_frames_last_matrix_wins_over_pose() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "scan000.3d", "3 x 1\n100 200 300\n# comment\n0 0 0 7\n");
    write(dir.path(), "scan000.pose", "1000 1000 1000\n0 90 0\n");
    // Column-major 4x4 + type: first a junk translation, last a 100 cm shift along 3DTK x.
    write(
        dir.path(),
        "scan000.frames",
        "1 0 0 0 0 1 0 0 0 0 1 0 555 0 0 1 2\n1 0 0 0 0 1 0 0 0 0 1 0 100 0 0 1 2\n",
    );
    let scans = read_all(dir.path(), &ReadOptions::default()).unwrap();
    assert_eq!(scans.len(), 1);
    // 3DTK x right = our −y, so the shift is (0, −1, 0).
    assert!((scans[0].info.origin - Point3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
    let want = [Point3::new(3.0, -2.0, 2.0), Point3::new(0.0, -1.0, 0.0)];
    assert_eq!(scans[0].points.len(), 2);
    for (p, w) in scans[0].points.iter().zip(want) {
        assert!((p - w).norm() < 1e-12, "{p} vs {w}");
    }
    let r = Reader::from_path(dir.path(), &ReadOptions::default()).unwrap();
    let details = r.details();
    assert!(
        details.iter().any(|(k, v)| k == "pose_sources" && v == "scan000:frames"),
        "{details:?}"
    );
}

#[test]
fn uos_pose_rotation_degrees() {
    // θy = 90°: 3DTK's Ry maps its z (forward) onto its x (right): our x onto −y.
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "scan000.3d", "0 0 100\n");
    write(dir.path(), "scan000.pose", "0 0 0\n0 90 0\n");
    let scans = read_all(dir.path(), &ReadOptions::default()).unwrap();
    assert!(
        (scans[0].points[0] - Point3::new(0.0, -1.0, 0.0)).norm() < 1e-12,
        "{}",
        scans[0].points[0]
    );
}

#[test]
fn uos_lone_file_uses_sibling_pose_or_none() {
    let dir = tempfile::tempdir().unwrap();
    let f = write(dir.path(), "scan007.3d", "100 0 0\n");
    let s = read_all(&f, &ReadOptions::default()).unwrap();
    assert_eq!(s[0].info.pose, None);
    assert_eq!(s[0].points, [Point3::new(0.0, -1.0, 0.0)]);
    write(dir.path(), "scan007.pose", "0 0 500\n0 0 0\n");
    let s = read_all(&f, &ReadOptions::default()).unwrap();
    assert_eq!(s[0].points, [Point3::new(5.0, -1.0, 0.0)]);
}

fn err_of(path: &Path, format: Option<Format>) -> String {
    let opts = ReadOptions { format, ..ReadOptions::default() };
    let e = read_all(path, &opts).unwrap_err().to_string();
    assert!(!e.contains('\n'), "error is not one line: {e}");
    e
}

#[test]
fn uos_bad_input_names_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "scan000.3d", "1 2 3\n");
    write(dir.path(), "scan001.3d", "1 2 3\n");
    write(dir.path(), "scan000.pose", "0 0 0\n0 0 0\n");
    let e = err_of(dir.path(), None);
    assert!(e.contains("scan001.pose") && e.contains("missing"), "{e}");

    write(dir.path(), "scan001.pose", "0 0 0\n0 0\n");
    let e = err_of(dir.path(), None);
    assert!(e.contains("scan001.pose: line 2") && e.contains("found 5"), "{e}");

    write(dir.path(), "scan001.pose", "0 0 0\n0 0 0\n");
    write(dir.path(), "scan001.3d", "");
    let e = err_of(dir.path(), None);
    assert!(e.contains("scan001.3d") && e.contains("no points"), "{e}");

    write(dir.path(), "scan001.3d", "1 2 3\n4 5 6\n7 8\n");
    let e = err_of(dir.path(), None);
    assert!(e.contains("scan001.3d: line 3"), "{e}");

    std::fs::write(dir.path().join("scan001.3d"), b"\x7fELF\x02\x01\x00\x00binary").unwrap();
    let e = err_of(dir.path(), None);
    assert!(e.contains("scan001.3d: line 1") && e.contains("binary"), "{e}");

    let lots: String = (0..11).map(|i| format!("header {i}\n")).collect::<String>() + "1 2 3\n";
    write(dir.path(), "scan001.3d", &lots);
    let e = err_of(dir.path(), None);
    assert!(e.contains("scan001.3d: line 11"), "{e}");
}

#[test]
fn uos_strict_rejects_nan_and_default_counts_it() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "scan000.3d", "1 2 3\nnan 0 0\n4 5 6\n");
    write(dir.path(), "scan000.pose", "0 0 0\n0 0 0\n");
    let s = read_all(dir.path(), &ReadOptions::default()).unwrap();
    assert_eq!((s[0].points.len(), s[0].skipped), (2, 1));
    let opts = ReadOptions { strict: true, ..ReadOptions::default() };
    let e = read_all(dir.path(), &opts).unwrap_err().to_string();
    assert!(e.contains("scan000.3d: line 2"), "{e}");
}

/// A riegl_txt folder, hand-written to scan_io_riegl_txt.cc: count line, then
/// `x y z range theta phi reflectance` in metres; pose a row-major 4×4 in `.dat`.
#[test]
fn riegl_folder_fixture() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "scan000.txt", "2\n1 0 0 1 0 0 0.5\n0 2 3 3.6 0 0 0.7\n");
    // 90° about z, then a shift of (10, 20, 30) m.
    write(dir.path(), "scan000.dat", "0 -1 0 10\n1 0 0 20\n0 0 1 30\n0 0 0 1\n");
    write(dir.path(), "scan001.txt", "1\n5 5 5 0 0 0 0\n");
    write(dir.path(), "scan001.dat", "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n");
    assert_eq!(Format::from_path(dir.path()).unwrap(), Format::RieglTxt);
    let scans = read_all(dir.path(), &ReadOptions::default()).unwrap();
    assert_eq!(scans.len(), 2);
    assert!((scans[0].info.origin - Point3::new(10.0, 20.0, 30.0)).norm() < 1e-9);
    let want = [Point3::new(10.0, 21.0, 30.0), Point3::new(8.0, 20.0, 33.0)];
    for (p, w) in scans[0].points.iter().zip(want) {
        assert!((p - w).norm() < 1e-9, "{p} vs {w}");
    }
    assert!((scans[1].points[0] - Point3::new(5.0, 5.0, 5.0)).norm() < 1e-9);
    let opts = ReadOptions { scans: Some(1..2), ..ReadOptions::default() };
    assert_eq!(read_all(dir.path(), &opts).unwrap()[0].info.name, "scan001");
}

/// Only folder detection picks riegl_txt: a lone `.dat` (OctoMap's plain scans) or
/// `.txt` file stays plain XYZ text.
#[test]
fn riegl_only_by_folder() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "scan000.txt", "1\n1 2 3 4 5 6 7\n");
    let dat = write(dir.path(), "scan000.dat", "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n");
    assert_eq!(Format::from_path(dir.path()).unwrap(), Format::RieglTxt);
    assert_eq!(Format::from_path(&dat).unwrap(), Format::Xyz);
    assert_eq!(Format::from_path(&dir.path().join("scan000.txt")).unwrap(), Format::Xyz);
    // Named explicitly, a lone riegl file uses its sibling pose.
    let opts = ReadOptions { format: Some(Format::RieglTxt), ..ReadOptions::default() };
    let s = read_all(dir.path().join("scan000.txt"), &opts).unwrap();
    assert_eq!(s[0].points, [Point3::new(1.0, 2.0, 3.0)]);
    assert!(s[0].info.pose.is_some());
}

#[test]
fn riegl_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "scan000.txt", "3\n1 0 0 1 0 0 0.5\n0 2 3 3.6 0 0 0.7\n");
    write(dir.path(), "scan000.dat", "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n");
    let e = err_of(dir.path(), None);
    assert!(
        e.contains("scan000.txt: line 1") && e.contains("says 3") && e.contains("holds 2"),
        "{e}"
    );

    write(dir.path(), "scan000.txt", "1\n1 0 0\n");
    let e = err_of(dir.path(), None);
    assert!(e.contains("scan000.txt: line 2") && e.contains("found 3"), "{e}");

    write(dir.path(), "scan000.txt", "");
    let e = err_of(dir.path(), None);
    assert!(e.contains("scan000.txt") && e.contains("no point count"), "{e}");

    write(dir.path(), "scan000.txt", "1\n1 0 0 1 0 0 0.5\n");
    write(dir.path(), "scan000.dat", "1 0 0 0\n0 1 0 0\n");
    let e = err_of(dir.path(), None);
    assert!(e.contains("scan000.dat: line 2") && e.contains("found 8"), "{e}");

    std::fs::remove_file(dir.path().join("scan000.dat")).unwrap();
    let e = err_of(dir.path(), None);
    assert!(e.contains("scan000.dat") && e.contains("missing"), "{e}");
}

#[test]
fn graph_spherical_scan() {
    let Some(data) = data_dir() else { return };
    let path = data.join("octomap/spherical_scan.graph");
    let r = Reader::from_path(&path, &ReadOptions::default()).unwrap();
    assert_eq!(r.format(), Format::Graph);
    let scans: Vec<Scan> = r.scans_iter().collect::<Result<_, _>>().unwrap();
    assert_eq!(scans.len(), 1);
    let s = &scans[0];
    assert_eq!(s.points.len(), 10201);
    let center = Point3::new(1.0, 0.0, -0.5);
    assert_eq!(s.info.origin, center);
    let pose = s.info.pose.unwrap();
    assert!(pose.rotation.angle() < 1e-12);
    let (lo, hi) = s
        .points
        .iter()
        .map(|p| (p - center).norm())
        .fold((f64::MAX, 0.0f64), |(lo, hi), d| (lo.min(d), hi.max(d)));
    println!("sphere radius range: {lo:.6} .. {hi:.6}");
    assert!((lo - 4.01).abs() < 1e-4 && (hi - 4.01).abs() < 1e-4, "radius range {lo}..{hi}");
}

/// One graph node: its points, translation and quaternion (w, x, y, z).
type GraphNode = (Vec<[f64; 3]>, [f64; 3], [f64; 4]);

/// A small valid `.graph`, written here to OctoMap's layout.
fn graph_bytes(nodes: &[GraphNode]) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend((nodes.len() as u32).to_le_bytes());
    for (id, (pts, t, q)) in nodes.iter().enumerate() {
        b.extend((pts.len() as u32).to_le_bytes());
        for p in pts {
            b.extend(3i32.to_le_bytes());
            p.iter().for_each(|v| b.extend(v.to_le_bytes()));
        }
        b.extend(3i32.to_le_bytes());
        t.iter().for_each(|v| b.extend(v.to_le_bytes()));
        b.extend(4i32.to_le_bytes());
        q.iter().for_each(|v| b.extend(v.to_le_bytes()));
        b.extend((id as u32).to_le_bytes());
    }
    b.extend(0u32.to_le_bytes());
    b
}

#[test]
fn graph_two_nodes_with_rotation_and_stream() {
    let h = std::f64::consts::FRAC_1_SQRT_2;
    // Node 1: 90° about z (w = cos 45°, z = sin 45°), shifted by (0, 0, 1).
    let bytes = graph_bytes(&[
        (vec![[1.0, 2.0, 3.0]], [0.0; 3], [1.0, 0.0, 0.0, 0.0]),
        (vec![[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], [0.0, 0.0, 1.0], [h, 0.0, 0.0, h]),
    ]);
    let opts = ReadOptions { chunk_size: 1, ..ReadOptions::default() };
    let r = Reader::new(Cursor::new(bytes.clone()), "g", Format::Graph, &opts).unwrap();
    let scans: Vec<Scan> = r.scans_iter().collect::<Result<_, _>>().unwrap();
    assert_eq!(scans.len(), 2);
    assert_eq!(scans[0].points, [Point3::new(1.0, 2.0, 3.0)]);
    let want = [Point3::new(0.0, 1.0, 1.0), Point3::new(-1.0, 0.0, 1.0)];
    for (p, w) in scans[1].points.iter().zip(want) {
        assert!((p - w).norm() < 1e-12, "{p} vs {w}");
    }
    let opts = ReadOptions { scans: Some(1..2), ..ReadOptions::default() };
    let r = Reader::new(Cursor::new(bytes), "g", Format::Graph, &opts).unwrap();
    let scans: Vec<Scan> = r.scans_iter().collect::<Result<_, _>>().unwrap();
    assert_eq!((scans.len(), scans[0].points.len()), (1, 2));
}

fn graph_err(bytes: Vec<u8>) -> String {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.graph");
    std::fs::write(&p, bytes).unwrap();
    let e = err_of(&p, None);
    assert!(e.contains("bad.graph: byte "), "{e}");
    e
}

#[test]
fn graph_bad_input() {
    let good = graph_bytes(&[(vec![[1.0, 2.0, 3.0]; 10], [0.0; 3], [1.0, 0.0, 0.0, 0.0])]);
    // Truncated inside the points: the count runs past the end.
    let e = graph_err(good[..100].to_vec());
    assert!(e.contains("byte 4") && e.contains("truncated") && e.contains("10 points"), "{e}");
    // Truncated inside the pose.
    let e = graph_err(good[..good.len() - 20].to_vec());
    assert!(e.contains("truncated"), "{e}");
    // A lying count (4 billion points) is caught before anything is allocated.
    let mut lying = good.clone();
    lying[4..8].copy_from_slice(&u32::MAX.to_le_bytes());
    let e = graph_err(lying);
    assert!(e.contains("byte 4") && e.contains("4294967295 points"), "{e}");
    // A wrong component marker (not an OctoMap graph).
    let mut marker = good.clone();
    let pose_at = 8 + 10 * 28;
    marker[pose_at..pose_at + 4].copy_from_slice(&7i32.to_le_bytes());
    let e = graph_err(marker);
    assert!(e.contains(&format!("byte {pose_at}")) && e.contains("component count 7"), "{e}");
    // A zero quaternion.
    let mut zero_q = good.clone();
    let q_at = pose_at + 4 + 24 + 4;
    zero_q[q_at..q_at + 8].copy_from_slice(&0f64.to_le_bytes());
    let e = graph_err(zero_q);
    assert!(e.contains("quaternion"), "{e}");
    // Empty, and text given as a graph.
    let e = graph_err(Vec::new());
    assert!(e.contains("empty"), "{e}");
    let e = graph_err(b"1 2 3\n4 5 6\n".to_vec());
    assert!(e.contains("truncated"), "{e}");
}

/// The plain log: `NODE x y z roll pitch yaw`, then points (octomap ScanGraph::readPlainASCII).
#[test]
fn graph_log_fixture() {
    let dir = tempfile::tempdir().unwrap();
    let (roll, pitch, yaw) = (0.3_f64, -0.2_f64, 1.1_f64);
    let text = format!(
        "# a log\nNODE 0 0 0 0 0 0\n1 2 3\n\n4 5 6 extra\nNODE 1 2 3 {roll} {pitch} {yaw}\n 99 99 99 (skipped: leading space)\n1 0 0\n"
    );
    let p = write(dir.path(), "run.log", &text);
    let scans = read_all(&p, &ReadOptions::default()).unwrap();
    assert_eq!(scans.len(), 2);
    assert_eq!(scans[0].points, [Point3::new(1.0, 2.0, 3.0), Point3::new(4.0, 5.0, 6.0)]);
    assert_eq!(scans[1].info.origin, Point3::new(1.0, 2.0, 3.0));
    let r = |axis, a| *Rotation3::from_axis_angle(&axis, a).matrix();
    let rot = r(Vector3::z_axis(), yaw) * r(Vector3::y_axis(), pitch) * r(Vector3::x_axis(), roll);
    let want = Point3::from(rot * Vector3::new(1.0, 0.0, 0.0) + Vector3::new(1.0, 2.0, 3.0));
    assert_eq!(scans[1].points.len(), 1);
    assert!((scans[1].points[0] - want).norm() < 1e-12, "{} vs {want}", scans[1].points[0]);

    let e = err_of(&write(dir.path(), "a.log", "1 2 3\n"), None);
    assert!(e.contains("a.log: line 1") && e.contains("before the first NODE"), "{e}");
    let e = err_of(&write(dir.path(), "b.log", "NODE 1 2 3\n"), None);
    assert!(e.contains("b.log: line 1") && e.contains("found 3"), "{e}");
    let e = err_of(&write(dir.path(), "c.log", ""), None);
    assert!(e.contains("c.log") && e.contains("no NODE"), "{e}");
    let e = err_of(&write(dir.path(), "d.log", "NODE 0 0 0 0 0 0\n1 2\n"), None);
    assert!(e.contains("d.log: line 2"), "{e}");
    let bin = dir.path().join("e.log");
    std::fs::write(&bin, b"NODE 0 0 0 0 0 0\n\x00\x01\x02\x03\n").unwrap();
    let e = err_of(&bin, None);
    assert!(e.contains("e.log: line 2") && e.contains("binary"), "{e}");
}
