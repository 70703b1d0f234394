//! CLI tests of `rmap merge` and `rmap insert --tile`.

use crate::need_data;
use crate::util::*;

/// The three KITTI frames, in order.
fn kitti_frames() -> Option<Vec<String>> {
    (0..3).map(|i| data(&format!("lidar/kitti_velodyne_{i:06}.bin"))).collect()
}

/// A tiny scan: a wall of points 3 m in front of the origin, `shift` along y.
fn wall(dir: &TestDir, name: &str, shift: f64) -> String {
    let mut text = String::new();
    for i in 0..40 {
        for j in 0..10 {
            text.push_str(&format!("3.05 {} {}\n", -2.0 + 0.1 * i as f64 + shift, 0.1 * j as f64));
        }
    }
    dir.create(name, text).to_string_lossy().into_owned()
}

/// The cell count a map file's trailer gives (versions 3 and 4: the u64 before the CRC-32).
fn file_cells(map: &[u8]) -> u64 {
    u64::from_le_bytes(map[map.len() - 12..map.len() - 4].try_into().unwrap())
}

#[test]
fn eight_kitti_tiles_by_xargs_merge_to_the_single_process_map() {
    let Some(frames) = kitti_frames() else { return };
    let dir = TestDir::new();
    let p = |n: &str| dir.join(n).to_string_lossy().into_owned();
    let common = ["--res", "0.8", "--structure", "hash"];
    let mut whole = vec!["insert"];
    whole.extend(frames.iter().map(String::as_str));
    whole.extend(common);
    let whole_path = p("whole.rmap");
    whole.extend(["--out", &whole_path]);
    ok(&rmap(&whole));
    // The GUIDE's recipe: each tile an independent process, two at a time.
    let script = format!(
        "seq 0 7 | xargs -P 2 -I{{}} \"$RMAP\" insert {} {} --tile {{}}/8 --out \"$DIR/tile-{{}}.rmap\"",
        frames.join(" "),
        common.join(" ")
    );
    let out = std::process::Command::new("sh")
        .arg("-c")
        .arg(&script)
        .env("RMAP", env!("CARGO_BIN_EXE_rmap"))
        .env("DIR", dir.path())
        .output()
        .expect("sh");
    assert!(out.status.success(), "{script}: {}", stderr(&out));
    let tiles: Vec<String> = (0..8).map(|i| p(&format!("tile-{i}.rmap"))).collect();
    let mut merge = vec!["merge"];
    merge.extend(tiles.iter().map(String::as_str));
    let merged = p("merged.rmap");
    merge.extend(["--out", &merged]);
    let err = stderr(&rmap(&merge));
    assert!(err.is_empty(), "{err}");
    let (a, b) = (std::fs::read(&whole_path).unwrap(), std::fs::read(&merged).unwrap());
    let whole_cells = file_cells(&a);
    assert!(whole_cells > 20_000, "{whole_cells} cells");
    assert!(a == b, "merged tiles differ from the single-process map");
    // The tiles split the map: every one holds cells, none all of them, all of them together.
    let mut sum = 0;
    for t in &tiles {
        let n = file_cells(&std::fs::read(t).unwrap());
        assert!(n > 1000 && n < whole_cells, "{t}: {n} cells");
        sum += n;
    }
    assert_eq!(sum, whole_cells);
    // Merged in another order, still the same bytes (the keys are disjoint).
    let mut rev = vec!["merge"];
    rev.extend(tiles.iter().rev().map(String::as_str));
    let merged_rev = p("rev.rmap");
    rev.extend(["--out", &merged_rev, "--policy", "newer"]);
    ok(&rmap(&rev));
    assert!(std::fs::read(&merged_rev).unwrap() == a);
}

#[test]
fn eight_3dtk_tiles_merge_to_the_single_process_map_and_xy_and_dynamic_tiles_too() {
    let scans = need_data!("uos_3dtk");
    let dir = TestDir::new();
    let p = |n: &str| dir.join(n).to_string_lossy().into_owned();
    let common = [scans.as_str(), "--res", "0.3", "--max-range", "20"];
    let whole = p("whole.rmap");
    let mut a = vec!["insert"];
    a.extend(common);
    a.extend(["--out", &whole]);
    ok(&rmap(&a));
    // RMAP's dynamic cells (a ray lowers only cells the map holds) split as exactly.
    let dynamic = p("dynamic.rmap");
    let mut a = vec!["insert"];
    a.extend(common);
    a.extend(["--free-space", "dynamic", "--structure", "octree", "--out", &dynamic]);
    ok(&rmap(&a));
    for (split, n, free_space, want) in
        [("xyz", 8, "full", &whole), ("xy", 4, "full", &whole), ("xy", 4, "dynamic", &dynamic)]
    {
        let want = std::fs::read(want).unwrap();
        let mut merge = vec!["merge".to_owned()];
        for i in 0..n {
            let t = p(&format!("{split}-{free_space}-{i}.rmap"));
            let tile = format!("{i}/{n}");
            let mut a = vec!["insert"];
            a.extend(common);
            a.extend(["--tile", &tile, "--tile-split", split, "--free-space", free_space]);
            if free_space == "dynamic" {
                a.extend(["--structure", "octree"]);
            }
            a.extend(["--out", &t]);
            ok(&rmap(&a));
            merge.push(t);
        }
        merge.extend(["--out".to_owned(), p("merged.rmap")]);
        ok(&rmap(&merge.iter().map(String::as_str).collect::<Vec<_>>()));
        let got = std::fs::read(p("merged.rmap")).unwrap();
        assert!(got == want, "{split} {free_space}: merge differs");
    }
}

