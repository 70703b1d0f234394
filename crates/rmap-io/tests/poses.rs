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
