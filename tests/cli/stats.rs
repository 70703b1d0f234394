//! CLI tests of `rmap stats`.

use crate::need_data;
use crate::util::*;

fn json_lines(out: &str) -> Vec<serde_json::Value> {
    out.lines().map(|l| serde_json::from_str(l).expect("one JSON object per line")).collect()
}

#[test]
fn json_has_the_promised_keys_on_real_data() {
    let kitti = need_data!("lidar/kitti_velodyne_000000.bin");
    let dat = need_data!("octomap/scan.dat");
    let out = ok(&rmap(&["stats", "--format", "json", &kitti, &dat]));
    let rows = json_lines(&out);
    assert_eq!(rows.len(), 2);
    for r in &rows {
        for key in ["path", "format", "points", "skipped", "scans", "bbox_min", "bbox_max"] {
            assert!(r.get(key).is_some(), "missing {key} in {r}");
        }
        assert_eq!(r["bbox_min"].as_array().unwrap().len(), 3);
    }
    // True counts from SOURCES.md.
    assert_eq!(rows[0]["format"], "kitti");
    assert_eq!(rows[0]["points"], 124668);
    assert_eq!(rows[1]["format"], "xyz");
    assert_eq!(rows[1]["points"], 88206);
    // SOURCES.md: scan.dat spans x 0..27 m, y -15..16 m, z -1..10 m.
    let min = rows[1]["bbox_min"].as_array().unwrap();
    let max = rows[1]["bbox_max"].as_array().unwrap();
    let f = |v: &serde_json::Value| v.as_f64().unwrap();
    assert!(f(&min[0]) > -0.5 && f(&max[0]) > 26.5 && f(&max[0]) < 28.0);
    assert!(f(&min[1]) > -16.0 && f(&min[1]) < -15.0 && f(&max[1]) > 16.0 && f(&max[1]) < 17.0);
    assert!(f(&min[2]) > -1.5 && f(&max[2]) > 10.0 && f(&max[2]) < 11.0);
}

#[test]
fn output_is_deterministic() {
    let kitti = need_data!("lidar/kitti_velodyne_000000.bin");
    for format in ["json", "csv", "table"] {
        let a = ok(&rmap(&["stats", "--format", format, &kitti]));
        let b = ok(&rmap(&["stats", "--format", format, &kitti]));
        eqnice(&a, &b);
    }
}

#[test]
fn csv_has_a_header_and_one_row_per_input() {
    let dir = TestDir::new();
    let a = dir.create("a.xyz", "0 0 0\n1 2 3\n");
    let b = dir.create("b.csv", "x,y,z\n0,0,0\n2,2,2\n4,4,4\n");
    let out = ok(&rmap(&["stats", "--format", "csv", a.to_str().unwrap(), b.to_str().unwrap()]));
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), 3);
    assert!(lines[0].starts_with("path,format,points,skipped,scans,min_x"));
    let b_row: Vec<&str> = lines[2].split(',').collect();
    assert_eq!(b_row[1], "xyz");
    assert_eq!(b_row[2], "3");
    // density: 3 points in a 4 m cube.
    assert_eq!(b_row[14], format!("{:.6}", 3.0 / 64.0));
}

#[test]
fn stdin_is_read_with_a_dash() {
    let out = rmap_cmd()
        .args(["stats", "--format", "json", "-"])
        .write_stdin("1 1 1\n2 2 2\n")
        .output()
        .unwrap();
    let rows = json_lines(&ok(&out));
    assert_eq!(rows[0]["path"], "<stdin>");
    assert_eq!(rows[0]["points"], 2);
    assert_eq!(rows[0]["bbox_max"], serde_json::json!([2.0, 2.0, 2.0]));
}

#[test]
fn non_finite_points_are_counted_with_one_warning_and_rejected_by_strict() {
    let dir = TestDir::new();
    let f = dir.create("holes.xyz", "0 0 0\nnan 1 1\n1 inf 1\n2 2 2\n");
    let p = f.to_str().unwrap();
    let o = rmap(&["stats", "--format", "json", p]);
    let rows = json_lines(&ok(&o));
    assert_eq!(rows[0]["points"], 2);
    assert_eq!(rows[0]["skipped"], 2);
    let err = stderr(&o);
    assert_eq!(err.lines().count(), 1, "one warning line: {err}");
    assert!(err.contains("warning") && err.contains("holes.xyz"));
    let err = fails(&rmap(&["stats", "--strict", p]), 1, &["holes.xyz", "line 2"]);
    assert_eq!(err.lines().count(), 1);
}

