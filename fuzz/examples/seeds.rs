//! Write the seed corpora: `cargo run --example seeds` (from fuzz/) fills `corpus/<target>/`
//! with a few small valid inputs per target (and the bad-input fixtures of the format),
//! each behind the option byte the targets expect (see rmap_fuzz::options).

use std::io::Cursor;
use std::path::Path;

const POINTS: [[f32; 3]; 4] =
    [[1.0, 2.0, 3.0], [-4.5, 5.25, 6.0], [7.0, 8.0, -9.0], [0.0, 0.0, 0.0]];

fn ply(binary: bool) -> Vec<u8> {
    let enc = if binary { "binary_little_endian" } else { "ascii" };
    let mut b = format!(
        "ply\nformat {enc} 1.0\ncomment seed\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
    )
    .into_bytes();
    for p in POINTS {
        if binary {
            p.iter().for_each(|v| b.extend(v.to_le_bytes()));
            b.push(200);
        } else {
            b.extend(format!("{} {} {} 200\n", p[0], p[1], p[2]).bytes());
        }
    }
    if binary {
        b.push(3);
        [0i32, 1, 2].iter().for_each(|i| b.extend(i.to_le_bytes()));
    } else {
        b.extend(b"3 0 1 2\n");
    }
    b
}

fn pcd(data: &str, width: usize, height: usize) -> Vec<u8> {
    let mut b = format!(
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1 1\nWIDTH {width}\nHEIGHT {height}\nVIEWPOINT 1 2 3 1 0 0 0\nPOINTS 4\nDATA {data}\n"
    )
    .into_bytes();
    for p in POINTS {
        if data == "ascii" {
            b.extend(format!("{} {} {} 7\n", p[0], p[1], p[2]).bytes());
        } else {
            p.iter().for_each(|v| b.extend(v.to_le_bytes()));
            b.extend(7u32.to_le_bytes());
        }
    }
    b
}

fn las(compressed: bool) -> Vec<u8> {
    let mut header = las::Builder::from((1, 2));
    header.point_format = las::point::Format::new(1).unwrap();
    header.point_format.is_compressed = compressed;
    let t = las::Transform { scale: 0.01, offset: 100.0 };
    header.transforms = las::Vector { x: t, y: t, z: t };
    let mut w = las::Writer::new(Cursor::new(Vec::new()), header.into_header().unwrap()).unwrap();
    for p in POINTS {
        let (x, y, z) = (f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        w.write_point(las::Point { x, y, z, gps_time: Some(1.0), ..Default::default() }).unwrap();
    }
    w.into_inner().unwrap().into_inner()
}

fn kitti() -> Vec<u8> {
    POINTS.iter().flat_map(|p| [p[0], p[1], p[2], 0.5]).flat_map(f32::to_le_bytes).collect()
}

fn graph() -> Vec<u8> {
    let mut b = 2u32.to_le_bytes().to_vec();
    for node in 0..2 {
        b.extend((POINTS.len() as u32).to_le_bytes());
        for p in POINTS {
            b.extend(3i32.to_le_bytes());
            p.iter().for_each(|v| b.extend(f64::from(*v).to_le_bytes()));
        }
        b.extend(3i32.to_le_bytes());
        [node as f64, 0.0, 1.0].iter().for_each(|v| b.extend(v.to_le_bytes()));
        b.extend(4i32.to_le_bytes());
        [1.0f64, 0.0, 0.0, 0.0].iter().for_each(|v| b.extend(v.to_le_bytes()));
        b.extend((node as u32).to_le_bytes());
    }
    b.extend(0u32.to_le_bytes()); // no edges
    b
}

fn text(prefix: &str) -> Vec<u8> {
    let mut s = prefix.to_owned();
    for p in POINTS {
        s.push_str(&format!("{},{}, {}\n", p[0], p[1], p[2]));
    }
    s.into_bytes()
}

fn map_file() -> Vec<u8> {
    use rmap_geom::{Grid, Point3};
    use rmap_map::{InsertOptions, MapParams, OccupancyMap, Structure};
    let grid = Grid::cuboid([0.1, 0.2, 0.3]).unwrap();
    let mut m = OccupancyMap::new(MapParams::new(Structure::Hash, grid)).unwrap();
    let pts: Vec<Point3> = (0..6).map(|i| Point3::new(1.0, i as f64 * 0.1, 0.4)).collect();
    m.insert_scan(&Point3::new(0.0, 0.0, 1.0), &pts, &InsertOptions::default()).unwrap();
    m.to_bytes()
}

fn put(target: &str, name: &str, prefix: &[u8], body: &[u8]) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus").join(target);
    std::fs::create_dir_all(&dir).unwrap();
    let mut b = prefix.to_vec();
    b.extend_from_slice(body);
    std::fs::write(dir.join(name), b).unwrap();
}