#[test]
fn sum_equals_one_sequence_when_no_clamp_bites_and_policies_differ() {
    let dir = TestDir::new();
    let p = |n: &str| dir.join(n).to_string_lossy().into_owned();
    let (a, b) = (wall(&dir, "a.xyz", 0.0), wall(&dir, "b.xyz", 0.35));
    let ins = |inputs: &[&str], out: &str| {
        let mut v = vec!["insert"];
        v.extend(inputs);
        v.extend(["--origin", "0.05,0.05,0.35", "--res", "0.1", "--out", out]);
        ok(&rmap(&v));
    };
    ins(&[&a], &p("a.rmap"));
    ins(&[&b], &p("b.rmap"));
    ins(&[&a, &b], &p("ab.rmap"));
    // Two updates per cell at most: no clamp is reached, so the sum is the sequence.
    ok(&rmap(&["merge", &p("a.rmap"), &p("b.rmap"), "--out", &p("sum.rmap")]));
    assert!(std::fs::read(p("sum.rmap")).unwrap() == std::fs::read(p("ab.rmap")).unwrap());
    // max and newer keep one input's value where both know a cell: not the sequence.
    for policy in ["max", "newer"] {
        let out = p(&format!("{policy}.rmap"));
        ok(&rmap(&["merge", &p("a.rmap"), &p("b.rmap"), "--policy", policy, "--out", &out]));
        let d = rmap(&["diff", &out, &p("ab.rmap")]);
        assert_eq!(d.status.code(), Some(1), "{policy}: {}", stdout(&d));
    }
    // An OctoMap .ot in, a .bt out; the first input's structure by default, or --structure.
    ok(&rmap(&["convert", &p("b.rmap"), &p("b.ot")]));
    ok(&rmap(&["merge", &p("a.rmap"), &p("b.ot"), "--out", &p("sum.bt")]));
    ok(&rmap(&["convert", &p("ab.rmap"), &p("ab.bt")]));
    assert!(std::fs::read(p("sum.bt")).unwrap() == std::fs::read(p("ab.bt")).unwrap());
    ok(&rmap(&["merge", &p("a.rmap"), &p("b.ot"), "--structure", "kdtree", "--out", &p("k.rmap")]));
    ok(&rmap(&["diff", &p("k.rmap"), &p("ab.rmap")]));
}

