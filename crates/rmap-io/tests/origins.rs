//! Inputs that used to read silently wrong: raw `.bin` layouts other than KITTI's, LAS in
//! feet, sensor origins (known or not), folders of single-scan files.

use std::io::Cursor;
use std::path::Path;

use rmap_geom::Point3;
use rmap_io::{BinLayout, Chunk, Format, ReadOptions, Reader, read_all};
use rmap_testdata::data_dir;

fn tmp() -> tempfile::TempDir {
    tempfile::Builder::new().prefix("rmap-io-origins-").tempdir().unwrap()
}

/// Read everything, returning the points and the warnings.
fn read(path: &Path, opts: &ReadOptions) -> rmap_io::Result<(Vec<Point3>, Vec<String>)> {
    let mut r = Reader::from_path(path, opts)?;
    let mut chunk = Chunk::default();
    let mut points = Vec::new();
    while r.read_chunk(&mut chunk)? {
        points.extend_from_slice(&chunk.points);
    }
    Ok((points, r.take_warnings()))
}

/// `n` records of a smooth sweep (a scanner's points change little from one record to
/// the next), with `extra` further float32 fields each: nuScenes-like intensity and ring
/// for 2, colours for 3.
fn sweep(n: usize, extra: usize) -> (Vec<u8>, Vec<Point3>) {
    let mut bytes = Vec::new();
    let mut points = Vec::new();
    for i in 0..n {
        let a = i as f32 * 0.01;
        let (x, y, z) = if extra == 3 {
            (2.0 + a.cos(), 3.0 + a.sin(), 1.0 + 0.5 * (a * 0.3).sin())
        } else {
            (15.0 * a.cos(), 15.0 * a.sin(), -1.5 + 0.2 * (a * 0.7).sin())
        };
        points.push(Point3::new(x as f64, y as f64, z as f64));
        let fields: Vec<f32> = match extra {
            2 => vec![((i / 7) % 200) as f32, ((i / 50) % 32) as f32],
            3 => vec![
                (128.0 + 100.0 * (a * 0.5).sin()).round(),
                (128.0 + 100.0 * (a * 0.4).cos()).round(),
                (90.0 + 60.0 * (a * 0.2).sin()).round(),
            ],
            _ => vec![0.0; extra],
        };
        for v in [x, y, z].into_iter().chain(fields) {
            bytes.extend(v.to_le_bytes());
        }
    }
    (bytes, points)
}

#[test]
fn a_five_float_bin_guessed_as_kitti_is_an_error_naming_the_layout() {
    let d = tmp();
    // 4096 records of 20 bytes: also a whole number of 16-byte KITTI records.
    let (bytes, points) = sweep(4096, 2);
    assert_eq!(bytes.len() % 16, 0);
    let path = d.path().join("sweep.bin");
    std::fs::write(&path, &bytes).unwrap();
    let e = read(&path, &ReadOptions::default()).unwrap_err().to_string();
    assert!(e.contains("sweep.bin") && e.contains("f32x5") && e.contains("--bin-layout"), "{e}");
    assert!(!e.contains('\n'), "{e}");
    // Told the layout, it reads the true points, with no warning.
    let opts = ReadOptions { bin_layout: Some(BinLayout::NUSCENES), ..ReadOptions::default() };
    let (got, warnings) = read(&path, &opts).unwrap();
    assert_eq!(got, points);
    assert!(warnings.is_empty(), "{warnings:?}");
    // nuScenes' `*.pcd.bin` is recognised by its name.
    let named = d.path().join("n008__LIDAR_TOP__1533151603547590.pcd.bin");
    std::fs::write(&named, &bytes).unwrap();
    let (got, warnings) = read(&named, &ReadOptions::default()).unwrap();
    assert_eq!(got, points);
    assert!(warnings.is_empty(), "{warnings:?}");
}

#[test]
fn a_six_float_xyzrgb_bin_guessed_as_kitti_is_an_error_naming_the_layout() {
    let d = tmp();
    let (bytes, points) = sweep(4096, 3);
    assert_eq!(bytes.len() % 16, 0);
    let path = d.path().join("scene0000_00.bin");
    std::fs::write(&path, &bytes).unwrap();
    let e = read(&path, &ReadOptions::default()).unwrap_err().to_string();
    assert!(e.contains("scene0000_00.bin") && e.contains("f32x6"), "{e}");
    let opts = ReadOptions { bin_layout: Some(BinLayout::XYZRGB), ..ReadOptions::default() };
    assert_eq!(read(&path, &opts).unwrap().0, points);
    // A scene reconstruction, not a sweep: no sensor origin.
    assert!(!Reader::from_path(&path, &opts).unwrap().scans()[0].origin_known);
    // The same through a field list, and x, y, z elsewhere in the record.
    let fields = BinLayout::parse_fields("x,y,z,r,g,b").unwrap();
    assert_eq!(fields, BinLayout::XYZRGB);
    let swapped = BinLayout::parse_fields("_,_,_,z,y,x").unwrap();
    let (got, _) =
        read(&path, &ReadOptions { bin_layout: Some(swapped), ..ReadOptions::default() }).unwrap();
    assert_eq!(got.len(), points.len());
    assert!(BinLayout::parse_fields("x,y,_").is_err());
    assert!(BinLayout::parse_fields("x,y,z,x").is_err());
    assert!(BinLayout::parse_layout("f32x2").is_err());
    assert_eq!(BinLayout::parse_layout("f32x5").unwrap(), BinLayout::NUSCENES);
}

