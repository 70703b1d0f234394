//! CLI tests of `rmap query`.

use crate::util::*;

/// A map of one wall of hits at x = 2.05 seen from (0.05, 0.05, 0.05), 0.1 m cells.
fn wall_map(dir: &TestDir) -> String {
    let mut text = String::new();
    for y in 0..10 {
        for z in 0..5 {
            text.push_str(&format!("2.05 {} {}\n", 0.05 + 0.1 * y as f64, 0.05 + 0.1 * z as f64));
        }
    }
    let scan = dir.create("wall.xyz", text);
    let map = dir.join("wall.rmap");
    ok(&rmap(&[
        "insert",
        scan.to_str().unwrap(),
        "--origin",
        "0.05,0.05,0.05",
        "--out",
        map.to_str().unwrap(),
    ]));
    map.to_str().unwrap().to_owned()
}

#[test]
fn points_report_state_and_probability() {
    let dir = TestDir::new();
    let m = wall_map(&dir);
    let out = ok(&rmap(&[
        "query",
        &m,
        "--at",
        "2.05,0.35,0.15",
        "--at",
        "1.0,0.05,0.05",
        "--at",
        "-5,0,0",
    ]));
    eqnice(
        "x,y,z,state,probability,log_odds\n\
         2.05,0.35,0.15,occupied,0.69999999724559,0.84729785\n\
         1,0.05,0.05,free,0.40000000284949333,-0.4054651\n\
         -5,0,0,unknown,,\n",
        &out,
    );
    // The same from a point file, as JSON.
    let pts = dir.create("q.xyz", "2.05 0.35 0.15\n");
    let j = ok(&rmap(&["query", &m, "--points", pts.to_str().unwrap(), "--format", "json"]));
    let v: serde_json::Value = serde_json::from_str(&j).unwrap();
    assert_eq!(v["rows"][0]["state"], "occupied");
}

#[test]
fn ray_finds_the_first_occupied_cell() {
    let dir = TestDir::new();
    let m = wall_map(&dir);
    let out = ok(&rmap(&["query", &m, "--ray", "0.05,0.05,0.05,1,0,0"]));
    let row = out.lines().nth(1).unwrap();
    let f: Vec<&str> = row.split(',').collect();
    assert_eq!((f[0], f[5]), ("occupied", "occupied"), "{row}");
    let num = |i: usize| f[i].parse::<f64>().unwrap();
    assert!(
        (num(1) - 2.05).abs() < 1e-9 && (num(2) - 0.05).abs() < 1e-9 && (num(4) - 2.0).abs() < 1e-9,
        "{row}"
    );
    // Along y the ray meets unknown space first, or nothing when unknown is ignored.
    let out = ok(&rmap(&["query", &m, "--ray", "0.05,0.05,0.05,0,-1,0"]));
    assert!(out.lines().nth(1).unwrap().starts_with("unknown,"), "{out}");
    let out = ok(&rmap(&[
        "query",
        &m,
        "--ray",
        "0.05,0.05,0.05,0,-1,0",
        "--ignore-unknown",
        "--max-range",
        "50",
    ]));
    assert!(out.lines().nth(1).unwrap().starts_with("none,"), "{out}");
}

#[test]
fn box_lists_cells_and_counts_by_state() {
    let dir = TestDir::new();
    let m = wall_map(&dir);
    let o = rmap(&["query", &m, "--box", "1.95,0,0,2.1,0.25,0.05", "--format", "json"]);
    let v: serde_json::Value = serde_json::from_str(&ok(&o)).unwrap();
    // Cells x 19..=21, y 0..=2, z 0: x = 20 is the wall, x = 19 free, x = 21 unknown.
    assert_eq!(v["counts"]["occupied"], 3);
    assert_eq!(v["counts"]["free"], 3);
    assert_eq!(v["counts"]["unknown"], 3);
    assert_eq!(v["rows"].as_array().unwrap().len(), 6);
}