#[test]
fn bad_inputs_get_one_line_errors() {
    let dir = TestDir::new();
    let empty = dir.create("empty.xyz", "");
    let short = dir.create("short.xyz", "1 2 3\n4 5\n");
    let binary = dir.create("binary.txt", [0u8, 159, 146, 150, 0, 1, 2, 3]);
    let truncated = dir.create("cut.bin", [0u8; 16 * 3 + 7]);
    let cases: Vec<(&std::path::Path, Vec<&str>)> = vec![
        (&empty, vec!["empty.xyz", "no points"]),
        (&short, vec!["short.xyz", "line 2"]),
        (&binary, vec!["binary.txt", "line 1", "binary"]),
        (&truncated, vec!["cut.bin", "byte 48", "truncated"]),
    ];
    for (path, needles) in cases {
        let err = fails(&rmap(&["stats", path.to_str().unwrap()]), 1, &needles);
        assert_eq!(err.lines().count(), 1, "{err}");
    }
    fails(&rmap(&["stats", "/no/such/file.xyz"]), 1, &["/no/such/file.xyz"]);
    fails(&rmap(&["stats", "x.unknownext"]), 1, &["x.unknownext"]);
}

#[test]
fn bad_flags_are_usage_errors() {
    fails(&rmap(&["stats"]), 2, &["INPUT"]);
    fails(&rmap(&["stats", "--format", "yaml", "x"]), 2, &["yaml"]);
    fails(&rmap(&["stats", "--input-format", "docx", "x"]), 2, &["docx"]);
    fails(&rmap(&["stats", "--scan-range", "3..1", "x"]), 2, &["3..1"]);
}

#[test]
fn usage_errors_are_one_line() {
    for args in
        [&["stats"][..], &["stats", "--format", "yaml", "x"], &["insert", "--res"], &["frobnicate"]]
    {
        let err = fails(&rmap(args), 2, &["rmap: error:"]);
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
    }
}

#[test]
fn las_density_is_per_file_unit_with_keep_units() {
    let las = need_data!("las/autzen_trim.las");
    let dat = need_data!("octomap/scan.dat");
    let rows = json_lines(&ok(&rmap(&["stats", "--format", "json", "--keep-units", &las, &dat])));
    assert_eq!(rows[0]["points"], 110000);
    assert_eq!(rows[0]["units"], "file");
    assert_eq!(rows[1]["units"], "m");
    let table = ok(&rmap(&["stats", "--keep-units", &las]));
    assert!(table.contains("points per cubic file unit"), "{table}");
}

/// `rmap stats` of a map file: the counts `rmap insert` reported, the same for every
/// structure, and the file as it lies on disk.
#[test]
fn map_files_show_what_insert_put_in_them() {
    let uos = need_data!("uos_3dtk");
    let dir = TestDir::new();
    let mut seen: Option<serde_json::Value> = None;
    for s in structures() {
        let map = dir.join(&format!("{s}.rmap"));
        let m = map.to_str().unwrap();
        let metrics = ok(&rmap(&["insert", &uos, "--res", "0.5", "--structure", s, "--out", m]));
        let (head, row) = metrics.split_once('\n').unwrap();
        let col = |k: &str| {
            let i = head.split(',').position(|h| h == k).unwrap();
            row.trim().split(',').nth(i).unwrap().parse::<u64>().unwrap()
        };
        let v = &json_lines(&ok(&rmap(&["stats", m, "--format", "json"])))[0];
        assert_eq!((v["format"].as_str(), v["version"].as_u64()), (Some("rmap"), Some(4)), "{v}");
        assert_eq!(v["structure"], s);
        assert_eq!(v["resolution"], 0.5);
        for k in ["scans", "points", "cells", "occupied", "free"] {
            assert_eq!(v[k].as_u64(), Some(col(k)), "{s}: {k}");
        }
        assert_eq!(v["scans"], 3);
        assert_eq!(v["file_bytes"].as_u64(), Some(std::fs::metadata(&map).unwrap().len()));
        assert!(v["blocks"].as_u64().unwrap() > 0 && v["memory_bytes"].as_u64().unwrap() > 0);
        // Every structure holds the same cells: the same counts, boxes and file size (the R-tree alone
        // has an anchor).
        let same: serde_json::Map<_, _> = v
            .as_object()
            .unwrap()
            .iter()
            .filter(|(k, _)| {
                !["path", "structure", "rtree_anchor", "memory_bytes"].contains(&k.as_str())
            })
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        let same = serde_json::Value::Object(same);
        match &seen {
            Some(first) => assert_eq!(&same, first, "{s}"),
            None => seen = Some(same),
        }
    }
}

