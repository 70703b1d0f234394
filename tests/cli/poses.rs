//! CLI tests of `--poses`: the 3DTK scans as pose-less PLY files plus a TUM trajectory give
//! the uos folder's map; `rmap simulate --frame sensor`'s trajectories give the simulator's
//! map; pairing errors and bad poses files are one-line errors with nothing written.

use std::collections::HashSet;
use std::path::Path;

use rmap_io::{Format, ReadOptions, Reader, WriteFormat};

use crate::need_data;
use crate::util::*;

/// Insert `inputs` (plus `extra` flags) into a hash map at `res`, returning the dump
/// (free cells included).
fn dump(d: &TestDir, name: &str, inputs: &[&str], extra: &[&str], res: &str) -> String {
    let out = d.join(&format!("{name}.csv"));
    let mut args = vec!["insert"];
    args.extend_from_slice(inputs);
    args.extend_from_slice(extra);
    let out_s = out.to_str().unwrap().to_owned();
    args.extend_from_slice(&["--res", res, "--structure", "hash", "--dump-free", "--dump", &out_s]);
    ok(&rmap(&args));
    std::fs::read_to_string(out).unwrap()
}

/// Cells (dump rows) in one dump and not the other, and the cells of `a`.
fn differing(a: &str, b: &str) -> (usize, usize) {
    let sa: HashSet<&str> = a.lines().skip(1).collect();
    let sb: HashSet<&str> = b.lines().skip(1).collect();
    (sa.symmetric_difference(&sb).count(), sa.len())
}

/// Equal bytes, or fewer than 1 in 10⁵ cells differing (a rotation rebuilt from a
/// quaternion may move a point that sits on a cell face across it by rounding).
#[track_caller]
fn same_map(what: &str, want: &str, got: &str) {
    if want == got {
        eprintln!("{what}: equal bytes");
        return;
    }
    let (diff, cells) = differing(want, got);
    eprintln!("{what}: {diff} of {cells} cells differ");
    assert!(diff * 100_000 < cells, "{what}: {diff} of {cells} cells differ");
}

#[test]
fn three_dtk_scans_as_ply_with_a_tum_file_give_the_uos_folders_map() {
    let uos = need_data!("uos_3dtk");
    let d = TestDir::new();
    let plys = d.join("ply");
    std::fs::create_dir(&plys).unwrap();
    // The poses as the uos reader gives them (rmap's frame), written as TUM.
    let placed = rmap_io::read_all(&uos, &ReadOptions::default()).unwrap();
    assert_eq!(placed.len(), 3);
    let poses: Vec<_> = placed.iter().map(|s| s.info.pose.expect("a 3DTK pose")).collect();
    let mut tum = Vec::new();
    rmap_io::write_tum(&mut tum, poses.iter().enumerate().map(|(i, p)| (i as f64, p))).unwrap();
    let tum_path = d.create("poses.tum", &tum);
    // Each scan in its sensor frame (metres, right-handed): the .3d read as a stream,
    // which carries no pose.
    for k in 0..3 {
        let src = Path::new(&uos).join(format!("scan{k:03}.3d"));
        let file = std::io::BufReader::new(std::fs::File::open(&src).unwrap());
        let reader =
            Reader::new(file, &src.display().to_string(), Format::Uos, &ReadOptions::default())
                .unwrap();
        let scan = reader.scans_iter().next().unwrap().unwrap();
        assert_eq!(scan.info.pose, None);
        let out = plys.join(format!("scan{k:03}.ply"));
        rmap_io::write_points(&out, WriteFormat::PlyBinary, &scan.points).unwrap();
    }
    let plys_s = plys.to_str().unwrap();
    let tum_s = tum_path.to_str().unwrap();
    // Without poses the PLY files say nothing of their sensor: refused.
    fails(&rmap(&["insert", plys_s, "--res", "0.1"]), 2, &["--origin"]);
    let want = dump(&d, "uos", &[&uos], &[], "0.1");
    let got = dump(&d, "ply_tum", &[plys_s], &["--poses", tum_s], "0.1");
    let (occupied, free) =
        (want.lines().filter(|l| l.ends_with(",occupied")).count(), want.lines().count());
    assert!(occupied > 10_000 && free > 100_000, "{occupied} occupied of {free}");
    same_map("uos folder vs PLY + TUM", &want, &got);
    // The files one by one, in the order given, are the folder.
    let files: Vec<String> =
        (0..3).map(|k| plys.join(format!("scan{k:03}.ply")).to_str().unwrap().to_owned()).collect();
    let files: Vec<&str> = files.iter().map(String::as_str).collect();
    let by_file = dump(&d, "ply_files", &files, &["--poses", tum_s], "0.1");
    assert_eq!(by_file, got);
    // The same poses forced as KITTI lines (the 3×4 of each pose) give the same map.
    let mut kitti = Vec::new();
    rmap_io::write_kitti(&mut kitti, &poses).unwrap();
    let kitti_path = d.create("poses.txt", &kitti);
    let k = kitti_path.to_str().unwrap();
    let by_kitti =
        dump(&d, "ply_kitti", &[plys_s], &["--poses", k, "--poses-format", "kitti"], "0.1");
    same_map("uos folder vs PLY + KITTI", &want, &by_kitti);
}

