//! Property tests for the PLY, PCD and LAS readers and the writers: random truncation
//! and random header or body mutations never panic (they read or give an error naming
//! the input), and any finite points survive a write / read round trip bit for bit.

use std::io::Cursor;

use proptest::prelude::*;
use rmap_geom::Point3;
use rmap_io::{Format, ReadOptions, Reader, WriteFormat, write_points};

/// Read bytes as `format` to the end; `Ok(points)` or the error text.
fn read(bytes: Vec<u8>, format: Format) -> Result<Vec<Point3>, String> {
    let opts = ReadOptions { chunk_size: 5, ..ReadOptions::default() };
    let reader =
        Reader::new(Cursor::new(bytes), "input", format, &opts).map_err(|e| e.to_string())?;
    let mut points = Vec::new();
    for scan in reader.scans_iter() {
        points.extend(scan.map_err(|e| e.to_string())?.points);
    }
    Ok(points)
}

fn check_error(r: &Result<Vec<Point3>, String>) {
    if let Err(e) = r {
        assert!(e.starts_with("input"), "error does not name the input: {e}");
        assert!(!e.contains('\n'), "error is not one line: {e:?}");
    }
}

fn ply_binary(points: &[[f32; 3]], big: bool) -> Vec<u8> {
    let enc = if big { "binary_big_endian" } else { "binary_little_endian" };
    let mut b = format!(
        "ply\nformat {enc} 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n",
        points.len()
    )
    .into_bytes();
    for p in points {
        for v in p {
            b.extend_from_slice(&if big { v.to_be_bytes() } else { v.to_le_bytes() });
        }
    }
    b.push(3);
    for i in [0i32, 1, 2] {
        b.extend_from_slice(&if big { i.to_be_bytes() } else { i.to_le_bytes() });
    }
    b
}

fn ply_ascii(points: &[[f32; 3]]) -> Vec<u8> {
    let mut s = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
        points.len()
    );
    for p in points {
        s.push_str(&format!("{} {} {}\n", p[0], p[1], p[2]));
    }
    s.into_bytes()
}

fn pcd(points: &[[f32; 3]], data: &str) -> Vec<u8> {
    let n = points.len();
    let mut b = format!(
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n"
    )
    .into_bytes();
    match data {
        "ascii" => {
            for p in points {
                b.extend_from_slice(format!("{} {} {}\n", p[0], p[1], p[2]).as_bytes());
            }
        }
        _ => {
            for p in points {
                for v in p {
                    b.extend_from_slice(&v.to_le_bytes());
                }
            }
        }
    }
    b
}

/// A binary_compressed PCD written by pcd-rs (an independent writer).
fn pcd_compressed(points: &[[f32; 3]]) -> Vec<u8> {
    let schema = pcd_rs::Schema {
        fields: ["x", "y", "z"]
            .map(|name| pcd_rs::FieldDef {
                name: name.to_owned(),
                kind: pcd_rs::ValueKind::F32,
                count: 1,
            })
            .to_vec(),
    };
    let init = pcd_rs::WriterInit {
        width: points.len() as u64,
        height: 1,
        viewpoint: Default::default(),
        data_kind: pcd_rs::DataKind::BinaryCompressed,
        schema: Some(schema),
        version: None,
    };
    let mut out = Cursor::new(Vec::new());
    {
        let mut w: pcd_rs::DynWriter<_> = init.build_from_writer(&mut out).unwrap();
        for p in points {
            let f = |v: f32| pcd_rs::Field::F32(vec![v]);
            w.push(&pcd_rs::DynRecord(vec![f(p[0]), f(p[1]), f(p[2])])).unwrap();
        }
        w.finish().unwrap();
    }
    out.into_inner()
}

/// A LAS 1.2 file written by the las crate.
fn las_file(points: &[[f32; 3]]) -> Vec<u8> {
    let mut header = las::Builder::from((1, 2));
    header.point_format = las::point::Format::new(0).unwrap();
    header.transforms = las::Vector {
        x: las::Transform { scale: 0.001, offset: 0.0 },
        y: las::Transform { scale: 0.001, offset: 0.0 },
        z: las::Transform { scale: 0.001, offset: 0.0 },
    };
    let mut w = las::Writer::new(Cursor::new(Vec::new()), header.into_header().unwrap()).unwrap();
    for p in points {
        let point =
            las::Point { x: p[0] as f64, y: p[1] as f64, z: p[2] as f64, ..Default::default() };
        w.write_point(point).unwrap();
    }
    w.into_inner().unwrap().into_inner()
}

fn to_points(p: &[[f32; 3]]) -> Vec<Point3> {
    p.iter().map(|v| Point3::new(v[0] as f64, v[1] as f64, v[2] as f64)).collect()
}

