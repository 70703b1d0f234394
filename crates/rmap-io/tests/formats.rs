//! Real-data tests of the PLY, PCD, LAS, KITTI and XYZ readers, bad-input tests, and
//! writer round trips.
//!
//! Expected counts and bounds were computed once by an independent Python script
//! (plain `struct` decoding, its own LZF decoder; not this crate) and cross-checked
//! against `shared/data/SOURCES.md`: every count and finite count below matches the
//! table there, and the bounds agree with the ranges it states (scan.dat: x 0..27,
//! y -15..16, z -1..10 m; bunnies ~0.15 m tall; autzen in feet, UTM for ISPRS).

use std::io::Write;
use std::path::Path;

use rmap_geom::Point3;
use rmap_io::{
    Chunk, Column, ColumnType, Error, Format, Location, ReadOptions, Reader, TableWriter, Value,
    WriteFormat, read_all, write_points,
};
use rmap_testdata::data_dir;

/// (file, finite points, skipped, bbox min, bbox max)
type Expect = (&'static str, u64, u64, [f64; 3], [f64; 3]);

const EXPECTED: &[Expect] = &[
    (
        "las/autzen_trim.las",
        110000,
        0,
        [636001.76, 848935.2000000001, 406.26],
        [637179.22, 849497.9, 520.51],
    ),
    (
        "las/simple.las",
        1065,
        0,
        [635619.85, 848899.7000000001, 406.59000000000003],
        [638982.55, 853535.43, 586.38],
    ),
    (
        "lidar/fast_gicp_251370668.pcd",
        69088,
        0,
        [-23.337478637695312, -74.68161010742188, -2.957335948944092],
        [19.024696350097656, 8.919509887695312, 10.79593563079834],
    ),
    (
        "lidar/fast_gicp_251371071.pcd",
        69792,
        0,
        [-23.75901985168457, -52.00114059448242, -3.021289825439453],
        [18.47993278503418, 6.507869243621826, 9.172804832458496],
    ),
    (
        "lidar/kitti_velodyne_000000.bin",
        124668,
        0,
        [-78.08739471435547, -55.723411560058594, -11.556541442871094],
        [77.96733093261719, 44.87861251831055, 2.82534122467041],
    ),
    (
        "lidar/kitti_velodyne_000001.bin",
        124605,
        0,
        [-79.1606216430664, -54.585086822509766, -11.2955322265625],
        [79.74147033691406, 51.2191276550293, 2.8168277740478516],
    ),
    (
        "lidar/kitti_velodyne_000002.bin",
        124478,
        0,
        [-79.46107482910156, -53.13313674926758, -11.03048324584961],
        [78.9743423461914, 44.13290023803711, 2.8398358821868896],
    ),
    ("octomap/scan.dat", 88206, 0, [-0.0799911, -15.1026, -1.03673], [27.1628, 16.4627, 10.1088]),
    ("pcl/bunny.pcd", 397, 0, [-0.093938, 0.03742, -0.055026], [0.059562, 0.1845, 0.057803]),
    (
        "pcl/milk.pcd",
        13704,
        0,
        [-0.14008289575576782, -0.26377999782562256, 0.7139999866485596],
        [0.013806669972836971, -0.011728569865226746, 0.890999972820282],
    ),
    (
        "pcl/office1.pcd",
        254456,
        52744,
        [-2.6454761028289795, -2.1964290142059326, 1.8329999446868896],
        [1.5043599605560303, 1.581246018409729, 5.363999843597412],
    ),
    (
        "pcl/room_scan1.pcd",
        112586,
        0,
        [-13.799779891967773, -6.492819786071777, -1.3517049551010132],
        [15.447110176086426, 7.979565143585205, 1.7090929746627808],
    ),
    (
        "pcl/room_scan2.pcd",
        112624,
        0,
        [-12.552040100097656, -10.9193696975708, -1.7183549404144287],
        [12.299489974975586, 10.050439834594727, 1.8821250200271606],
    ),
    (
        "pcl/table_scene_mug_stereo_textured.pcd",
        209280,
        97920,
        [-0.45642998814582825, -0.5107399821281433, 0.6900100111961365],
        [0.715179979801178, 0.1792300045490265, 2.5927000045776367],
    ),
    (
        "rgbd/3dmatch_cloud_bin_0.ply",
        258342,
        0,
        [-1.350000023841858, -1.4459999799728394, 0.800000011920929],
        [1.49399995803833, 0.690000057220459, 3.49399995803833],
    ),
    (
        "rgbd/3dmatch_cloud_bin_4.ply",
        313395,
        0,
        [-1.3980000019073486, -1.1399999856948853, 0.7940000295639038],
        [1.49399995803833, 0.8220000267028809, 2.941999912261963],
    ),
    (
        "rgbd/pcl_pairwise_capture0001.pcd",
        249647,
        57553,
        [-1.7228200435638428, -1.1952769756317139, 1.5119999647140503],
        [1.223436951637268, 0.7809628844261169, 3.1570000648498535],
    ),
    (
        "rgbd/pcl_pairwise_capture0002.pcd",
        249931,
        57269,
        [-1.6922600269317627, -1.1896259784698486, 1.5390000343322754],
        [1.264343023300171, 0.7692999839782715, 3.1010000705718994],
    ),
    (
        "rgbd/pcl_pairwise_capture0003.pcd",
        248494,
        58706,
        [-1.7713890075683594, -1.183974027633667, 1.4490000009536743],
        [1.2668019533157349, 0.7616229057312012, 3.621000051498413],
    ),
    (
        "stanford_bunny/bun000.ply",
        40256,
        0,
        [-0.09475, 0.0357363, -0.0586982],
        [0.061, 0.18794, 0.0587228],
    ),
    (
        "stanford_bunny/bun045.ply",
        40097,
        0,
        [-0.06325, 0.0342091, -0.0451653],
        [0.084, 0.187639, 0.0935233],
    ),
    (
        "stanford_bunny/bun090.ply",
        30379,
        0,
        [-0.05925, 0.0350033, -0.0748457],
        [0.062, 0.187934, 0.060868],
    ),
    (
        "stanford_bunny/bun315.ply",
        35336,
        0,
        [-0.0735, 0.034122, -0.0194927],
        [0.0735, 0.186932, 0.100634],
    ),
    (
        "stanford_bunny/bun_zipper.ply",
        35947,
        0,
        [-0.0946899, 0.0329874, -0.0618736],
        [0.0610091, 0.187321, 0.0587997],
    ),
    (
        "stanford_bunny/bun_zipper_res2.ply",
        8171,
        0,
        [-0.0945716, 0.0333891, -0.0618736],
        [0.0609346, 0.186643, 0.0586895],
    ),
    (
        "stanford_bunny/bun_zipper_res3.ply",
        1889,
        0,
        [-0.0943643, 0.0334143, -0.0616721],
        [0.0609346, 0.184813, 0.0584651],
    ),
    (
        "stanford_bunny/bun_zipper_res4.ply",
        453,
        0,
        [-0.0931466, 0.0336204, -0.056644],
        [0.0581591, 0.181897, 0.0578008],
    ),
    (
        "terrain_isprs/samp11-utm-ground.pcd",
        21786,
        0,
        [512700.875, 5403547.5, 295.25],
        [512834.75, 5403850.0, 399.8599853515625],
    ),
    (
        "terrain_isprs/samp11-utm.pcd",
        38010,
        0,
        [512700.875, 5403547.5, 295.25],
        [512834.75, 5403850.0, 404.0799865722656],
    ),
];

struct Summary {
    points: u64,
    skipped: u64,
    min: [f64; 3],
    max: [f64; 3],
    reader: Reader,
}

/// Stream a file in small chunks (so chunk boundaries are exercised) and summarise it,
/// in the file's own units (the LAS figures are in feet).
fn summarise(path: &Path, chunk_size: usize) -> Summary {
    let opts = ReadOptions { chunk_size, keep_units: true, ..ReadOptions::default() };
    let mut reader = Reader::from_path(path, &opts).unwrap_or_else(|e| panic!("{e}"));
    let mut chunk = Chunk::default();
    let (mut min, mut max) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    let mut points = 0u64;
    while reader.read_chunk(&mut chunk).unwrap_or_else(|e| panic!("{e}")) {
        assert!(chunk.points.len() <= chunk_size, "chunk of {} > {chunk_size}", chunk.points.len());
        for p in &chunk.points {
            for k in 0..3 {
                min[k] = min[k].min(p[k]);
                max[k] = max[k].max(p[k]);
            }
        }
        points += chunk.points.len() as u64;
    }
    Summary { points, skipped: reader.skipped(), min, max, reader }
}

fn close(a: [f64; 3], b: [f64; 3]) -> bool {
    a.iter().zip(&b).all(|(x, y)| (x - y).abs() <= 1e-9 * y.abs().max(1.0))
}

#[test]
fn every_real_file_has_its_true_count_skipped_and_bounds() {
    let Some(dir) = data_dir() else { return };
    for &(file, points, skipped, min, max) in EXPECTED {
        let s = summarise(&dir.join(file), 10_000);
        assert_eq!(s.points, points, "{file}: finite points");
        assert_eq!(s.points, s.reader.points_read(), "{file}: reader's own count");
        assert_eq!(s.skipped, skipped, "{file}: skipped");
        assert!(close(s.min, min), "{file}: bbox min {:?} != {min:?}", s.min);
        assert!(close(s.max, max), "{file}: bbox max {:?} != {max:?}", s.max);
        assert_eq!(s.reader.scans().len(), 1, "{file}: one scan");
    }
}

#[test]
fn every_point_file_in_the_folder_is_covered() {
    let Some(dir) = data_dir() else { return };
    let mut found = Vec::new();
    for sub in std::fs::read_dir(&dir).unwrap().flatten() {
        if !sub.path().is_dir() || sub.file_name() == "uos_3dtk" {
            continue; // 3DTK scan folders are io-scans' (tests/scans.rs).
        }
        for f in std::fs::read_dir(sub.path()).unwrap().flatten() {
            let rel = format!(
                "{}/{}",
                sub.file_name().to_string_lossy(),
                f.file_name().to_string_lossy()
            );
            let is_points = matches!(
                Format::from_path(&f.path()),
                Ok(Format::Ply | Format::Pcd | Format::Las | Format::Kitti)
            );
            if is_points || rel == "octomap/scan.dat" {
                found.push(rel);
            }
        }
    }
    found.sort();
    let listed: Vec<&str> = EXPECTED.iter().map(|e| e.0).collect();
    assert_eq!(
        found, listed,
        "a point file in the data folder has no expectation (or one vanished)"
    );
}

#[test]
fn chunk_size_does_not_change_the_points() {
    let Some(dir) = data_dir() else { return };
    for file in [
        "stanford_bunny/bun_zipper_res4.ply",
        "pcl/bunny.pcd",
        "pcl/milk.pcd",
        "las/simple.las",
        "lidar/fast_gicp_251370668.pcd",
    ] {
        let path = dir.join(file);
        let whole = read_all(&path, &ReadOptions::default()).unwrap();
        let small =
            read_all(&path, &ReadOptions { chunk_size: 7, ..ReadOptions::default() }).unwrap();
        assert_eq!(whole.len(), 1);
        assert_eq!(whole[0].points, small[0].points, "{file}");
    }
}

#[test]
fn pcd_viewpoints_become_poses_without_moving_the_points() {
    let Some(dir) = data_dir() else { return };
    // Identity viewpoint: no pose.
    let r = summarise(&dir.join("pcl/room_scan1.pcd"), 1 << 16).reader;
    assert_eq!(r.scans()[0].pose, None);
    assert_eq!(r.scans()[0].origin, Point3::origin());
    // VIEWPOINT 0 0 0 0 1 0 0 (180° about x, as OpenNI captures carry): the pose is kept,
    // the points stay in the cloud frame (z forward, as SOURCES.md says: z in 1.8..5.4 m).
    let s = summarise(&dir.join("pcl/office1.pcd"), 1 << 16);
    let info = &s.reader.scans()[0];
    let pose = info.pose.expect("office1 has a non-identity viewpoint");
    assert_eq!(info.origin, Point3::origin());
    let flipped = pose * Point3::new(1.0, 2.0, 3.0);
    assert!((flipped - Point3::new(1.0, -2.0, -3.0)).norm() < 1e-12, "{flipped}");
    assert!(s.min[2] > 1.8 && s.max[2] < 5.4);
    let d: std::collections::HashMap<_, _> = s.reader.details().into_iter().collect();
    assert_eq!(d["data"], "binary_compressed");
    assert_eq!(d["viewpoint"], "0 0 0 0 1 0 0");
    assert_eq!(d["fields"], "x:F4 y:F4 z:F4 rgb:F4");
    assert_eq!(d["height"], "480");
}

#[test]
fn pcd_points_come_out_bit_for_bit_whatever_the_viewpoint() {
    // PCL never moves points by the viewpoint: the stored values are the world-frame points.
    let pcd = "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n\
               WIDTH 3\nHEIGHT 1\nVIEWPOINT 1.5 -2 0.25 0.8660254 0.5 0 0\nPOINTS 3\nDATA ascii\n\
               0.1 0.2 0.3\n-12.345 6.789 0.001\n1000.5 -0.7 3.3\n";
    let stored = [[0.1, 0.2, 0.3], [-12.345, 6.789, 0.001], [1000.5, -0.7, 3.3]];
    let r = Reader::new(
        std::io::Cursor::new(pcd.as_bytes().to_vec()),
        "<stdin>",
        Format::Pcd,
        &ReadOptions::default(),
    )
    .unwrap();
    let scan = r.scans_iter().next().unwrap().unwrap();
    assert!(scan.info.pose.is_some());
    assert_eq!(scan.info.origin, Point3::new(1.5, -2.0, 0.25));
    let want: Vec<Point3> = stored.iter().map(|&p| Point3::from(p)).collect();
    assert_eq!(scan.points, want);
}

#[test]
fn ply_and_las_details() {
    let Some(dir) = data_dir() else { return };
    let r = summarise(&dir.join("stanford_bunny/bun000.ply"), 1 << 16).reader;
    let d: std::collections::HashMap<_, _> = r.details().into_iter().collect();
    assert_eq!(d["ply_format"], "ascii 1.0");
    assert_eq!(d["vertex_properties"], "x:float y:float z:float");
    assert_eq!(d["elements"], "vertex 40256, range_grid 204800");
    let r = summarise(&dir.join("rgbd/3dmatch_cloud_bin_0.ply"), 1 << 16).reader;
    let d: std::collections::HashMap<_, _> = r.details().into_iter().collect();
    assert_eq!(d["ply_format"], "binary_little_endian 1.0");
    let r = summarise(&dir.join("las/autzen_trim.las"), 1 << 16).reader;
    let d: std::collections::HashMap<_, _> = r.details().into_iter().collect();
    assert_eq!(d["las_version"], "1.2");
    assert_eq!(d["point_format"], "3");
    assert_eq!(d["points_declared"], "110000");
    assert_eq!(d["scale"], "0.01 0.01 0.01");
    assert_eq!(d["offset"], "0 0 0");
    assert!(d["units"].starts_with("foot"), "{}", d["units"]);
    let r = summarise(&dir.join("las/simple.las"), 1 << 16).reader;
    let d: std::collections::HashMap<_, _> = r.details().into_iter().collect();
    assert!(d["units"].starts_with("unknown"), "{}", d["units"]);
}

#[test]
fn stdin_like_streams_read_the_same() {
    let Some(dir) = data_dir() else { return };
    for (file, format) in [
        ("las/simple.las", Format::Las),
        ("pcl/milk.pcd", Format::Pcd),
        ("rgbd/3dmatch_cloud_bin_0.ply", Format::Ply),
    ] {
        let bytes = std::fs::read(dir.join(file)).unwrap();
        let r =
            Reader::new(std::io::Cursor::new(bytes), "<stdin>", format, &ReadOptions::default())
                .unwrap();
        let scans: Vec<_> = r.scans_iter().collect::<Result<_, _>>().unwrap();
        let direct = read_all(dir.join(file), &ReadOptions::default()).unwrap();
        assert_eq!(scans[0].points, direct[0].points, "{file}");
    }
}

// ---------------------------------------------------------------- bad input

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

/// Read a file to the end and return the error it must give.
fn read_err(path: &Path) -> Error {
    match read_all(path, &ReadOptions::default()) {
        Ok(scans) => panic!("{} read without error: {} scans", path.display(), scans.len()),
        Err(e) => e,
    }
}

fn assert_invalid(e: &Error, path: &Path, at: fn(&Location) -> bool, words: &str) {
    let text = e.to_string();
    assert!(text.contains(&path.display().to_string()), "error does not name the file: {text}");
    assert!(text.contains(words), "error {text:?} lacks {words:?}");
    assert!(!text.contains('\n'), "error is not one line: {text:?}");
    match e {
        Error::Invalid { at: loc, .. } => assert!(at(loc), "wrong location {loc:?} in {text}"),
        other => panic!("not an Invalid error: {other:?}"),
    }
}

fn is_byte(l: &Location) -> bool {
    matches!(l, Location::Byte(_))
}
fn is_line(l: &Location) -> bool {
    matches!(l, Location::Line(_))
}

fn binary_ply(count_declared: usize, points: &[[f32; 3]]) -> Vec<u8> {
    let mut b = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex {count_declared}\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    )
    .into_bytes();
    for p in points {
        for v in p {
            b.extend_from_slice(&v.to_le_bytes());
        }
    }
    b
}

