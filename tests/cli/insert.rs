//! CLI tests of `rmap insert`.

use crate::need_data;
use crate::util::*;

const STRUCTURES: [&str; 4] = ["octree", "hash", "kdtree", "rtree"];

/// Insert `args` with each structure; return each structure's dump (free cells included).
fn dumps_per_structure(args: &[&str]) -> Vec<(String, String)> {
    let dir = TestDir::new();
    STRUCTURES
        .iter()
        .map(|s| {
            let dump = dir.join(&format!("{s}.csv"));
            let map = dir.join(&format!("{s}.rmap"));
            let mut a: Vec<&str> = args.to_vec();
            a.extend(["--structure", s, "--dump-free", "--dump"]);
            a.push(dump.to_str().unwrap());
            a.extend(["--out", map.to_str().unwrap()]);
            ok(&rmap(&a));
            (s.to_string(), std::fs::read_to_string(&dump).unwrap())
        })
        .collect()
}

fn assert_four_way(args: &[&str], min_cells: usize) {
    let dumps = dumps_per_structure(args);
    let (first, text) = &dumps[0];
    let rows = text.lines().count() - 1;
    assert!(rows >= min_cells, "{first}: only {rows} cells");
    assert!(text.contains(",occupied\n") && text.contains(",free\n"));
    for (s, d) in &dumps[1..] {
        assert!(d == text, "{s} dump differs from {first}'s");
    }
}

#[test]
fn four_structures_agree_on_octomap_scan_dat() {
    let p = need_data!("octomap/scan.dat");
    // The scan has no pose; OctoMap's own example inserts it from the origin.
    assert_four_way(&["insert", &p, "--origin", "0,0,0", "--res", "0.2"], 100_000);
}

#[test]
fn four_structures_agree_on_the_3dtk_scans_with_poses() {
    let p = need_data!("uos_3dtk");
    assert_four_way(&["insert", &p, "--res", "0.25", "--max-range", "20"], 50_000);
}

#[test]
fn four_structures_agree_on_a_kitti_frame() {
    let p = need_data!("lidar/kitti_velodyne_000000.bin");
    assert_four_way(&["insert", &p, "--res", "0.4"], 50_000);
}

#[test]
fn cuboid_cells_and_metrics_row() {
    let p = need_data!("lidar/kitti_velodyne_000000.bin");
    let dir = TestDir::new();
    let dump = dir.join("c.csv");
    let metrics = dir.join("m.csv");
    ok(&rmap(&[
        "insert",
        &p,
        "--cell",
        "0.4,0.4,0.2",
        "--structure",
        "hash",
        "--dump",
        dump.to_str().unwrap(),
        "--metrics",
        metrics.to_str().unwrap(),
    ]));
    let text = std::fs::read_to_string(&dump).unwrap();
    let occupied = text.lines().count() - 1;
    assert!(text.lines().nth(1).unwrap().contains(",0.4,0.4,0.2,"));
    let m = std::fs::read_to_string(&metrics).unwrap();
    let mut lines = m.lines();
    assert_eq!(
        lines.next(),
        Some("structure,resolution,scans,points,cells,occupied,free,insert_seconds,memory_bytes")
    );
    let row: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(&row[..4], &["hash", "0.4x0.4x0.2", "1", "124668"]);
    assert_eq!(row[5].parse::<usize>().unwrap(), occupied);
    let cells: usize = row[4].parse().unwrap();
    assert_eq!(cells, occupied + row[6].parse::<usize>().unwrap());
    // A second run appends a row under the same header.
    ok(&rmap(&["insert", &p, "--res", "1", "--metrics", metrics.to_str().unwrap()]));
    let m = std::fs::read_to_string(&metrics).unwrap();
    assert_eq!(m.lines().count(), 3);
    assert!(m.lines().nth(2).unwrap().starts_with("octree,1,1,124668,"));
}

#[test]
fn append_equals_one_run_and_threads_do_not_matter() {
    let p = need_data!("uos_3dtk");
    let dir = TestDir::new();
    let path = |n: &str| dir.join(n).to_str().unwrap().to_owned();
    ok(&rmap(&[
        "insert",
        &p,
        "--res",
        "0.3",
        "--threads",
        "1",
        "--dump-free",
        "--dump",
        &path("all.csv"),
        "--out",
        &path("all.rmap"),
    ]));
    ok(&rmap(&[
        "insert",
        &p,
        "--res",
        "0.3",
        "--threads",
        "2",
        "--dump-free",
        "--dump",
        &path("all2.csv"),
    ]));
    ok(&rmap(&["insert", &p, "--scans", "0..1", "--res", "0.3", "--out", &path("inc.rmap")]));
    ok(&rmap(&[
        "insert",
        &p,
        "--scans",
        "1..3",
        "--append",
        "--out",
        &path("inc.rmap"),
        "--dump-free",
        "--dump",
        &path("inc.csv"),
    ]));
    let all = std::fs::read(path("all.csv")).unwrap();
    assert_eq!(all, std::fs::read(path("all2.csv")).unwrap(), "1 vs 2 threads");
    assert_eq!(all, std::fs::read(path("inc.csv")).unwrap(), "append vs one run");
    assert_eq!(std::fs::read(path("all.rmap")).unwrap(), std::fs::read(path("inc.rmap")).unwrap());
    // --append refuses a different structure.
    fails(
        &rmap(&[
            "insert",
            &p,
            "--scans",
            "0",
            "--append",
            "--out",
            &path("inc.rmap"),
            "--structure",
            "hash",
        ]),
        2,
        &["octree"],
    );
}