#[test]
fn a_size_that_fits_only_another_layout_says_so() {
    let d = tmp();
    // 4097 records of 24 bytes is not a multiple of 16.
    let (bytes, _) = sweep(4097, 3);
    assert_ne!(bytes.len() % 16, 0);
    let path = d.path().join("odd.bin");
    std::fs::write(&path, &bytes).unwrap();
    let e = read(&path, &ReadOptions::default()).unwrap_err().to_string();
    assert!(e.contains("f32x6") && e.contains("16-byte"), "{e}");
}

#[test]
fn real_kitti_frames_read_as_kitti_without_a_warning() {
    let Some(dir) = data_dir() else { return };
    for n in 0..3 {
        let path = dir.join(format!("lidar/kitti_velodyne_00000{n}.bin"));
        let (points, warnings) = read(&path, &ReadOptions::default()).unwrap();
        assert!(warnings.is_empty(), "{}: {warnings:?}", path.display());
        let len = std::fs::metadata(&path).unwrap().len();
        assert_eq!(points.len() as u64, len / 16);
        let r = Reader::from_path(&path, &ReadOptions::default()).unwrap();
        assert!(r.scans()[0].origin_known, "a KITTI frame is in the sensor's frame");
    }
}

#[test]
fn a_bin_stream_cannot_be_checked_and_says_so() {
    let (bytes, _) = sweep(64, 1);
    let mut r =
        Reader::new(Cursor::new(bytes), "<stdin>", Format::Kitti, &ReadOptions::default()).unwrap();
    let mut c = Chunk::default();
    while r.read_chunk(&mut c).unwrap() {}
    let w = r.take_warnings();
    assert!(w.len() == 1 && w[0].contains("not checked") && w[0].contains("--bin-layout"), "{w:?}");
}

#[test]
fn las_in_feet_is_converted_to_metres_unless_kept() {
    let Some(dir) = data_dir() else { return };
    let path = dir.join("las/autzen_trim.las");
    let keep = ReadOptions { keep_units: true, ..ReadOptions::default() };
    let (feet, kept_warnings) = read(&path, &keep).unwrap();
    let (metres, warnings) = read(&path, &ReadOptions::default()).unwrap();
    assert!(kept_warnings.is_empty(), "{kept_warnings:?}");
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(warnings[0].contains("foot") && warnings[0].contains("converted to metres"));
    assert_eq!(feet.len(), metres.len());
    for (f, m) in feet.iter().zip(&metres) {
        assert!((f * 0.3048 - m).norm() < 1e-9 * f.coords.norm(), "{f} ft vs {m} m");
    }
    let r = Reader::from_path(&path, &ReadOptions::default()).unwrap();
    let d: std::collections::HashMap<_, _> = r.details().into_iter().collect();
    assert!(d["coordinates"].starts_with('m'), "{}", d["coordinates"]);
    assert!(!r.scans()[0].origin_known);
    // No unit named: metres, with a note.
    let (_, warnings) = read(&dir.join("las/simple.las"), &ReadOptions::default()).unwrap();
    assert!(warnings.len() == 1 && warnings[0].contains("taken as metres"), "{warnings:?}");
}

#[test]
fn las_header_declaring_fewer_points_than_held_warns_or_fails_under_strict() {
    let Some(dir) = data_dir() else { return };
    let mut bytes = std::fs::read(dir.join("las/simple.las")).unwrap();
    let held = u32::from_le_bytes(bytes[107..111].try_into().unwrap());
    let declared = held - 65;
    bytes[107..111].copy_from_slice(&declared.to_le_bytes());
    let d = tmp();
    let path = d.path().join("under.las");
    std::fs::write(&path, &bytes).unwrap();
    let (points, warnings) = read(&path, &ReadOptions::default()).unwrap();
    assert_eq!(points.len() as u32, declared);
    let w = warnings.iter().find(|w| w.contains("declares")).expect("a count warning");
    assert!(w.contains(&declared.to_string()) && w.contains(&held.to_string()), "{w}");
    let strict = ReadOptions { strict: true, ..ReadOptions::default() };
    let e = read(&path, &strict).unwrap_err().to_string();
    assert!(e.contains("under.las") && e.contains(&held.to_string()), "{e}");
}

#[test]
fn las_from_a_stream_reads_like_the_file() {
    let Some(dir) = data_dir() else { return };
    let path = dir.join("las/simple.las");
    let bytes = std::fs::read(&path).unwrap();
    let (file_points, _) = read(&path, &ReadOptions::default()).unwrap();
    let r =
        Reader::new(Cursor::new(bytes), "<stdin>", Format::Las, &ReadOptions::default()).unwrap();
    let scans: Vec<_> = r.scans_iter().collect::<rmap_io::Result<_>>().unwrap();
    assert_eq!(scans[0].points, file_points);
}