#[test]
fn coarse_depths_aggregate_occupied_cells() {
    let dir = TestDir::new();
    let m = wall_map(&dir);
    let finest = ok(&rmap(&["query", &m, "--depth", "21"]));
    assert_eq!(finest.lines().count() - 1, 50);
    // Finest cells print as short decimals (the wall's x centre is 2.05).
    assert!(finest.lines().skip(1).all(|l| l.starts_with("2.05,")), "{finest}");
    let coarse = ok(&rmap(&["query", &m, "--depth", "19"]));
    let n = coarse.lines().count() - 1;
    assert!(n > 0 && n < 50, "{coarse}");
    assert!(coarse.lines().nth(1).unwrap().contains(",0.4,0.4,0.4,"), "{coarse}");
    let root = ok(&rmap(&["query", &m, "--depth", "0"]));
    assert_eq!(root.lines().count(), 2);
}

#[test]
fn bad_maps_and_flags() {
    let dir = TestDir::new();
    let m = wall_map(&dir);
    fails(&rmap(&["query", &m, "--depth", "22"]), 2, &["--depth"]);
    fails(&rmap(&["query", &m]), 2, &[]);
    fails(&rmap(&["query", &m, "--at", "1,2"]), 2, &["3"]);
    fails(
        &rmap(&["query", dir.join("missing.rmap").to_str().unwrap(), "--at", "0,0,0"]),
        1,
        &["missing.rmap"],
    );
    let not_map = dir.create("x.rmap", "hello");
    fails(
        &rmap(&["query", not_map.to_str().unwrap(), "--at", "0,0,0"]),
        1,
        &["x.rmap", "bad magic"],
    );
    let bytes = std::fs::read(&m).unwrap();
    let cut = dir.create("cut.rmap", &bytes[..bytes.len() - 3]);
    fails(&rmap(&["query", cut.to_str().unwrap(), "--at", "0,0,0"]), 1, &["cut.rmap", "truncated"]);
    fails(&rmap(&["query", &m, "--at", "0,0,1e9"]), 1, &["outside the grid extent"]);
    // A point file: the file and the line of the point.
    let far = dir.create("far.xyz", "# x y z\n1 1 1\n\n0 0 1e9\n");
    fails(
        &rmap(&["query", &m, "--points", far.to_str().unwrap()]),
        1,
        &["far.xyz: line 4: query point", "outside the grid extent"],
    );
    // --out is written whole or not at all.
    let out = dir.join("q.csv");
    fails(
        &rmap(&["query", cut.to_str().unwrap(), "--at", "0,0,0", "--out", out.to_str().unwrap()]),
        1,
        &[],
    );
    assert!(!out.exists());
}

/// Two unit cubes of points approximated by `approximate3d`, then queried as a rectangle set.
fn two_boxes(dir: &TestDir) -> String {
    let mut text = String::new();
    for (ox, n) in [(0.0, 5), (3.0, 5)] {
        for i in 0..n {
            for j in 0..n {
                for k in 0..n {
                    let (x, y, z) = (ox + i as f64 / 4.0, j as f64 / 4.0, k as f64 / 4.0);
                    text.push_str(&format!("{x} {y} {z}\n"));
                }
            }
        }
    }
    let cloud = dir.create("cubes.xyz", text);
    let rects = dir.join("rects.csv");
    ok(&rmap(&[
        "approximate3d",
        cloud.to_str().unwrap(),
        "--epsilon",
        "0.5",
        "--out",
        rects.to_str().unwrap(),
    ]));
    rects.to_str().unwrap().to_owned()
}

