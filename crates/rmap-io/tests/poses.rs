//! Poses files against real data: the Stanford bunny's `.conf` convention, checked by how
//! well the registered views overlap.

use std::collections::HashMap;
use std::path::PathBuf;

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use rmap_io::{ReadOptions, Trajectory, pair_inputs, read_all};
use rmap_testdata::data;

type Point3 = nalgebra::Point3<f64>;

const VIEWS: [&str; 4] = ["bun000.ply", "bun045.ply", "bun090.ply", "bun315.ply"];

/// Points of `b` within `radius` of a point of `a`, as a fraction of `b` (a grid of
/// `radius` cells: the neighbours are in the 27 cells around a point's own).
fn overlap(a: &[Point3], b: &[Point3], radius: f64) -> f64 {
    let cell = |p: &Point3| {
        [
            (p.x / radius).floor() as i64,
            (p.y / radius).floor() as i64,
            (p.z / radius).floor() as i64,
        ]
    };
    let mut grid: HashMap<[i64; 3], Vec<Point3>> = HashMap::new();
    for p in a {
        grid.entry(cell(p)).or_default().push(*p);
    }
    let near = b
        .iter()
        .filter(|p| {
            let c = cell(p);
            (-1..=1).any(|dx| {
                (-1..=1).any(|dy| {
                    (-1..=1).any(|dz| {
                        grid.get(&[c[0] + dx, c[1] + dy, c[2] + dz])
                            .is_some_and(|v| v.iter().any(|q| (q - *p).norm() <= radius))
                    })
                })
            })
        })
        .count();
    near as f64 / b.len() as f64
}

/// The `bmesh` lines of bun.conf, parsed here: (file, t, q as x y z w).
fn conf_lines(path: &std::path::Path) -> HashMap<String, (Vector3<f64>, UnitQuaternion<f64>)> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .filter_map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            (f.first() == Some(&"bmesh")).then(|| {
                let v: Vec<f64> = f[2..].iter().map(|t| t.parse().unwrap()).collect();
                let q = UnitQuaternion::from_quaternion(Quaternion::new(v[6], v[3], v[4], v[5]));
                (f[1].to_owned(), (Vector3::new(v[0], v[1], v[2]), q))
            })
        })
        .collect()
}

#[test]
fn stanford_conf_registers_the_bunny_views() {
    let Some(dir) = data("stanford_bunny") else { return };
    let conf = dir.join("bun.conf");
    let paths: Vec<PathBuf> = VIEWS.iter().map(|v| dir.join(v)).collect();
    let trajectory = Trajectory::read(&conf, None, None).unwrap();
    let opts = pair_inputs(trajectory, &paths, &ReadOptions::default()).unwrap();
    let placed: Vec<Vec<Point3>> =
        paths.iter().zip(&opts).map(|(p, o)| read_all(p, o).unwrap().remove(0).points).collect();
    // The same views as stored, and placed by the other reading of the quaternion
    // (world = R(q)·p + t), both built here from the raw lines.
    let raw: Vec<Vec<Point3>> = paths
        .iter()
        .map(|p| read_all(p, &ReadOptions::default()).unwrap().remove(0).points)
        .collect();
    let lines = conf_lines(&conf);
    let other: Vec<Vec<Point3>> = VIEWS
        .iter()
        .zip(&raw)
        .map(|(v, pts)| {
            let (t, q) = lines[*v];
            pts.iter().map(|p| q * p + t).collect()
        })
        .collect();
    // The conjugate, built here too: the reader's points must be R(q)ᵀ·p + t.
    for ((v, pts), got) in VIEWS.iter().zip(&raw).zip(&placed) {
        let (t, q) = lines[*v];
        for (p, g) in pts.iter().zip(got) {
            assert!((q.inverse() * p + t - g).norm() < 1e-12, "{v}");
        }
    }
    let mm = 0.001;
    for k in [1, 3] {
        let conf_overlap = overlap(&placed[0], &placed[k], mm);
        let other_overlap = overlap(&other[0], &other[k], mm);
        let raw_overlap = overlap(&raw[0], &raw[k], mm);
        eprintln!(
            "{} within 1 mm of bun000: R(q)ᵀ·p + t {:.3}, R(q)·p + t {:.3}, unregistered {:.3}",
            VIEWS[k], conf_overlap, other_overlap, raw_overlap
        );
        // Measured: 0.914 (bun045) and 0.796 (bun315), against 0.003 and 0.016 for R(q)·p + t
        // and 0.044 and 0.008 unregistered.
        assert!(conf_overlap > 0.75, "{}: {conf_overlap}", VIEWS[k]);
        assert!(other_overlap < 0.1, "{}: {other_overlap}", VIEWS[k]);
    }
}