/// Two points, their rays from 0,−1.8,0.25 at 0.5 m cells, as `m.rmap` in `dir`.
fn small_map(dir: &TestDir) -> std::path::PathBuf {
    let cloud = dir.create("c.xyz", "2.2 0.1 0.3\n-1.1 1.6 0.4\n");
    let map = dir.join("m.rmap");
    let (c, m) = (cloud.to_str().unwrap(), map.to_str().unwrap());
    ok(&rmap(&["insert", c, "--origin", "0,-1.8,0.25", "--res", "0.5", "--out", m]));
    map
}

#[test]
fn a_map_files_boxes_are_its_cells_edges() {
    // The occupied cells are the points' own; the known ones reach back to the origin's.
    let dir = TestDir::new();
    let map = small_map(&dir);
    let m = map.to_str().unwrap();
    let v = &json_lines(&ok(&rmap(&["stats", m, "--format", "json"])))[0];
    let vec3 = |k: &str| -> Vec<f64> {
        v[k].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
    };
    assert_eq!(vec3("occupied_bbox_min"), [-1.5, 0.0, 0.0]);
    assert_eq!(vec3("occupied_bbox_max"), [2.5, 2.0, 0.5]);
    assert_eq!(vec3("bbox_min"), [-1.5, -2.0, 0.0]);
    assert_eq!(vec3("bbox_max"), [2.5, 2.0, 0.5]);
    assert_eq!((v["occupied"].as_u64(), v["points"].as_u64()), (Some(2), Some(2)));
    // The table and CSV say the same; CSV has one header for several maps.
    let table = ok(&rmap(&["stats", m]));
    assert!(table.contains("occupied_bbox_max  2.500000 2.000000 0.500000"), "{table}");
    let csv = ok(&rmap(&["stats", m, m, "--format", "csv"]));
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 3, "{csv}");
    assert!(lines[0].starts_with("path,format,version,structure,resolution,cell_size_x"));
    assert_eq!(lines[1], lines[2]);
    eqnice(&csv, &ok(&rmap(&["stats", m, m, "--format", "csv"])));
}

#[test]
fn a_map_file_is_known_by_its_magic_and_bad_ones_are_one_line_errors() {
    let dir = TestDir::new();
    let map = small_map(&dir);
    let bytes = std::fs::read(&map).unwrap();
    // Named otherwise, it is still read as a map.
    let renamed = dir.create("m.bin", &bytes);
    let v = &json_lines(&ok(&rmap(&["stats", renamed.to_str().unwrap(), "--format", "json"])))[0];
    assert_eq!(v["format"], "rmap");
    let cut = dir.create("cut.rmap", &bytes[..bytes.len() - 7]);
    let err = fails(&rmap(&["stats", cut.to_str().unwrap()]), 1, &["cut.rmap", "byte"]);
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    let mut flipped = bytes.clone();
    flipped[130] ^= 1;
    let bad = dir.create("crc.rmap", flipped);
    let err = fails(&rmap(&["stats", bad.to_str().unwrap()]), 1, &["crc.rmap"]);
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    let text = dir.create("text.rmap", "0 0 0\n");
    fails(&rmap(&["stats", text.to_str().unwrap()]), 1, &["text.rmap"]);
}