#[test]
fn ply_header_that_lies_about_its_count_is_truncated_at_a_byte() {
    let d = tmp();
    let path = d.path().join("lie.ply");
    let bytes = binary_ply(5, &[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
    let header_len = bytes.len() - 24;
    std::fs::write(&path, &bytes).unwrap();
    let e = read_err(&path);
    assert_invalid(&e, &path, is_byte, "truncated");
    assert!(e.to_string().contains(&format!("byte {}", header_len + 24)), "{e}");
    // Cut inside a record: the byte where the data ends.
    std::fs::write(&path, &bytes[..bytes.len() - 5]).unwrap();
    let e = read_err(&path);
    assert!(e.to_string().contains(&format!("byte {}", header_len + 19)), "{e}");
}

#[test]
fn ascii_ply_truncated_names_the_line() {
    let d = tmp();
    let path = d.path().join("cut.ply");
    std::fs::write(&path, "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n4 5 6\n").unwrap();
    let e = read_err(&path);
    assert_invalid(&e, &path, is_line, "truncated");
    assert!(e.to_string().contains("line 10"), "{e}");
    // Faces after the vertices are read past too: a cut face list is truncation.
    std::fs::write(
        &path,
        "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n1 2 3\n3 0 0 0\n",
    )
    .unwrap();
    assert_invalid(&read_err(&path), &path, is_line, "face");
}

#[test]
fn unknown_ply_property_type_is_named() {
    let d = tmp();
    let path = d.path().join("t.ply");
    std::fs::write(&path, "ply\nformat ascii 1.0\nelement vertex 1\nproperty float128 x\nproperty float y\nproperty float z\nend_header\n1 2 3\n").unwrap();
    let e = read_err(&path);
    assert_invalid(&e, &path, is_line, "unknown PLY property type \"float128\"");
    assert!(e.to_string().contains("line 4"), "{e}");
}

#[test]
fn empty_files_are_errors_at_byte_zero() {
    let d = tmp();
    for name in ["e.ply", "e.pcd", "e.las"] {
        let path = d.path().join(name);
        std::fs::write(&path, b"").unwrap();
        let e = read_err(&path);
        assert_invalid(&e, &path, is_byte, "empty file");
    }
}

#[test]
fn binary_data_given_as_text_is_rejected() {
    let d = tmp();
    let mut b = Vec::new();
    for v in [0.0f32, 1.0, 0.0, 0.5, 1e-3, 0.0, 7.0, 0.2] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    // KITTI records named .xyz: the text reader meets NUL bytes.
    let path = d.path().join("cloud.xyz");
    std::fs::write(&path, &b).unwrap();
    let e = read_err(&path);
    assert_invalid(&e, &path, is_line, "binary data");
    // The same forced to be read as PLY / PCD: no header.
    let path = d.path().join("x.bin");
    std::fs::write(&path, &b).unwrap();
    for format in [Format::Ply, Format::Pcd] {
        let opts = ReadOptions { format: Some(format), ..ReadOptions::default() };
        let e = read_all(&path, &opts).unwrap_err();
        let text = e.to_string();
        assert!(text.contains("x.bin") && !text.contains('\n'), "{text}");
    }
}

#[test]
fn pcd_truncated_and_lying_headers() {
    let d = tmp();
    let path = d.path().join("cut.pcd");
    let head = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA binary\n";
    let mut b = head.as_bytes().to_vec();
    for v in [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    std::fs::write(&path, &b).unwrap();
    let e = read_err(&path);
    assert_invalid(&e, &path, is_byte, "truncated");
    assert!(e.to_string().contains(&format!("byte {}", head.len() + 28)), "{e}");
    // ascii, two of three lines.
    let ascii = head.replace("DATA binary", "DATA ascii") + "1 2 3\n4 5 6\n";
    std::fs::write(&path, &ascii).unwrap();
    let e = read_err(&path);
    assert_invalid(&e, &path, is_line, "truncated");
    assert!(e.to_string().contains("line 13"), "{e}");
    // binary_compressed whose sizes do not match POINTS.
    let mut c = head.replace("DATA binary", "DATA binary_compressed").into_bytes();
    c.extend_from_slice(&4u32.to_le_bytes());
    c.extend_from_slice(&24u32.to_le_bytes());
    c.extend_from_slice(&[0, 0, 0, 0]);
    std::fs::write(&path, &c).unwrap();
    assert_invalid(&read_err(&path), &path, is_byte, "POINTS 3");
    // A header missing its DATA line.
    std::fs::write(&path, "VERSION 0.7\nFIELDS x y z\n").unwrap();
    assert_invalid(&read_err(&path), &path, is_byte, "truncated PCD header");
    // No z field.
    std::fs::write(&path, head.replace("FIELDS x y z", "FIELDS x y w")).unwrap();
    assert_invalid(&read_err(&path), &path, |l| *l == Location::None, "no \"z\"");
}

#[test]
fn pcd_integer_fields_and_nan_points() {
    let d = tmp();
    let path = d.path().join("i.pcd");
    let mut b = "VERSION 0.7\nFIELDS x y z\nSIZE 2 4 8\nTYPE I U F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA binary\n"
        .as_bytes()
        .to_vec();
    b.extend_from_slice(&(-3i16).to_le_bytes());
    b.extend_from_slice(&7u32.to_le_bytes());
    b.extend_from_slice(&0.5f64.to_le_bytes());
    b.extend_from_slice(&1i16.to_le_bytes());
    b.extend_from_slice(&2u32.to_le_bytes());
    b.extend_from_slice(&f64::NAN.to_le_bytes());
    std::fs::write(&path, &b).unwrap();
    let scans = read_all(&path, &ReadOptions::default()).unwrap();
    assert_eq!(scans[0].points, vec![Point3::new(-3.0, 7.0, 0.5)]);
    assert_eq!(scans[0].skipped, 1);
    let strict = ReadOptions { strict: true, ..ReadOptions::default() };
    let e = read_all(&path, &strict).unwrap_err();
    assert!(e.to_string().contains("byte"), "{e}");
}

#[test]
fn las_header_that_lies_about_its_count() {
    let Some(dir) = data_dir() else { return };
    let d = tmp();
    let path = d.path().join("cut.las");
    let bytes = std::fs::read(dir.join("las/simple.las")).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() - 100]).unwrap();
    let e = read_err(&path);
    assert_invalid(&e, &path, is_byte, "truncated");
    assert!(e.to_string().contains(&format!("byte {}", bytes.len() - 100)), "{e}");
    // A file cut inside the header.
    std::fs::write(&path, &bytes[..50]).unwrap();
    let e = read_err(&path);
    assert!(e.to_string().contains("cut.las") && !e.to_string().contains('\n'), "{e}");
}

#[test]
fn binary_big_endian_and_double_and_list_vertices() {
    let d = tmp();
    let path = d.path().join("be.ply");
    let mut b = b"ply\nformat binary_big_endian 1.0\ncomment x\nelement vertex 2\nproperty double x\nproperty uchar flag\nproperty list uchar int idx\nproperty short y\nproperty int z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n".to_vec();
    for (x, flag, list, y, z) in
        [(1.5f64, 9u8, vec![1i32, 2], -2i16, 40i32), (-0.25, 0, vec![], 3, -5)]
    {
        b.extend_from_slice(&x.to_be_bytes());
        b.push(flag);
        b.push(list.len() as u8);
        for v in list {
            b.extend_from_slice(&v.to_be_bytes());
        }
        b.extend_from_slice(&y.to_be_bytes());
        b.extend_from_slice(&z.to_be_bytes());
    }
    b.push(3);
    for v in [0i32, 1, 0] {
        b.extend_from_slice(&v.to_be_bytes());
    }
    std::fs::write(&path, &b).unwrap();
    let scans = read_all(&path, &ReadOptions::default()).unwrap();
    assert_eq!(scans[0].points, vec![Point3::new(1.5, -2.0, 40.0), Point3::new(-0.25, 3.0, -5.0)]);
    // The same cut inside the face element: truncated.
    std::fs::write(&path, &b[..b.len() - 2]).unwrap();
    assert_invalid(&read_err(&path), &path, is_byte, "face");
}

// ---------------------------------------------------------------- writers

#[test]
fn points_round_trip_through_every_writer() {
    let d = tmp();
    let points = vec![
        Point3::new(0.1, -2.5, 1e-7),
        Point3::new(637179.22, 849497.9, 520.51),
        Point3::new(-0.0, 1.0 / 3.0, f64::MAX),
    ];
    for (name, format) in [
        ("p.csv", WriteFormat::Csv),
        ("p.xyz", WriteFormat::Xyz),
        ("p.ply", WriteFormat::PlyBinary),
        ("pa.ply", WriteFormat::PlyAscii),
    ] {
        let path = d.path().join(name);
        write_points(&path, format, &points).unwrap();
        let back = read_all(&path, &ReadOptions::default()).unwrap();
        assert_eq!(back[0].points, points, "{name}: not bit-exact");
        // Same input, same bytes.
        let first = std::fs::read(&path).unwrap();
        write_points(&path, format, &points).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), first, "{name}: not deterministic");
    }
    assert_eq!(
        std::fs::read_to_string(d.path().join("p.csv")).unwrap(),
        "x,y,z\n0.1,-2.5,1e-7\n637179.22,849497.9,520.51\n-0.0,0.3333333333333333,1.7976931348623157e308\n"
    );
}

