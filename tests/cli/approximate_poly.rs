//! CLI tests of `rmap approximate-poly`.

use crate::need_data;
use crate::util::*;

fn summary(o: &std::process::Output) -> serde_json::Value {
    serde_json::from_str(&ok(o)).expect("summary is JSON")
}

/// A 4 m × 2.5 m wall (plane y = 3) on a 1 cm grid with a 1 m × 2 m door cut
/// out, as XYZ text: true area 8 m², convex hull 10 m².
fn wall_with_door(dir: &TestDir) -> String {
    let mut xyz = String::new();
    for i in 0..=400 {
        for j in 0..=250 {
            let (x, z) = (i as f64 * 0.01, j as f64 * 0.01);
            if !(x > 1.5 && x < 2.5 && z < 2.0) {
                xyz += &format!("{x} 3 {z}\n");
            }
        }
    }
    dir.create("wall.xyz", xyz).to_string_lossy().into_owned()
}

#[test]
fn density_mode_follows_the_door_the_hull_covers() {
    let dir = TestDir::new();
    let wall = wall_with_door(&dir);
    let out = dir.join("rects.csv");
    let s = summary(&rmap(&[
        "approximate-poly",
        &wall,
        "--mode",
        "density",
        "--out",
        out.to_str().unwrap(),
        "--format",
        "json",
    ]));
    assert_eq!(s["shapes"], 1, "one plane");
    let hull = s["hull_area_m2"].as_f64().unwrap();
    let rects = s["rect_area_m2"].as_f64().unwrap();
    assert!((hull - 10.0).abs() < 0.01, "{hull}");
    assert!((rects - 8.0).abs() < 0.2, "{rects}");
    // Every rectangle lies on the wall's plane (y = 3) and the CSV's areas add up.
    let text = std::fs::read_to_string(&out).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("min_x,min_y,min_z,max_x,max_y,max_z,points,area,source,axis,nx,ny,nz,offset")
    );
    let mut area = 0.0;
    for l in lines {
        let f: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
        assert!((f[1] - 3.0).abs() < 1e-9 && (f[4] - 3.0).abs() < 1e-9, "{l}");
        assert_eq!(f[9], 1.0, "projected along y");
        area += f[7];
    }
    assert!((area - rects).abs() < 1e-9);
    // Polygon mode on the same cloud works from the convex hull: it covers the door.
    let s = summary(&rmap(&["approximate-poly", &wall, "--zeta", "0.9", "--format", "json"]));
    assert!(s["rect_area_m2"].as_f64().unwrap() > 9.9);
}

#[test]
fn polygons_from_a_file_get_closer_as_zeta_rises() {
    let file = fixture("approx/polygons.json");
    let mut last_count = 0;
    let mut last_excess = f64::INFINITY;
    for zeta in ["0.5", "0.8", "0.9", "0.99"] {
        let s = summary(&rmap(&[
            "approximate-poly",
            "--polygons",
            &file,
            "--zeta",
            zeta,
            "--format",
            "json",
        ]));
        assert_eq!(s["shapes"], 3);
        let n = s["rectangles"].as_u64().unwrap();
        let kept = s["shape_area_m2"].as_f64().unwrap() - s["dropped_area_m2"].as_f64().unwrap();
        let excess = s["rect_area_m2"].as_f64().unwrap() - kept;
        assert!(excess >= -1e-9);
        assert!(
            n >= last_count && excess <= last_excess + 1e-12,
            "ζ {zeta}: {n} rects, excess {excess}"
        );
        (last_count, last_excess) = (n, excess);
    }
    // The same bytes twice, and as a PLY of quads.
    let dir = TestDir::new();
    let a = dir.join("a.ply");
    let b = dir.join("b.ply");
    for p in [&a, &b] {
        ok(&rmap(&["approximate-poly", "--polygons", &file, "--out", p.to_str().unwrap()]));
    }
    let text = std::fs::read_to_string(&a).unwrap();
    assert_eq!(text, std::fs::read_to_string(&b).unwrap());
    assert!(text.contains("element face"));
}