#[test]
fn simulated_scans_in_the_sensor_frame_with_their_trajectory_give_the_simulators_map() {
    let d = TestDir::new();
    let sim = |dir: &str, frame: &str| {
        let out = d.join(dir);
        ok(&rmap(&[
            "simulate",
            "--out",
            out.to_str().unwrap(),
            "--format",
            "ply",
            "--frame",
            frame,
            "--scans",
            "3",
            "--beams",
            "16",
            "--step",
            "2",
            "--seed",
            "4",
        ]));
        out.to_str().unwrap().to_owned()
    };
    let world = sim("world", "world");
    let sensor = sim("sensor", "sensor");
    assert!(!Path::new(&world).join("poses.tum").exists());
    let tum = format!("{sensor}/poses.tum");
    let kitti = format!("{sensor}/poses.kitti");
    let tum_text = std::fs::read_to_string(&tum).unwrap();
    assert_eq!(tum_text.lines().filter(|l| !l.starts_with('#')).count(), 3);
    assert_eq!(std::fs::read_to_string(&kitti).unwrap().lines().count(), 3);
    // The simulator's own poses: the world-frame scans with their sensor origins.
    let want = dump(&d, "world", &[&world], &[], "0.2");
    let by_tum = dump(&d, "tum", &[&sensor], &["--poses", &tum], "0.2");
    let by_kitti = dump(&d, "kitti", &[&sensor], &["--poses", &kitti], "0.2");
    same_map("simulated world vs sensor + poses.tum", &want, &by_tum);
    same_map("simulated world vs sensor + poses.kitti", &want, &by_kitti);
    // The poses matter: the sensor-frame scans carry no origin without them.
    fails(&rmap(&["insert", &sensor, "--res", "0.2"]), 2, &["--origin"]);
    // stats reports each scan's origin as its pose's translation.
    let json = ok(&rmap(&["stats", "--format", "json", &sensor, "--poses", &tum]));
    let v: serde_json::Value = serde_json::from_str(json.trim()).unwrap();
    let second: Vec<f64> =
        tum_text.lines().nth(2).unwrap().split(' ').map(|t| t.parse().unwrap()).collect();
    let origin = &v["scan_poses"][1]["origin"];
    for (i, want) in second[1..4].iter().enumerate() {
        assert_eq!(origin[i].as_f64().unwrap(), *want, "{origin}");
    }
    // --frame sensor does not apply to 3DTK, which carries its poses.
    fails(
        &rmap(&[
            "simulate",
            "--out",
            d.join("x").to_str().unwrap(),
            "--format",
            "3dtk",
            "--frame",
            "sensor",
        ]),
        2,
        &["--frame sensor"],
    );
}