#[test]
fn a_map_on_stdin_is_told_by_its_first_bytes() {
    let dir = TestDir::new();
    let map = small_map(&dir);
    let m = map.to_str().unwrap();
    let bytes = std::fs::read(&map).unwrap();
    let row = |o: &std::process::Output| {
        let mut v = json_lines(&ok(o)).remove(0);
        let path = v["path"].take();
        (path, v)
    };
    let (path, from_file) = row(&rmap(&["stats", m, "--format", "json"]));
    assert_eq!(path, m);
    let (path, from_stdin) =
        row(&rmap_with_stdin(&["stats", "-", "--format", "json"], bytes.clone()));
    assert_eq!(path, "<stdin>");
    assert_eq!(from_stdin, from_file);
    assert_eq!(from_stdin["format"], "rmap");
    // An OctoMap tree, and a cut map: one line naming stdin and the byte.
    let bt = dir.join("m.bt");
    ok(&rmap(&["convert", m, bt.to_str().unwrap()]));
    let (_, tree) =
        row(&rmap_with_stdin(&["stats", "-", "--format", "json"], std::fs::read(&bt).unwrap()));
    assert_eq!(tree["format"], "octomap-bt");
    assert_eq!(tree["occupied_leaves"], from_file["occupied"]);
    let cut = rmap_with_stdin(&["stats", "-"], &bytes[..bytes.len() - 3]);
    fails(&cut, 1, &["<stdin>: byte"]);
}

/// A named pipe `name` in `dir` that a thread fills with `bytes` once a reader opens it. The
/// thread is not joined: were rmap to open the pipe twice, its second open would wait for a
/// writer that never comes, and the harness's timeout, not a join, should end that.
#[cfg(unix)]
fn named_pipe(dir: &TestDir, name: &str, bytes: Vec<u8>) -> String {
    let p = dir.join(name);
    let made = std::process::Command::new("mkfifo").arg(&p).status().expect("run mkfifo");
    assert!(made.success(), "mkfifo {}", p.display());
    let to = p.clone();
    std::thread::spawn(move || {
        let _ = std::fs::write(&to, bytes);
    });
    p.to_str().unwrap().to_owned()
}

/// `rmap stats --format json ARGS...`, the row without the names of its input and scans.
fn stats_row(args: &[&str]) -> serde_json::Value {
    let mut v =
        json_lines(&ok(&rmap(&[&["stats", "--format", "json"][..], args].concat()))).remove(0);
    v["path"].take();
    for pose in v["scan_poses"].as_array_mut().unwrap() {
        pose["name"].take();
    }
    v
}

#[cfg(unix)]
#[test]
fn a_named_pipe_reads_as_its_file_does() {
    // Telling a map from a cloud by its first bytes took them from a pipe, so the cloud
    // lost them: numbers long enough that a cut one would still parse, as a wrong point.
    let dir = TestDir::new();
    let text: String =
        (0..200).map(|i| format!("{}.{:06} -{}.5 {}.25\n", 1000 + i, i * 7, i, i % 9)).collect();
    let file = dir.create("cloud.xyz", &text);
    let from_file = stats_row(&["--input-format", "xyz", file.to_str().unwrap()]);
    assert_eq!(from_file["points"], 200);
    let pipe = named_pipe(&dir, "cloud.pipe", text.clone().into_bytes());
    assert_eq!(stats_row(&["--input-format", "xyz", &pipe]), from_file);
    // insert's map from the pipe is the file's.
    let insert = |input: &str, out: &std::path::Path| {
        let o = out.to_str().unwrap();
        ok(&rmap(&["insert", "--input-format", "xyz", input, "--origin", "0,0,0", "--out", o]));
        std::fs::read(out).unwrap()
    };
    let map = insert(file.to_str().unwrap(), &dir.join("file.rmap"));
    let pipe = named_pipe(&dir, "cloud2.pipe", text.into_bytes());
    assert!(insert(&pipe, &dir.join("pipe.rmap")) == map, "the pipe's map differs");
}

#[cfg(unix)]
#[test]
fn formats_read_twice_are_read_from_a_named_pipe() {
    // A graph is read in two passes and LAS seeks: a pipe is copied to a temporary file
    // first (it failed with "empty file" and "Illegal seek").
    let dir = TestDir::new();
    for (rel, format) in [("octomap/spherical_scan.graph", "graph"), ("las/autzen_trim.las", "las")]
    {
        let real = need_data!(rel);
        let from_file = stats_row(&["--input-format", format, "--quiet", &real]);
        let pipe = named_pipe(&dir, &format!("{format}.pipe"), std::fs::read(&real).unwrap());
        assert_eq!(stats_row(&["--input-format", format, "--quiet", &pipe]), from_file, "{rel}");
    }
}