#[test]
fn segments_of_a_real_fragment_round_trip_as_polygons() {
    let frag = need_data!("rgbd/3dmatch_cloud_bin_4.ply");
    let dir = TestDir::new();
    let hulls = dir.join("hulls.json");
    let s = summary(&rmap(&[
        "approximate-poly",
        &frag,
        "--max-segments",
        "3",
        "--hulls",
        hulls.to_str().unwrap(),
        "--format",
        "json",
    ]));
    assert_eq!(s["shapes"], 3);
    assert_eq!(s["points"], 313395);
    // The hulls read back as polygons give the same approximation.
    let again = summary(&rmap(&[
        "approximate-poly",
        "--polygons",
        hulls.to_str().unwrap(),
        "--format",
        "json",
    ]));
    assert_eq!(again["rectangles"], s["rectangles"]);
    assert!(
        (again["shape_area_m2"].as_f64().unwrap() - s["shape_area_m2"].as_f64().unwrap()).abs()
            < 1e-6
    );
}

#[test]
fn density_mode_on_the_merged_3dtk_scans() {
    let scans = need_data!("uos_3dtk");
    let dir = TestDir::new();
    let und = dir.join("u.ply");
    let s = summary(&rmap(&[
        "approximate-poly",
        &scans,
        "--mode",
        "density",
        "--max-segments",
        "4",
        "--distance",
        "0.05",
        "--undefined",
        und.to_str().unwrap(),
        "--format",
        "json",
    ]));
    assert_eq!(s["shapes"], 4);
    let rect = s["rect_area_m2"].as_f64().unwrap();
    assert!(rect > 0.0 && rect < s["hull_area_m2"].as_f64().unwrap());
    let ply = std::fs::read_to_string(&und).unwrap();
    assert!(ply.contains(&format!("element vertex {}\n", s["undefined"])));
}

#[test]
fn bad_polygons_and_parameters_are_one_line_errors() {
    let dir = TestDir::new();
    let out = dir.join("r.csv");
    let o = out.to_str().unwrap();
    let nonplanar = fixture("approx/nonplanar.json");
    let bowtie = fixture("approx/bowtie.csv");
    let good = fixture("approx/polygons.json");
    fails(
        &rmap(&["approximate-poly", "--polygons", &nonplanar, "--out", o]),
        1,
        &["nonplanar.json", "polygon 1", "not planar"],
    );
    fails(
        &rmap(&["approximate-poly", "--polygons", &bowtie, "--out", o]),
        1,
        &["bowtie.csv", "self-intersecting"],
    );
    for g in ["0", "-1"] {
        fails(
            &rmap(&["approximate-poly", "--polygons", &good, "--gamma", g, "--out", o]),
            2,
            &["gamma"],
        );
    }
    fails(&rmap(&["approximate-poly", "--polygons", &good, "--zeta", "1.5"]), 2, &["zeta"]);
    let wall = dir.create("w.xyz", "0 0 0\n1 0 0\n0 1 0\n1 1 0\n");
    fails(
        &rmap(&["approximate-poly", wall.to_str().unwrap(), "--mode", "density", "--epsilon", "1"]),
        2,
        &["epsilon"],
    );
    let empty = dir.create("e.xyz", "");
    fails(
        &rmap(&["approximate-poly", empty.to_str().unwrap(), "--out", o]),
        1,
        &["e.xyz", "empty"],
    );
    let broken = dir.create("p.json", "[{\"vertices\": [[0,0,0],[1,0");
    fails(
        &rmap(&["approximate-poly", "--polygons", broken.to_str().unwrap(), "--out", o]),
        1,
        &["p.json", "line 1"],
    );
    assert_eq!(
        dir.listing(),
        vec!["e.xyz", "p.json", "w.xyz"],
        "no output (or temp file) is left behind"
    );
}

/// A right triangle with 10 km legs on z = 0, as a polygon JSON file.
fn big_triangle(dir: &TestDir) -> String {
    let json = r#"[{"vertices": [[0, 0, 0], [10000, 0, 0], [0, 10000, 0]]}]"#;
    dir.create("triangle.json", json).to_string_lossy().into_owned()
}

