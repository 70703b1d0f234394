//! CLI tests of sensor origins and input layouts: `rmap simulate`'s formats read back to
//! the same map, inputs without an origin need `--origin` or `--no-rays`, raw `.bin`
//! layouts, LAS units.

use crate::need_data;
use crate::util::*;

/// Simulate two scans in `format` into `dir`.
fn simulate(dir: &std::path::Path, format: &str) {
    ok(&rmap(&[
        "simulate",
        "--out",
        dir.to_str().unwrap(),
        "--format",
        format,
        "--max-scans",
        "2",
        "--beams",
        "16",
        "--step",
        "2",
        "--seed",
        "4",
    ]));
}

/// Insert `inputs` into a hash map at 0.2 m, returning the dump (free cells included).
fn dump(d: &TestDir, name: &str, inputs: &[String]) -> String {
    let out = d.join(&format!("{name}.csv"));
    let mut args = vec!["insert".to_owned()];
    args.extend(inputs.iter().cloned());
    for a in ["--res", "0.2", "--structure", "hash", "--dump-free", "--dump"] {
        args.push(a.to_owned());
    }
    args.push(out.to_str().unwrap().to_owned());
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    ok(&rmap(&args));
    std::fs::read_to_string(out).unwrap()
}

/// (occupied, free) rows of a dump.
fn counts(dump: &str) -> (usize, usize) {
    let occupied = dump.lines().filter(|l| l.ends_with(",occupied")).count();
    let free = dump.lines().filter(|l| l.ends_with(",free")).count();
    (occupied, free)
}

#[test]
fn every_simulate_format_gives_the_map_the_3dtk_folder_gives() {
    let d = TestDir::new();
    let folder = |f: &str| d.join(f).to_str().unwrap().to_owned();
    for f in ["3dtk", "ply", "pcd"] {
        simulate(&d.join(f), f);
    }
    let reference = dump(&d, "3dtk", &[folder("3dtk")]);
    let (occupied, free) = counts(&reference);
    assert!(occupied > 1000 && free > 1000, "{occupied} occupied, {free} free");
    let ply = dump(&d, "ply", &[folder("ply")]);
    let pcd = dump(&d, "pcd", &[folder("pcd")]);
    // PLY and PCD hold the same f64 world points and origins: the same bytes.
    assert!(ply == pcd, "ply and pcd maps differ: {:?} vs {:?}", counts(&ply), counts(&pcd));
    // 3DTK rounds to 0.01 mm in its own frame: a point that close to a cell face may
    // change cell, nothing more.
    let (o, f) = counts(&ply);
    let near = |a: usize, b: usize| a.abs_diff(b) * 1000 <= b;
    assert!(near(o, occupied) && near(f, free), "ply {o}/{f} vs 3dtk {occupied}/{free}");
    // The files one by one (a shell glob) are the folder.
    let mut files: Vec<String> = std::fs::read_dir(d.join("pcd"))
        .unwrap()
        .map(|e| e.unwrap().path().to_str().unwrap().to_owned())
        .collect();
    files.sort();
    assert_eq!(dump(&d, "pcd_files", &files), pcd);
}

#[test]
fn an_input_without_a_sensor_origin_needs_origin_or_no_rays() {
    let d = TestDir::new();
    let scan = d.create("s.xyz", "3 0 0\n0 3 0\n");
    let s = scan.to_str().unwrap();
    let m = d.join("m.rmap");
    let m = m.to_str().unwrap();
    let err = fails(&rmap(&["insert", s, "--out", m]), 2, &["s.xyz", "--origin", "--no-rays"]);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert_eq!(d.listing(), vec!["s.xyz"], "nothing written");
    ok(&rmap(&["insert", s, "--origin", "0,0,0"]));
    ok(&rmap(&["insert", s, "--no-rays"]));
    // A PLY that names its sensor origin needs neither.
    let ply = d.create(
        "o.ply",
        "ply\nformat ascii 1.0\ncomment sensor_origin 1 1 0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n3 1 0\n",
    );
    let dumped = d.join("o.csv");
    ok(&rmap(&[
        "insert",
        ply.to_str().unwrap(),
        "--res",
        "1",
        "--dump-free",
        "--dump",
        dumped.to_str().unwrap(),
    ]));
    // The ray from (1,1,0) to (3,1,0) frees the cells at x 1 and 2 of row y 1 only.
    let text = std::fs::read_to_string(&dumped).unwrap();
    let free: Vec<&str> = text.lines().filter(|l| l.ends_with(",free")).collect();
    assert_eq!(free.len(), 2, "{text}");
    assert!(free.iter().all(|l| l.starts_with("1.5,1.5,0.5,") || l.starts_with("2.5,1.5,0.5,")));
}

#[test]
fn a_las_tile_needs_an_origin_and_is_read_in_metres() {
    let las = need_data!("las/simple.las");
    let autzen = need_data!("las/autzen_trim.las");
    fails(&rmap(&["insert", &las, "--res", "5"]), 2, &["simple.las", "--origin"]);
    let rows = ok(&rmap(&["stats", "--format", "csv", &autzen]));
    let kept = ok(&rmap(&["stats", "--format", "csv", "--keep-units", &autzen]));
    let field = |csv: &str, name: &str| {
        let mut lines = csv.lines();
        let head: Vec<&str> = lines.next().unwrap().split(',').collect();
        let row: Vec<String> = lines.next().unwrap().split(',').map(str::to_owned).collect();
        row[head.iter().position(|h| *h == name).unwrap()].clone()
    };
    assert_eq!(field(&rows, "units"), "m");
    assert_eq!(field(&kept, "units"), "file");
    let m: f64 = field(&rows, "extent_x").parse().unwrap();
    let ft: f64 = field(&kept, "extent_x").parse().unwrap();
    assert!((ft * 0.3048 - m).abs() < 1e-4, "{ft} ft vs {m} m");
    let o = rmap(&["stats", &autzen]);
    assert!(stdout(&o).contains("origin     unknown for 1 of 1 scans"), "{}", stdout(&o));
    let err = stderr(&o);
    assert!(err.contains("converted to metres") && err.contains("--keep-units"), "{err}");
}

#[test]
fn a_nuscenes_like_bin_is_not_read_as_kitti() {
    let d = TestDir::new();
    let mut bytes = Vec::new();
    for i in 0..2048 {
        let a = i as f32 * 0.01;
        for v in [10.0 * a.cos(), 10.0 * a.sin(), -1.0, ((i / 9) % 100) as f32, (i % 32) as f32] {
            bytes.extend(v.to_le_bytes());
        }
    }
    let bin = d.create("sweep.bin", &bytes);
    let b = bin.to_str().unwrap();
    let err = fails(&rmap(&["stats", b]), 1, &["sweep.bin", "f32x5", "--bin-layout"]);
    assert_eq!(err.lines().count(), 1, "{err}");
    let out = ok(&rmap(&["stats", "--format", "json", "--bin-layout", "f32x5", b]));
    assert!(out.contains("\"points\":2048"), "{out}");
    let out = ok(&rmap(&["stats", "--format", "json", "--bin-fields", "x,y,z,_,_", b]));
    assert!(out.contains("\"points\":2048"), "{out}");
    fails(&rmap(&["stats", "--bin-layout", "f32x1", b]), 2, &["f32x1"]);
}