#[test]
fn ply_sensor_origin_comment_is_the_scan_origin() {
    let d = tmp();
    let body = "element vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n";
    let with = d.path().join("with.ply");
    std::fs::write(&with, format!("ply\nformat ascii 1.0\ncomment sensor_origin 4.5 -1 2\n{body}"))
        .unwrap();
    let s = &read_all(&with, &ReadOptions::default()).unwrap()[0];
    assert!(s.info.origin_known);
    assert_eq!(s.info.origin, Point3::new(4.5, -1.0, 2.0));
    assert_eq!(s.points, vec![Point3::new(1.0, 2.0, 3.0)], "points stay as stored");
    let without = d.path().join("without.ply");
    std::fs::write(&without, format!("ply\nformat ascii 1.0\ncomment made by hand\n{body}"))
        .unwrap();
    let s = &read_all(&without, &ReadOptions::default()).unwrap()[0];
    assert!(!s.info.origin_known);
    let bad = d.path().join("bad.ply");
    std::fs::write(&bad, format!("ply\nformat ascii 1.0\ncomment sensor_origin 1 nan\n{body}"))
        .unwrap();
    let e = read_all(&bad, &ReadOptions::default()).unwrap_err().to_string();
    assert!(e.contains("bad.ply") && e.contains("line 3"), "{e}");
}

#[test]
fn pcd_viewpoint_is_the_origin_and_points_stay_in_the_world_frame() {
    let d = tmp();
    let pcd = |vp: &str| {
        format!(
            "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\nVIEWPOINT {vp}\nPOINTS 1\nDATA ascii\n5 6 7\n"
        )
    };
    let posed = d.path().join("posed.pcd");
    std::fs::write(&posed, pcd("1 2 3 0.7071068 0 0 0.7071068")).unwrap();
    let s = &read_all(&posed, &ReadOptions::default()).unwrap()[0];
    assert!(s.info.origin_known);
    assert_eq!(s.info.origin, Point3::new(1.0, 2.0, 3.0));
    assert_eq!(s.points, vec![Point3::new(5.0, 6.0, 7.0)]);
    let plain = d.path().join("plain.pcd");
    std::fs::write(&plain, pcd("0 0 0 1 0 0 0")).unwrap();
    assert!(!read_all(&plain, &ReadOptions::default()).unwrap()[0].info.origin_known);
}

#[test]
fn a_folder_of_pcd_files_is_one_scan_each_in_natural_order() {
    let d = tmp();
    for (name, x) in [("scan10.pcd", 10), ("scan2.pcd", 2), ("scan1.pcd", 1)] {
        let text = format!(
            "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\nVIEWPOINT {x} 0 0 1 0 0 0\nPOINTS 1\nDATA ascii\n{x} 1 1\n"
        );
        std::fs::write(d.path().join(name), text).unwrap();
    }
    assert_eq!(Format::from_path(d.path()).unwrap(), Format::Pcd);
    let scans = read_all(d.path(), &ReadOptions::default()).unwrap();
    let names: Vec<&str> = scans.iter().map(|s| s.info.name.as_str()).collect();
    assert_eq!(names, ["scan1.pcd", "scan2.pcd", "scan10.pcd"]);
    for (i, s) in scans.iter().enumerate() {
        assert_eq!(s.info.index, i);
        assert!(s.info.origin_known);
        assert_eq!(s.info.origin.x, s.points[0].x, "{}", s.info.name);
    }
    let some = ReadOptions { scans: Some(2..11), ..ReadOptions::default() };
    assert_eq!(read_all(d.path(), &some).unwrap().len(), 2);
    // A folder mixing formats is ambiguous.
    std::fs::write(d.path().join("other.ply"), "ply\n").unwrap();
    let e = Format::from_path(d.path()).unwrap_err().to_string();
    assert!(e.contains("mixes"), "{e}");
}

#[test]
fn text_input_has_no_known_origin() {
    let r =
        Reader::new(Cursor::new("1 2 3\n"), "t.xyz", Format::Xyz, &ReadOptions::default()).unwrap();
    assert!(!r.scans()[0].origin_known);
}

#[test]
fn las_strict_names_the_record_of_a_non_finite_point() {
    let Some(dir) = data_dir() else { return };
    let mut bytes = std::fs::read(dir.join("las/simple.las")).unwrap();
    // A NaN x scale (header byte 131) makes every x non-finite.
    bytes[131..139].copy_from_slice(&f64::NAN.to_le_bytes());
    let start = u32::from_le_bytes(bytes[96..100].try_into().unwrap());
    let d = tmp();
    let path = d.path().join("nan.las");
    std::fs::write(&path, &bytes).unwrap();
    let (points, _) = read(&path, &ReadOptions::default()).unwrap();
    assert!(points.is_empty());
    let strict = ReadOptions { strict: true, chunk_size: 7, ..ReadOptions::default() };
    let e = read(&path, &strict).unwrap_err().to_string();
    assert!(e.contains("point record 0") && e.contains(&format!("byte {start}")), "{e}");
}