#[test]
fn rectangle_sets_answer_inside_outside_and_inflate() {
    let dir = TestDir::new();
    let rects = two_boxes(&dir);
    let out = ok(&rmap(&["query", &rects, "--at", "0.5,0.5,0.5", "--at", "2.0,0.5,0.5"]));
    let rows: Vec<&str> = out.lines().collect();
    assert!(rows[0].starts_with("x,y,z,inside"), "{out}");
    assert!(rows[1].contains(",true,"), "the first cube holds (0.5,0.5,0.5): {out}");
    assert!(rows[2].contains(",false,"), "the gap at x = 2 is free: {out}");
    // Inflated by 1 m, both cubes reach into the gap.
    let out = ok(&rmap(&["query", &rects, "--at", "2.0,0.5,0.5", "--inflate", "1.0"]));
    assert!(out.lines().nth(1).unwrap().contains(",true,"), "{out}");
    // A box over the gap touches nothing; one over everything touches every rectangle.
    let none = ok(&rmap(&["query", &rects, "--box", "1.5,0,0,2.5,1,1"]));
    assert_eq!(none.lines().count(), 1, "{none}");
    let all = ok(&rmap(&["query", &rects, "--box", "-1,-1,-1,5,2,2"]));
    let csv_rects = std::fs::read_to_string(&rects).unwrap();
    assert_eq!(all.lines().count(), csv_rects.lines().count(), "{all}");
}

#[test]
fn rectangle_sets_reject_map_only_flags() {
    let dir = TestDir::new();
    let rects = two_boxes(&dir);
    fails(&rmap(&["query", &rects, "--ray", "0,0,0,1,0,0"]), 2, &["rectangle"]);
    fails(&rmap(&["query", &rects, "--at", "0,0,0", "--inflate=-1"]), 2, &["inflate"]);
}

#[test]
fn at_combines_with_box_and_ray_each_answered_as_alone() {
    let dir = TestDir::new();
    let m = wall_map(&dir);
    let at = ["--at", "2.05,0.05,0.05", "--at", "1,0.5,0.2"];
    let bx = ["--box", "1.9,0,0,2.1,0.2,0.2"];
    let ray = ["--ray", "0.05,0.05,0.05,1,0,0"];
    for format in ["csv", "json"] {
        let alone = |q: &[&str]| {
            let mut a = vec!["query", m.as_str(), "--format", format];
            a.extend(q);
            ok(&rmap(&a))
        };
        let all = alone(&[&at[..], &ray[..], &bx[..]].concat());
        let sep = if format == "csv" { "\n" } else { "" };
        // Points, then the box, then the ray, whatever the flags' order.
        let want = [alone(&at), alone(&bx), alone(&ray)].join(sep);
        eqnice(&want, &all);
    }
    // --depth stays a question of its own.
    fails(&rmap(&["query", &m, "--depth", "3", "--at", "0,0,0"]), 2, &["--depth"]);
}

/// The rows of a query's CSV table as JSON values: numbers as numbers, `true`/`false` as
/// booleans, an empty field as null.
fn csv_as_json_rows(csv: &str) -> Vec<serde_json::Map<String, serde_json::Value>> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    lines
        .map(|l| {
            header
                .iter()
                .zip(l.split(','))
                .map(|(h, v)| {
                    let v = match v {
                        "" => serde_json::Value::Null,
                        "true" | "false" => serde_json::Value::Bool(v == "true"),
                        n => serde_json::json!(n.parse::<f64>().expect("a number")),
                    };
                    (h.to_string(), v)
                })
                .collect()
        })
        .collect()
}

/// A JSON value with its integers as floats, to compare with [`csv_as_json_rows`].
fn as_floats(v: &serde_json::Value) -> serde_json::Value {
    match v {
        serde_json::Value::Number(n) => serde_json::json!(n.as_f64().unwrap()),
        other => other.clone(),
    }
}