fn coords() -> impl Strategy<Value = Vec<[f32; 3]>> {
    prop::collection::vec(prop::array::uniform3(-1000.0f32..1000.0), 1..40)
}

/// Every way of building a valid file of one of our formats.
fn files(points: &[[f32; 3]]) -> Vec<(Vec<u8>, Format, &'static str)> {
    vec![
        (ply_binary(points, false), Format::Ply, "ply le"),
        (ply_binary(points, true), Format::Ply, "ply be"),
        (ply_ascii(points), Format::Ply, "ply ascii"),
        (pcd(points, "ascii"), Format::Pcd, "pcd ascii"),
        (pcd(points, "binary"), Format::Pcd, "pcd binary"),
        (pcd_compressed(points), Format::Pcd, "pcd compressed"),
        (las_file(points), Format::Las, "las"),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn valid_files_read_exactly(points in coords()) {
        for (bytes, format, what) in files(&points) {
            let got = read(bytes, format).unwrap_or_else(|e| panic!("{what}: {e}"));
            if what == "las" {
                // LAS stores millimetre integers: equal to within the scale.
                prop_assert_eq!(got.len(), points.len());
                for (a, b) in got.iter().zip(to_points(&points)) {
                    prop_assert!((a - b).norm() < 1e-3, "{what}: {a} vs {b}");
                }
            } else if what.contains("ascii") {
                // Text holds the f32's shortest decimal, which reads back as that f64.
                let text: Vec<Point3> = points
                    .iter()
                    .map(|p| p.map(|v| v.to_string().parse::<f64>().unwrap()))
                    .map(|p| Point3::new(p[0], p[1], p[2]))
                    .collect();
                prop_assert_eq!(got, text, "{}", what);
            } else {
                prop_assert_eq!(got, to_points(&points), "{}", what);
            }
        }
    }

    #[test]
    fn truncation_never_panics_and_binary_cuts_are_errors(points in coords(), cut in 0.0f64..1.0) {
        for (bytes, format, what) in files(&points) {
            let keep = ((bytes.len() as f64) * cut) as usize;
            let r = read(bytes[..keep].to_vec(), format);
            check_error(&r);
            // A binary body cut short cannot be mistaken for a whole file.
            if !what.contains("ascii") {
                prop_assert!(r.is_err(), "{what} cut to {keep} of {} bytes read fine", bytes.len());
            }
        }
    }

    #[test]
    fn mutated_bytes_never_panic(points in coords(), at in 0.0f64..1.0, byte in any::<u8>(), header_only in any::<bool>()) {
        for (mut bytes, format, _) in files(&points) {
            let span = if header_only { bytes.len().min(200) } else { bytes.len() };
            let i = ((span as f64) * at) as usize % bytes.len();
            bytes[i] = byte;
            check_error(&read(bytes, format));
        }
    }

    #[test]
    fn lying_counts_never_panic(points in coords(), count in any::<u32>()) {
        let n = points.len();
        for (bytes, format, what) in files(&points).into_iter().filter(|f| f.1 != Format::Las) {
            let text = String::from_utf8_lossy(&bytes).into_owned();
            let lied = text
                .replacen(&format!("element vertex {n}\n"), &format!("element vertex {count}\n"), 1)
                .replacen(&format!("POINTS {n}\n"), &format!("POINTS {count}\n"), 1);
            let changed = lied != text;
            let r = read(lied.into_bytes(), format);
            check_error(&r);
            // The binary PLYs end in a 13-byte face element, which can pass for one more
            // vertex record: two more than the body holds cannot.
            if changed && count as usize > n + 2 {
                prop_assert!(r.is_err(), "{what}: a count of {count} for {n} points read fine");
            }
        }
    }

    #[test]
    fn writers_round_trip_any_finite_points(raw in prop::collection::vec(prop::array::uniform3(any::<f64>()), 0..30)) {
        let points: Vec<Point3> = raw
            .iter()
            .filter(|p| p.iter().all(|v| v.is_finite()))
            .map(|p| Point3::new(p[0], p[1], p[2]))
            .collect();
        let dir = tempfile::tempdir().unwrap();
        for (name, format) in [("a.csv", WriteFormat::Csv), ("a.xyz", WriteFormat::Xyz), ("a.ply", WriteFormat::PlyBinary), ("b.ply", WriteFormat::PlyAscii)] {
            let path = dir.path().join(name);
            write_points(&path, format, &points).unwrap();
            let bytes = std::fs::read(&path).unwrap();
            let read_format = if name.ends_with(".ply") { Format::Ply } else { Format::Xyz };
            match read(bytes, read_format) {
                Ok(back) => prop_assert_eq!(back, points.clone(), "{}", name),
                // The text reader rejects a file with no points at all.
                Err(e) => prop_assert!(points.is_empty() && read_format == Format::Xyz, "{name}: {e}"),
            }
        }
    }
}