#[test]
fn tables_of_cells_write_all_column_types() {
    let d = tmp();
    let cols = vec![
        Column::new("x", ColumnType::F64),
        Column::new("size", ColumnType::F32),
        Column::new("log_odds", ColumnType::F32),
        Column::new("state", ColumnType::U8),
        Column::new("depth", ColumnType::I32),
    ];
    let rows: [[Value; 5]; 2] = [
        [Value::F64(0.05), Value::F32(0.1), Value::F32(0.85), Value::U8(2), Value::I32(16)],
        [Value::F64(-1.25), Value::F32(0.2), Value::F32(-0.4), Value::U8(1), Value::I32(-1)],
    ];
    for (name, format) in [
        ("cells.ply", WriteFormat::PlyBinary),
        ("cells_ascii.ply", WriteFormat::PlyAscii),
        ("cells.csv", WriteFormat::Csv),
    ] {
        let path = d.path().join(name);
        let mut w = TableWriter::create(&path, format, cols.clone(), Some(2)).unwrap();
        for r in &rows {
            w.write_row(r).unwrap();
        }
        w.finish().unwrap();
        assert!(path.is_file());
    }
    let ply = std::fs::read(d.path().join("cells.ply")).unwrap();
    let text = String::from_utf8_lossy(&ply);
    assert!(text.contains(
        "property float size\nproperty float log_odds\nproperty uchar state\nproperty int depth\n"
    ));
    assert!(
        std::fs::read_to_string(d.path().join("cells_ascii.ply"))
            .unwrap()
            .ends_with("end_header\n0.05 0.1 0.85 2 16\n-1.25 0.2 -0.4 1 -1\n")
    );
    let end = ply.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let body = &ply[end..];
    assert_eq!(body.len(), 2 * (8 + 4 + 4 + 1 + 4));
    assert_eq!(
        std::fs::read_to_string(d.path().join("cells.csv")).unwrap(),
        "x,size,log_odds,state,depth\n0.05,0.1,0.85,2,16\n-1.25,0.2,-0.4,1,-1\n"
    );
    // Text columns: CSV quotes, PLY refuses.
    let tcols = vec![Column::new("state", ColumnType::Text)];
    let path = d.path().join("t.csv");
    let mut w = TableWriter::create(&path, WriteFormat::Csv, tcols.clone(), None).unwrap();
    w.write_row(&[Value::Text("free")]).unwrap();
    w.write_row(&[Value::Text("a,\"b\"")]).unwrap();
    w.finish().unwrap();
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "state\nfree\n\"a,\"\"b\"\"\"\n");
    assert!(
        TableWriter::create(d.path().join("t.ply"), WriteFormat::PlyBinary, tcols, Some(1))
            .is_err()
    );
}