#[test]
fn scans_are_counted_before_reading_and_pair_across_inputs_in_order() {
    let Some(uos) = data("uos_3dtk") else { return };
    let Some(graph) = data("octomap/spherical_scan.graph") else { return };
    let opts = ReadOptions::default();
    assert_eq!(rmap_io::count_scans(&uos, &opts).unwrap(), 3);
    assert_eq!(rmap_io::count_scans(&graph, &opts).unwrap(), 1);
    assert_eq!(rmap_io::count_scans("-", &opts).unwrap(), 1);
    let stdin_graph =
        ReadOptions { format: Some(rmap_io::Format::Graph), ..ReadOptions::default() };
    assert!(rmap_io::count_scans("-", &stdin_graph).is_err());
    // Four poses: the graph's node takes the first, the folder's scans the next three.
    let dir = tempfile::tempdir().unwrap();
    let tum = dir.path().join("p.tum");
    std::fs::write(&tum, "0 0 0 0 0 0 0 1\n1 10 0 0 0 0 0 1\n2 20 0 0 0 0 0 1\n3 30 0 0 0 0 0 1\n")
        .unwrap();
    let t = Trajectory::read(&tum, None, None).unwrap();
    let inputs = [graph.clone(), uos.clone()];
    let opts = pair_inputs(t, &inputs, &ReadOptions::default()).unwrap();
    let g = read_all(&graph, &opts[0]).unwrap();
    assert_eq!(g[0].info.origin, Point3::origin());
    let u = read_all(&uos, &opts[1]).unwrap();
    let origins: Vec<f64> = u.iter().map(|s| s.info.origin.x).collect();
    assert_eq!(origins, [10.0, 20.0, 30.0]);
    // The points are the scans' sensor-frame points moved by the given pose only.
    let raw = read_all(&uos, &ReadOptions::default()).unwrap();
    for (own, placed) in raw.iter().zip(&u) {
        let inv = own.info.pose.unwrap().inverse();
        let t = placed.info.origin.coords;
        for (p, q) in own.points.iter().zip(&placed.points).step_by(997) {
            assert!((inv * p + t - q).norm() < 1e-9);
        }
    }
}

#[test]
fn a_pcd_viewpoint_is_replaced_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let pcd = dir.path().join("v.pcd");
    std::fs::write(
        &pcd,
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\n\
         VIEWPOINT 1 2 3 1 0 0 0\nPOINTS 1\nDATA ascii\n1 0 0\n",
    )
    .unwrap();
    let tum = dir.path().join("p.tum");
    // 90° about z, at (0, 0, 5).
    let s = std::f64::consts::FRAC_1_SQRT_2;
    std::fs::write(&tum, format!("0 0 0 5 0 0 {s} {s}\n")).unwrap();
    let opts =
        pair_inputs(Trajectory::read(&tum, None, None).unwrap(), &[&pcd], &ReadOptions::default())
            .unwrap();
    let mut reader = rmap_io::Reader::from_path(&pcd, &opts[0]).unwrap();
    let mut chunk = rmap_io::Chunk::default();
    assert!(reader.read_chunk(&mut chunk).unwrap());
    // The stored point (1, 0, 0), turned to (0, 1, 0) and lifted: the VIEWPOINT plays no part.
    assert!((chunk.points[0] - Point3::new(0.0, 1.0, 5.0)).norm() < 1e-12);
    assert_eq!(reader.scans()[0].origin, Point3::new(0.0, 0.0, 5.0));
    let warnings = reader.take_warnings();
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(warnings[0].contains("--poses replaces the pose"), "{warnings:?}");
}