#[test]
fn ply_dump_is_binary_with_a_header() {
    let dir = TestDir::new();
    let scan = dir.create("s.xyz", "2.05 0.05 0.05\n2.05 1.05 0.05\n");
    let dump = dir.join("c.ply");
    ok(&rmap(&[
        "insert",
        scan.to_str().unwrap(),
        "--origin",
        "0.05,0.05,0.05",
        "--dump",
        dump.to_str().unwrap(),
    ]));
    let b = std::fs::read(&dump).unwrap();
    let head = String::from_utf8_lossy(&b[..400.min(b.len())]).into_owned();
    assert!(head.starts_with("ply\nformat binary_little_endian 1.0\n"), "{head}");
    assert!(head.contains("element vertex 2\n") && head.contains("property uchar occupied\n"));
}

#[test]
fn bad_flag_values_are_usage_errors() {
    let dir = TestDir::new();
    let scan = dir.create("s.xyz", "1 1 1\n");
    let s = scan.to_str().unwrap();
    fails(&rmap(&["insert", s, "--res", "-0.1"]), 2, &["cell size"]);
    fails(&rmap(&["insert", s, "--res=0"]), 2, &["cell size"]);
    fails(&rmap(&["insert", s, "--p-hit", "1.5"]), 2, &["p-hit"]);
    fails(&rmap(&["insert", s, "--clamp", "0.9,0.1"]), 2, &["clamp"]);
    fails(&rmap(&["insert", s, "--structure", "btree"]), 2, &["btree"]);
    fails(&rmap(&["insert", s, "--max-range", "0"]), 2, &["max-range"]);
    fails(
        &rmap(&["insert", s, "--dump", dir.join("x.txt").to_str().unwrap()]),
        2,
        &[".csv or .ply"],
    );
    fails(&rmap(&["insert", s, "--append"]), 2, &["--out"]);
    assert_eq!(dir.listing(), vec!["s.xyz"]);
}

#[test]
fn a_point_outside_the_extent_fails_and_writes_nothing() {
    let dir = TestDir::new();
    let scan = dir.create("s.xyz", "1 1 1\n2 2 2\n0 150000 0\n");
    let out = dir.join("m.rmap");
    let dump = dir.join("d.csv");
    let o = rmap(&[
        "insert",
        scan.to_str().unwrap(),
        "--origin",
        "0,0,0",
        "--out",
        out.to_str().unwrap(),
        "--dump",
        dump.to_str().unwrap(),
    ]);
    fails(&o, 1, &["s.xyz", "scan point 2", "outside the grid extent"]);
    assert_eq!(dir.listing(), vec!["s.xyz"]);
    // At 1 m cells the extent is ±1048 km: the same point is fine.
    let s = scan.to_str().unwrap();
    ok(&rmap(&["insert", s, "--origin", "0,0,0", "--res", "1", "--out", out.to_str().unwrap()]));
}

#[test]
fn corrupted_or_truncated_map_for_append_is_an_error_and_kept() {
    let dir = TestDir::new();
    let scan = dir.create("s.xyz", "3 0 0\n0 3 0\n");
    let s = scan.to_str().unwrap();
    let map = dir.join("m.rmap");
    let m = map.to_str().unwrap();
    ok(&rmap(&["insert", s, "--origin", "0,0,0", "--out", m]));
    let mut bytes = std::fs::read(&map).unwrap();
    let n = bytes.len();
    bytes[n - 10] ^= 0xff;
    std::fs::write(&map, &bytes).unwrap();
    let append = ["insert", s, "--origin", "0,0,0", "--append", "--out", m];
    fails(&rmap(&append), 1, &["m.rmap", "checksum mismatch"]);
    assert_eq!(std::fs::read(&map).unwrap(), bytes, "the bad map is left as it was");
    std::fs::write(&map, &bytes[..n / 2]).unwrap();
    fails(&rmap(&append), 1, &["m.rmap", "byte 96", "truncated"]);
    assert_eq!(dir.listing(), vec!["m.rmap", "s.xyz"]);
}