#[test]
fn a_count_that_differs_is_an_error_naming_both_counts_and_nothing_is_written() {
    let d = TestDir::new();
    let a = d.create("a.xyz", "1 0 0\n0 1 0\n");
    let b = d.create("b.xyz", "2 0 0\n");
    let two = d.create("two.tum", "0 0 0 0 0 0 0 1\n1 5 0 0 0 0 0 1\n");
    let three = d.create("three.tum", "0 0 0 0 0 0 0 1\n1 5 0 0 0 0 0 1\n2 9 0 0 0 0 0 1\n");
    let (a, b) = (a.to_str().unwrap(), b.to_str().unwrap());
    let out = d.join("m.rmap");
    let out_s = out.to_str().unwrap();
    let err = fails(
        &rmap(&["insert", a, "--poses", three.to_str().unwrap(), "--out", out_s]),
        1,
        &["three.tum", "3 poses for 1 scan in the inputs"],
    );
    assert_eq!(err.lines().count(), 1, "{err}");
    fails(
        &rmap(&["insert", a, b, "--poses", three.to_str().unwrap(), "--out", out_s]),
        1,
        &["3 poses for 2 scans"],
    );
    assert!(!out.exists());
    // Two inputs, two poses, in the order given: b's point is placed by the second.
    let two_s = two.to_str().unwrap();
    let json = ok(&rmap(&["stats", "--format", "json", a, b, "--poses", two_s]));
    let rows: Vec<serde_json::Value> =
        json.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(rows[0]["bbox_min"], serde_json::json!([0.0, 0.0, 0.0]));
    assert_eq!(rows[1]["bbox_min"], serde_json::json!([7.0, 0.0, 0.0]));
    assert_eq!(rows[1]["scan_poses"][0]["origin"], serde_json::json!([5.0, 0.0, 0.0]));
    // approximate3d merges the placed points (three points in a plane: all undefined).
    let undefined = d.join("u.csv");
    ok(&rmap(&[
        "approximate3d",
        a,
        b,
        "--poses",
        two_s,
        "--undefined",
        undefined.to_str().unwrap(),
    ]));
    eqnice("x,y,z\n1,0,0\n0,1,0\n7,0,0\n", &std::fs::read_to_string(&undefined).unwrap());
    // --scans cannot pick some of the scans the poses pair with.
    fails(&rmap(&["stats", a, "--poses", two_s, "--scans", "0..1"]), 2, &["--scans"]);
    // --poses-format and --calib need --poses; --calib is for KITTI poses.
    fails(&rmap(&["stats", a, "--poses-format", "tum"]), 2, &["--poses"]);
    let calib = d.create("calib.txt", "Tr: 1 0 0 0 0 1 0 0 0 0 1 0\n");
    fails(
        &rmap(&["stats", a, b, "--poses", two_s, "--calib", calib.to_str().unwrap()]),
        1,
        &["calib.txt", "--calib applies to KITTI poses", "tum"],
    );
}

#[test]
fn kitti_poses_with_a_calibration_are_in_the_velodyne_frame() {
    let d = TestDir::new();
    let a = d.create("000000.xyz", "1 0 0\n");
    // The camera moves 2 m along its z (forward); Tr maps velodyne x forward to camera z.
    let poses = d.create("00.txt", "1 0 0 0 0 1 0 0 0 0 1 2\n");
    let calib =
        d.create("calib.txt", "P0: 1 0 0 0 0 1 0 0 0 0 1 0\nTr: 0 -1 0 0 0 0 -1 0 1 0 0 0\n");
    let (a, p, c) = (a.to_str().unwrap(), poses.to_str().unwrap(), calib.to_str().unwrap());
    let stats = |extra: &[&str]| {
        let mut args = vec!["stats", "--format", "json", a, "--poses", p];
        args.extend_from_slice(extra);
        let v: serde_json::Value = serde_json::from_str(ok(&rmap(&args)).trim()).unwrap();
        let o = &v["scan_poses"][0]["origin"];
        [0, 1, 2].map(|i| o[i].as_f64().unwrap())
    };
    let near = |a: [f64; 3], b: [f64; 3]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12);
    // As they are: 2 m along z; through Tr (rotations composed as quaternions, so to
    // rounding): 2 m along the velodyne's x.
    assert_eq!(stats(&[]), [0.0, 0.0, 2.0]);
    let via = stats(&["--calib", c]);
    assert!(near(via, [2.0, 0.0, 0.0]), "{via:?}");
}