#[test]
fn failed_writes_leave_no_file() {
    let d = tmp();
    let path = d.path().join("short.ply");
    let mut w = rmap_io::PointWriter::create(&path, WriteFormat::PlyBinary, Some(3)).unwrap();
    w.write(&[Point3::new(1.0, 2.0, 3.0)]).unwrap();
    let e = w.finish().unwrap_err();
    assert!(e.to_string().contains("1 rows written, 3 announced"), "{e}");
    assert!(!path.exists());
    assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 0, "temp file left behind");
    // A row of the wrong type is refused, and dropping the writer leaves nothing.
    let mut w = TableWriter::create(
        &path,
        WriteFormat::PlyAscii,
        vec![Column::new("x", ColumnType::F32)],
        Some(1),
    )
    .unwrap();
    assert!(w.write_row(&[Value::F64(1.0)]).is_err());
    drop(w);
    assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 0);
    // PLY without a count is refused before anything is created.
    assert!(
        TableWriter::create(
            &path,
            WriteFormat::PlyBinary,
            vec![Column::new("x", ColumnType::F64)],
            None
        )
        .is_err()
    );
    let mut f = std::fs::File::create(d.path().join("keep")).unwrap();
    f.write_all(b"k").unwrap();
}

#[test]
fn whole_scans_count_every_skipped_point_whatever_the_chunk_size() {
    let Some(dir) = data_dir() else { return };
    // office1 has runs of NaN (invalid depth) longer than these chunks.
    for chunk_size in [100, 1 << 16] {
        let opts = ReadOptions { chunk_size, ..ReadOptions::default() };
        let scans = read_all(dir.join("pcl/office1.pcd"), &opts).unwrap();
        assert_eq!(scans[0].points.len(), 254456, "chunk {chunk_size}");
        assert_eq!(scans[0].skipped, 52744, "chunk {chunk_size}");
    }
}