#[test]
fn bad_tiles_and_bad_merges_are_one_line_errors_and_write_nothing() {
    let dir = TestDir::new();
    let p = |n: &str| dir.join(n).to_string_lossy().into_owned();
    let a = wall(&dir, "a.xyz", 0.0);
    let base = ["insert", a.as_str(), "--origin", "0.05,0.05,0.35", "--res", "0.1"];
    let with = |extra: &[&str]| {
        let mut v = base.to_vec();
        v.extend(extra);
        rmap(&v)
    };
    let out = p("t.rmap");
    for (tile, needle) in [
        ("8/8", "numbered 0 to 7"),
        ("1/0", "power of 8"),
        ("1/12", "power of 8"),
        ("1/4", "power of 8"),
        ("x/8", "not a whole number"),
    ] {
        fails(&with(&["--tile", tile, "--out", &out]), 2, &["--tile", needle]);
    }
    fails(&with(&["--tile", "1/8", "--tile-split", "xy", "--out", &out]), 2, &["power of 4"]);
    fails(&with(&["--tile", "1/8", "--out", &p("t.bt")]), 2, &["--tile", ".rmap"]);
    fails(
        &with(&["--tile", "1/8", "--structure", "rtree", "--rtree-anchor", "point"]),
        2,
        &["point"],
    );
    assert_eq!(dir.listing(), ["a.xyz"]);
    // --append with a tile to a map built without it (or with another): the map is kept.
    ok(&with(&["--out", &p("whole.rmap")]));
    ok(&with(&["--tile", "7/8", "--out", &p("t7.rmap")]));
    let (whole, t7) =
        (std::fs::read(p("whole.rmap")).unwrap(), std::fs::read(p("t7.rmap")).unwrap());
    fails(
        &with(&["--tile", "7/8", "--append", "--out", &p("whole.rmap")]),
        2,
        &["whole.rmap", "whole key space"],
    );
    fails(
        &with(&["--tile", "6/8", "--append", "--out", &p("t7.rmap")]),
        2,
        &["t7.rmap", "tile 7/8"],
    );
    assert!(std::fs::read(p("whole.rmap")).unwrap() == whole);
    assert!(std::fs::read(p("t7.rmap")).unwrap() == t7);
    // Appending without --tile keeps the map's tile.
    ok(&with(&["--append", "--out", &p("t7.rmap")]));
    fails(
        &rmap(&["merge", &p("t7.rmap"), &p("whole.rmap"), "--out", &p("m.rmap")]),
        1,
        &["whole.rmap", "tile"],
    );

    // Merges: another resolution, overlapping tiles, a corrupt file, a bad output name.
    let mut v = base.to_vec();
    v[5] = "0.2";
    let coarse = p("coarse.rmap");
    v.extend(["--out", &coarse]);
    ok(&rmap(&v));
    ok(&with(&["--tile", "7/8", "--out", &p("t7b.rmap")]));
    let mut corrupt = whole.clone();
    corrupt[200] ^= 1;
    dir.create("corrupt.rmap", corrupt);
    let before = dir.listing();
    let m = p("m.rmap");
    let e = fails(
        &rmap(&["merge", &p("whole.rmap"), &p("coarse.rmap"), "--out", &m]),
        1,
        &["coarse.rmap", "resolution"],
    );
    assert_eq!(e.lines().count(), 1, "{e}");
    fails(
        &rmap(&["merge", &p("t7.rmap"), &p("t7b.rmap"), "--out", &m]),
        1,
        &["t7b.rmap", "overlaps", "t7.rmap"],
    );
    fails(
        &rmap(&["merge", &p("whole.rmap"), &p("corrupt.rmap"), "--out", &m]),
        1,
        &["corrupt.rmap", "checksum"],
    );
    // Cut after its header: the merge streams the first input out before it meets the cut.
    dir.create("cut.rmap", &whole[..whole.len() - 9]);
    let e = fails(
        &rmap(&["merge", &p("whole.rmap"), &p("cut.rmap"), "--out", &m]),
        1,
        &["cut.rmap: byte", "truncated or corrupt"],
    );
    assert_eq!(e.lines().count(), 1, "{e}");
    std::fs::remove_file(p("cut.rmap")).unwrap();
    fails(
        &rmap(&["merge", &p("whole.rmap"), &p("whole.rmap"), "--out", &p("m.txt")]),
        2,
        &[".rmap, .bt or .ot"],
    );
    fails(&rmap(&["merge", &p("whole.rmap"), "--out", &m]), 2, &[]);
    fails(
        &rmap(&["merge", &p("whole.rmap"), &p("whole.rmap"), "--policy", "min", "--out", &m]),
        2,
        &["min"],
    );
    let mut thesis = base.to_vec();
    let thesis_path = p("thesis.rmap");
    thesis.extend(["--clamp", "0.05,0.95", "--out", &thesis_path]);
    ok(&rmap(&thesis));
    let before_thesis = dir.listing();
    fails(
        &rmap(&["merge", &p("whole.rmap"), &p("thesis.rmap"), "--out", &m]),
        1,
        &["thesis.rmap", "sensor model"],
    );
    assert_eq!(dir.listing(), before_thesis);
    assert!(before.iter().all(|f| before_thesis.contains(f)));
    // Tiles of one split, some missing: merged, with a warning naming what is missing.
    ok(&with(&["--tile", "3/8", "--out", &p("t3.rmap")]));
    let e = stderr(&rmap(&["merge", &p("t3.rmap"), &p("t7b.rmap"), "--out", &m]));
    assert!(e.contains("merged 2 of 8 tiles; the map lacks tile 0, 1, 2, 4, 5, 6"), "{e}");
    assert!(std::fs::metadata(&m).is_ok());
}

#[test]
fn a_merge_past_the_open_file_limit_says_what_to_raise() {
    let dir = TestDir::new();
    let a = wall(&dir, "a.xyz", 0.0);
    let map = dir.join("m0.rmap");
    let m = map.to_string_lossy().into_owned();
    ok(&rmap(&["insert", a.as_str(), "--origin", "0.05,0.05,0.35", "--res", "0.1", "--out", &m]));
    let inputs: Vec<String> = (1..40)
        .map(|i| {
            let p = dir.join(&format!("m{i}.rmap"));
            std::fs::copy(&map, &p).unwrap();
            p.to_string_lossy().into_owned()
        })
        .collect();
    let out = dir.join("out.rmap");
    let script =
        format!("ulimit -n 24 && exec \"$RMAP\" merge {} --out \"$OUT\"", inputs.join(" "));
    let o = std::process::Command::new("sh")
        .arg("-c")
        .arg(&script)
        .env("RMAP", env!("CARGO_BIN_EXE_rmap"))
        .env("OUT", &out)
        .output()
        .expect("sh");
    let err = fails(&o, 1, &["Too many open files", "holds all 39 inputs open", "ulimit -n"]);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(!out.exists(), "a failed merge wrote its output");
}