#[test]
fn a_conf_pairs_by_file_name_and_replacing_a_pose_is_warned() {
    let d = TestDir::new();
    let a = d.create("a.xyz", "1 0 0\n");
    let b = d.create("b.xyz", "1 0 0\n");
    let conf = d.create(
        "s.conf",
        "camera 0 0 1 0 0 0 1\nbmesh b.xyz 0 5 0 0 0 0 1\nbmesh a.xyz 3 0 0 0 0 0 1\n",
    );
    let (a, b, c) = (a.to_str().unwrap(), b.to_str().unwrap(), conf.to_str().unwrap());
    let json = ok(&rmap(&["stats", "--format", "json", a, b, "--poses", c]));
    let rows: Vec<serde_json::Value> =
        json.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(rows[0]["bbox_min"], serde_json::json!([4.0, 0.0, 0.0]));
    assert_eq!(rows[1]["bbox_min"], serde_json::json!([1.0, 5.0, 0.0]));
    let z = d.create("z.xyz", "1 0 0\n");
    fails(
        &rmap(&["stats", z.to_str().unwrap(), "--poses", c]),
        1,
        &["s.conf", "no bmesh line for scan z.xyz"],
    );
    // A uos folder's own poses are replaced, with a warning.
    let uos = need_data!("uos_3dtk");
    let tum = d.create("p.tum", "0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n2 2 0 0 0 0 0 1\n");
    let o = rmap(&["stats", "--format", "json", &uos, "--poses", tum.to_str().unwrap()]);
    let out = ok(&o);
    assert!(stderr(&o).contains("--poses replaces the pose the input gives"), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["scan_poses"][2]["origin"], serde_json::json!([2.0, 0.0, 0.0]));
}

#[test]
fn bad_poses_files_are_one_line_errors_naming_file_and_line() {
    let d = TestDir::new();
    let a = d.create("a.xyz", "1 0 0\n");
    let a = a.to_str().unwrap();
    let out = d.join("m.rmap");
    let cases: &[(&str, &str, &str)] = &[
        ("nan.tum", "0 0 0 0 0 0 0 1\n1 nan 0 0 0 0 0 1\n", "line 2: non-finite"),
        ("cols.tum", "0 0 0 0 0 0 1\n", "line 1: cannot tell the poses format from 7 fields"),
        ("empty.tum", "", "no poses (empty file?)"),
        ("zero.tum", "# t x y z qx qy qz qw\n0 0 0 0 0 0 0 0\n", "line 2: quaternion of norm 0"),
        ("scaled.txt", "1.01 0 0 0 0 1.01 0 0 0 0 1.01 0\n", "line 1: rotation not orthonormal"),
    ];
    for (name, text, want) in cases {
        let p = d.create(name, text);
        let err = fails(
            &rmap(&["insert", a, "--poses", p.to_str().unwrap(), "--out", out.to_str().unwrap()]),
            1,
            &[name, want],
        );
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(!out.exists());
    }
}

#[test]
fn the_real_workload_of_compare_is_placed_by_the_poses() {
    let d = TestDir::new();
    let a = d.create("a.xyz", "1 0 0\n0 1 0\n0 0 1\n1 1 1\n");
    let b = d.create("b.xyz", "2 0 0\n2 1 0\n2 0 1\n3 1 1\n");
    let two = d.create("two.tum", "0 0 0 0 0 0 0 1\n1 5 0 0 0 0 0 1\n");
    let (a, b, two) = (a.to_str().unwrap(), b.to_str().unwrap(), two.to_str().unwrap());
    let cells = |out: &str, extra: &[&str]| {
        let out = d.join(out);
        let mut args = vec![
            "compare",
            a,
            b,
            "--workload",
            "real",
            "--structures",
            "hash",
            "--res",
            "0.5",
            "--repeat",
            "1",
            "--no-plots",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        ok(&rmap(&args));
        let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
        let row = csv
            .lines()
            .find(|l| l.starts_with("occupancy,real,all,hash,") && l.contains(",cells,"));
        row.unwrap().rsplit(',').next().unwrap().parse::<usize>().unwrap()
    };
    // Without poses a text cloud has no sensor: endpoints only, one cell each (8 points, 8
    // cells at 0.5 m). With them the rays from (0,0,0) and (5,0,0) clear space too.
    assert_eq!(cells("plain", &[]), 8);
    assert!(cells("posed", &["--poses", two]) > 8);
    // A count that differs: the error, and no output folder.
    let out = d.join("bad");
    fails(
        &rmap(&[
            "compare",
            a,
            "--poses",
            two,
            "--workload",
            "real",
            "--out",
            out.to_str().unwrap(),
        ]),
        1,
        &["2 poses for 1 scan"],
    );
    assert!(!out.exists());
}