#[test]
fn polygon_mode_stops_at_max_rects() {
    let dir = TestDir::new();
    let tri = big_triangle(&dir);
    let out = dir.join("r.csv");
    let o = out.to_str().unwrap();
    let err = fails(
        &rmap(&["approximate-poly", "--polygons", &tri, "--max-rects", "1000", "--out", o]),
        1,
        &["triangle.json: polygon 0", "--max-rects 1000"],
    );
    // The bound area/γ is named: 5e7 m² over the default γ of 1e-5 m².
    assert!(err.contains("5.000e12"), "{err}");
    assert_eq!(dir.listing(), vec!["triangle.json"], "no half-written output");
    // The default bound holds the default γ too (it used to write a 238 MB CSV).
    fails(
        &rmap(&["approximate-poly", "--polygons", &tri, "--out", o]),
        1,
        &["--max-rects 1000000"],
    );
    assert!(!out.exists());
    // A coarser γ fits; the count is checked against the limit it had to meet.
    let s = summary(&rmap(&[
        "approximate-poly",
        "--polygons",
        &tri,
        "--gamma",
        "10000",
        "--max-rects",
        "1000",
        "--format",
        "json",
    ]));
    let n = s["rectangles"].as_u64().unwrap();
    assert!(n > 10 && n <= 1000, "{n}");
    let exact = summary(&rmap(&[
        "approximate-poly",
        "--polygons",
        &tri,
        "--gamma",
        "10000",
        "--max-rects",
        &n.to_string(),
        "--format",
        "json",
    ]));
    assert_eq!(exact["rectangles"].as_u64(), Some(n), "exactly at the limit is fine");
    fails(
        &rmap(&[
            "approximate-poly",
            "--polygons",
            &tri,
            "--gamma",
            "10000",
            "--max-rects",
            &(n - 1).to_string(),
        ]),
        1,
        &["--max-rects"],
    );
    fails(
        &rmap(&["approximate-poly", "--polygons", &tri, "--max-rects", "0"]),
        2,
        &["--max-rects"],
    );
}

/// Points on a curved surface: a bowl `z = 0.01·(x² + y²)` on a 0.5 m grid, 60 m across.
/// A plane within 5 cm of it holds a thin ring (or a small disk at the bottom).
fn bowl(dir: &TestDir) -> String {
    let mut xyz = String::new();
    for i in 0..=120 {
        for j in 0..=120 {
            let (x, y) = (i as f64 * 0.5 - 30.0, j as f64 * 0.5 - 30.0);
            xyz += &format!("{x} {y} {}\n", 0.01 * (x * x + y * y));
        }
    }
    dir.create("bowl.xyz", xyz).to_string_lossy().into_owned()
}

#[test]
fn a_segment_that_is_no_planar_patch_is_warned_about() {
    let dir = TestDir::new();
    let curved = bowl(&dir);
    let o = rmap(&[
        "approximate-poly",
        &curved,
        "--distance",
        "0.05",
        "--max-segments",
        "3",
        "--min-points",
        "50",
    ]);
    ok(&o);
    let err = stderr(&o);
    let warned: Vec<&str> = err.lines().filter(|l| l.contains("convex hull")).collect();
    assert_eq!(warned.len(), 3, "every ring is warned about: {err}");
    for w in &warned {
        assert!(w.starts_with("rmap: warning: ") && w.contains("bowl.xyz: segment "), "{w}");
    }
    // A flat wall with a door covers 80 % of its hull: no warning.
    let wall = wall_with_door(&dir);
    let o = rmap(&["approximate-poly", &wall, "--zeta", "0.9"]);
    ok(&o);
    assert!(!stderr(&o).contains("warning"), "{}", stderr(&o));
}

#[test]
fn the_isprs_hillside_segments_are_warned_about() {
    let p = need_data!("terrain_isprs/samp11-utm.pcd");
    let o = rmap(&["approximate-poly", &p, "--format", "json"]);
    let s: serde_json::Value = serde_json::from_str(&ok(&o)).unwrap();
    let err = stderr(&o);
    let warned = err.lines().filter(|l| l.contains("convex hull")).count();
    // Every segment of the hillside is a band of it (coverage 5–34 %).
    assert_eq!(Some(warned as u64), s["shapes"].as_u64(), "{err}");
    assert!(s["hull_area_m2"].as_f64().unwrap() > 0.0);
}

#[test]
fn distance_zero_is_a_usage_error() {
    let dir = TestDir::new();
    let wall = wall_with_door(&dir);
    fails(&rmap(&["approximate-poly", &wall, "--distance", "0"]), 2, &["--distance 0"]);
    fails(&rmap(&["approximate-poly", &wall, "--distance=-1"]), 2, &["--distance"]);
}