fn main() {
    // Option bytes: default chunk (1<<16) lax, and chunk 2 strict.
    let opt = [12u8, 3u8];
    let stream = |target: &str, name: &str, body: Vec<u8>| {
        for (k, o) in opt.iter().enumerate() {
            put(target, &format!("{name}-{k}"), &[*o], &body);
        }
    };
    stream("read_xyz", "csv", text("x,y,z\n"));
    stream("read_xyz", "plain", text("# comment\n"));
    stream("read_ply", "ascii", ply(false));
    stream("read_ply", "binary", ply(true));
    stream("read_pcd", "ascii", pcd("ascii", 4, 1));
    stream("read_pcd", "binary", pcd("binary", 2, 2));
    stream("read_las", "las", las(false));
    stream("read_las", "laz", las(true));
    stream("read_kitti", "bin", kitti());
    stream("read_graph", "graph", graph());
    stream("read_log", "log", text("NODE 0 0 0 0 0 0\n"));
    stream("read_uos", "3d", b"2 x 1\n100 200 300\n-1.5 2e2 7 9\n".to_vec());
    stream("read_riegl", "txt", b"2\n1 2 3 4 5 6 7\n-1 -2 -3 0 0 0 0\n".to_vec());
    // Folder: option byte, layout byte, pose length, pose, scan.
    let pose = b"0 0 0\n0 0 0\n";
    let mut uos = vec![pose.len() as u8];
    uos.extend_from_slice(pose);
    uos.extend_from_slice(b"1 2 3\n4 5 6\n");
    put("read_folder", "uos-pose", &[12, 0], &uos);
    let dat = b"1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n";
    let mut riegl = vec![dat.len() as u8];
    riegl.extend_from_slice(dat);
    riegl.extend_from_slice(b"1\n1 2 3 4 5 6 7\n");
    put("read_folder", "riegl", &[12, 1], &riegl);
    let frames = b"1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1 2\n";
    let mut uos_frames = vec![frames.len() as u8];
    uos_frames.extend_from_slice(frames);
    uos_frames.extend_from_slice(b"1 2 3\n");
    put("read_folder", "uos-frames", &[12, 2], &uos_frames);
    for fix in [0u8, 3] {
        put("map_file", &format!("hash-{fix}"), &[fix], &map_file());
    }
    put(
        "approx_files",
        "rect-csv",
        &[0],
        b"id,min_x,min_y,min_z,max_x,max_y,max_z\n0,0,0,0,1,1,1\n",
    );
    put(
        "approx_files",
        "rect-json",
        &[1],
        br#"{"rectangles": [{"bounds": {"min": [0, 0, 0], "max": [1, 1, 1]}}]}"#,
    );
    put("approx_files", "poly-csv", &[2], b"polygon,x,y,z\n0,0,0,0\n0,1,0,0\n0,1,1,0\n");
    put(
        "approx_files",
        "poly-json",
        &[3],
        br#"{"polygons": [{"vertices": [[0,0,0],[1,0,0],[1,1,0]]}]}"#,
    );
    for s in ["0..2", "1..=3", "5", "1, 2,3.5", "1e3,-2,0"] {
        put("cli_values", s, b"", s.as_bytes());
    }
    // The bad-input corpus, as seeds of the matching reader.
    let bad = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/bad");
    for entry in std::fs::read_dir(bad).unwrap() {
        let path = entry.unwrap().path();
        let target = match path.extension().and_then(|e| e.to_str()) {
            Some("xyz") => "read_xyz",
            Some("ply") => "read_ply",
            Some("pcd") => "read_pcd",
            Some("las" | "laz") => "read_las",
            Some("bin") => "read_kitti",
            Some("graph") => "read_graph",
            Some("rmap") => "map_file",
            _ => continue,
        };
        let name = format!("bad-{}", path.file_name().unwrap().to_string_lossy());
        put(target, &name, &[12], &std::fs::read(&path).unwrap());
    }
    println!("seeds written under {}/corpus", env!("CARGO_MANIFEST_DIR"));
}