#[test]
fn laz_written_by_the_las_crate_reads_back() {
    // No LAZ file ships in the data folder: make one from the real simple.las points.
    let Some(dir) = data_dir() else { return };
    let src = read_all(dir.join("las/simple.las"), &ReadOptions::default()).unwrap();
    let points = &src[0].points;
    let d = tmp();
    let path = d.path().join("simple.laz");
    let mut builder = las::Builder::from((1, 2));
    builder.point_format = las::point::Format::new(0).unwrap();
    builder.point_format.is_compressed = true;
    let t = las::Transform { scale: 0.01, offset: 0.0 };
    builder.transforms = las::Vector { x: t, y: t, z: t };
    let mut w = las::Writer::from_path(&path, builder.into_header().unwrap()).unwrap();
    for p in points {
        w.write_point(las::Point { x: p.x, y: p.y, z: p.z, ..Default::default() }).unwrap();
    }
    w.close().unwrap();
    drop(w);
    let s = summarise(&path, 100);
    let d: std::collections::HashMap<_, _> = s.reader.details().into_iter().collect();
    assert_eq!(d["point_format"], "0 (laz)");
    let back = read_all(&path, &ReadOptions::default()).unwrap();
    assert_eq!(back[0].points.len(), 1065);
    for (a, b) in back[0].points.iter().zip(points) {
        assert!((a - b).norm() < 1e-6, "{a} vs {b}");
    }
    // A LAZ cut short is an error, not a short read.
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let e = read_err(&path);
    assert!(e.to_string().contains("simple.laz") && !e.to_string().contains('\n'), "{e}");
}