#[test]
fn a_rectangle_query_prints_the_map_querys_json_shape() {
    let dir = TestDir::new();
    let rects = two_boxes(&dir);
    for q in [
        &["--at", "0.5,0.5,0.5", "--at", "2.0,0.5,0.5", "--at", "3.5,0.5,0.5"][..],
        &["--box", "-1,-1,-1,5,2,2"][..],
    ] {
        let csv = ok(&rmap(&[&["query", &rects], q].concat()));
        let json = ok(&rmap(&[&["query", &rects, "--format", "json"], q].concat()));
        // The keys in the CSV's column order, the rows first.
        let first_column = csv.split(',').next().unwrap();
        assert!(json.starts_with(&format!("{{\"rows\":[{{\"{first_column}\":")), "{json}");
        let doc: serde_json::Value = serde_json::from_str(&json).unwrap();
        let rows = doc["rows"].as_array().unwrap();
        let want = csv_as_json_rows(&csv);
        assert_eq!(rows.len(), want.len(), "{csv}\n{json}");
        for (row, want) in rows.iter().zip(&want) {
            for (k, v) in want {
                assert_eq!(&as_floats(&row[k]), v, "{k}: {csv}\n{json}");
            }
        }
        assert_eq!(doc["inflate"], 0.0);
        if q[0] == "--at" {
            assert_eq!(doc["points"], 3);
            assert_eq!(doc["inside"], 2, "the cubes hold x = 0.5 and 3.5, not the gap");
            // JSON alone lists every rectangle holding a point; the CSV has its count and first.
            for row in rows {
                let ids = row["rect_ids"].as_array().unwrap();
                assert_eq!(ids.len() as u64, row["rects"].as_u64().unwrap());
                assert_eq!(ids.first().cloned().unwrap_or_default(), row["first"]);
            }
        } else {
            assert_eq!(doc["count"].as_u64().unwrap() as usize, rows.len());
            assert_eq!(doc["box"]["min"], serde_json::json!([-1.0, -1.0, -1.0]));
        }
    }
}

#[test]
fn a_map_piped_in_answers_as_its_file_does() {
    let dir = TestDir::new();
    let m = wall_map(&dir);
    let bytes = std::fs::read(&m).unwrap();
    // `insert --out -` writes the file's bytes to stdout.
    let scan = dir.join("wall.xyz");
    let piped =
        rmap(&["insert", scan.to_str().unwrap(), "--origin", "0.05,0.05,0.05", "--out", "-"]);
    assert!(piped.status.success(), "insert --out - failed: {}", stderr(&piped));
    assert!(piped.stdout == bytes, "insert --out - wrote other bytes than --out FILE");
    let questions =
        ["--at", "2.05,0.35,0.15", "--box", "1.9,0,0,2.2,1,0.5", "--ray", "0.05,0.05,0.05,1,0,0"];
    fn ask<'a>(map: &'a str, questions: &[&'a str]) -> Vec<&'a str> {
        [&["query", map][..], questions].concat()
    }
    let ask = |map| ask(map, &questions);
    let from_file = ok(&rmap(&ask(&m)));
    assert!(from_file.contains("occupied"), "{from_file}");
    eqnice(&from_file, &ok(&rmap_with_stdin(&ask("-"), bytes.clone())));
    // OctoMap's files on stdin are told by their header.
    let bt = dir.join("wall.bt");
    ok(&rmap(&["convert", &m, bt.to_str().unwrap()]));
    let from_bt = ok(&rmap(&ask(bt.to_str().unwrap())));
    eqnice(&from_bt, &ok(&rmap_with_stdin(&ask("-"), std::fs::read(&bt).unwrap())));
    // convert and diff read stdin too.
    let again = dir.join("again.bt");
    ok(&rmap_with_stdin(&["convert", "-", again.to_str().unwrap()], bytes.clone()));
    assert!(std::fs::read(&again).unwrap() == std::fs::read(&bt).unwrap(), "convert - differs");
    ok(&rmap_with_stdin(&["diff", "-", &m], bytes.clone()));
    // A cut map, an empty stdin, and stdin named twice.
    let cut = rmap_with_stdin(&ask("-"), &bytes[..bytes.len() / 2]);
    fails(&cut, 1, &["<stdin>: byte", "truncated"]);
    fails(&rmap_with_stdin(&ask("-"), ""), 1, &["<stdin>: empty, not a map"]);
    fails(&rmap_with_stdin(&["query", "-", "--points", "-"], ""), 2, &["both read stdin"]);
    fails(&rmap_with_stdin(&["diff", "-", "-"], ""), 2, &["both read stdin"]);
    // The point-cloud commands alike.
    for cmd in [
        &["stats", "-", "-"][..],
        &["insert", "-", "-", "--origin", "0,0,0"],
        &["approximate3d", "-", "-"],
    ] {
        fails(&rmap_with_stdin(cmd, "1 2 3\n"), 2, &["`-` (stdin) is named more than once"]);
    }
}
