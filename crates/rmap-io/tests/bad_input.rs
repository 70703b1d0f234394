//! Inputs that used to hang, read silently wrong, or cost unbounded memory (issue 9):
//! only non-finite points, headers that declare fewer records than the file holds,
//! header-or-not first lines, lines without end, graphs on stdin and with many nodes,
//! and the messages of missing files, symlink loops and look-alike formats.

use std::io::{BufReader, Cursor, Read};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use rmap_geom::Point3;
use rmap_io::{Chunk, Error, Format, ReadOptions, Reader};

/// Run `f` on another thread; panic if it has not returned within `secs`.
fn within<T: Send + 'static>(secs: u64, what: &str, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    match rx.recv_timeout(Duration::from_secs(secs)) {
        Ok(v) => v,
        Err(_) => panic!("{what}: did not return within {secs} s (hangs)"),
    }
}

/// What reading a whole input gave: finite points, skipped, warnings, the no-points reason.
#[derive(Debug)]
struct Outcome {
    points: u64,
    skipped: u64,
    warnings: Vec<String>,
    reason: Option<String>,
}

fn read_path(path: &Path, opts: &ReadOptions) -> Result<Outcome, Error> {
    let mut r = Reader::from_path(path, opts)?;
    drain(&mut r)
}

fn drain(r: &mut Reader) -> Result<Outcome, Error> {
    let mut c = Chunk::default();
    while r.read_chunk(&mut c)? {}
    Ok(Outcome {
        points: r.points_read(),
        skipped: r.skipped(),
        warnings: r.take_warnings(),
        reason: r.no_points_reason(),
    })
}

fn read_bytes(
    bytes: Vec<u8>,
    name: &str,
    format: Format,
    opts: &ReadOptions,
) -> Result<Outcome, Error> {
    let mut r = Reader::new(Cursor::new(bytes), name, format, opts)?;
    drain(&mut r)
}

fn strict() -> ReadOptions {
    ReadOptions { strict: true, ..ReadOptions::default() }
}

fn write(dir: &Path, name: &str, bytes: impl AsRef<[u8]>) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn f32s(vals: &[f32]) -> Vec<u8> {
    vals.iter().flat_map(|v| v.to_le_bytes()).collect()
}

const PCD_HEAD: &str = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n";

fn pcd_header(width: u64, height: u64, points: u64, data: &str) -> String {
    format!(
        "{PCD_HEAD}WIDTH {width}\nHEIGHT {height}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {points}\nDATA {data}\n"
    )
}

/// A binary_compressed PCD of `points` (columns x…, y…, z…), LZF with literal runs only.
fn pcd_compressed(points: &[[f32; 3]]) -> Vec<u8> {
    let n = points.len() as u64;
    let mut cols = Vec::new();
    for k in 0..3 {
        for p in points {
            cols.extend(p[k].to_le_bytes());
        }
    }
    let mut lzf = Vec::new();
    for run in cols.chunks(32) {
        lzf.push((run.len() - 1) as u8);
        lzf.extend_from_slice(run);
    }
    let mut b = pcd_header(n, 1, n, "binary_compressed").into_bytes();
    b.extend((lzf.len() as u32).to_le_bytes());
    b.extend((cols.len() as u32).to_le_bytes());
    b.extend(lzf);
    b
}

fn binary_ply(declared: usize, points: &[[f32; 3]]) -> Vec<u8> {
    let mut b = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex {declared}\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    )
    .into_bytes();
    points.iter().for_each(|p| b.extend(f32s(p)));
    b
}

fn ascii_ply(declared: usize, lines: &str) -> String {
    format!(
        "ply\nformat ascii 1.0\nelement vertex {declared}\nproperty float x\nproperty float y\nproperty float z\nend_header\n{lines}"
    )
}

/// One graph node: points, translation, quaternion (w, x, y, z).
type GraphNode = (Vec<[f64; 3]>, [f64; 3], [f64; 4]);

/// A `.graph` in OctoMap's layout (ScanGraph::writeBinary), with `node_count` declared.
fn graph_bytes(node_count: u32, nodes: &[GraphNode]) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend(node_count.to_le_bytes());
    for (id, (pts, t, q)) in nodes.iter().enumerate() {
        b.extend((pts.len() as u32).to_le_bytes());
        for p in pts {
            b.extend(3i32.to_le_bytes());
            p.iter().for_each(|v| b.extend(v.to_le_bytes()));
        }
        b.extend(3i32.to_le_bytes());
        t.iter().for_each(|v| b.extend(v.to_le_bytes()));
        b.extend(4i32.to_le_bytes());
        q.iter().for_each(|v| b.extend(v.to_le_bytes()));
        b.extend((id as u32).to_le_bytes());
    }
    b.extend(0u32.to_le_bytes());
    b
}

const IDENTITY_Q: [f64; 4] = [1.0, 0.0, 0.0, 0.0];

// ---------------------------------------------------------------------------------------
// 1 + 2: inputs of only non-finite points terminate, and say they gave no point.

/// Every reader, on an input whose only points are non-finite: it returns, with no
/// points, the right skipped count and a reason naming the input. (The text readers
/// looped forever: the skipped count carried from one call looked like progress.)
#[test]
fn only_non_finite_points_terminate_in_every_reader() {
    let d = tempfile::tempdir().unwrap();
    let dir = d.path();
    let nan = f32::NAN;
    let inf = f32::INFINITY;
    let mut inputs: Vec<(PathBuf, u64)> = vec![
        (write(dir, "nan.xyz", "nan nan nan\ninf 0 0\n\n1 -inf 2\n"), 3),
        (write(dir, "nan.ply", ascii_ply(2, "nan 0 0\n0 inf 0\n")), 2),
        (write(dir, "nanb.ply", binary_ply(2, &[[nan, 0.0, 0.0], [0.0, 0.0, inf]])), 2),
        (write(dir, "nan.pcd", pcd_header(2, 1, 2, "ascii") + "nan nan nan\nnan 0 0\n"), 2),
        (
            {
                let mut b = pcd_header(2, 1, 2, "binary").into_bytes();
                b.extend(f32s(&[nan, 0.0, 0.0, 0.0, inf, 0.0]));
                write(dir, "nanb.pcd", b)
            },
            2,
        ),
        (write(dir, "nanc.pcd", pcd_compressed(&[[nan, 0.0, 0.0], [0.0, 0.0, inf], [nan; 3]])), 3),
        (write(dir, "nan.bin", f32s(&[nan, 0.0, 0.0, 1.0, 0.0, inf, 0.0, 1.0])), 2),
        (
            write(
                dir,
                "nan.graph",
                graph_bytes(1, &[(vec![[f64::NAN, 0.0, 0.0]; 3], [0.0; 3], IDENTITY_Q)]),
            ),
            3,
        ),
        (
            write(
                dir,
                "nan.log",
                "NODE 0 0 0 0 0 0\nnan nan nan\nNODE 1 0 0 0 0 0\ninf 1 1\n1 1 nan\n",
            ),
            3,
        ),
    ];
    let uos = dir.join("uos");
    std::fs::create_dir(&uos).unwrap();
    write(&uos, "scan000.3d", "nan nan nan\n");
    write(&uos, "scan000.pose", "0 0 0\n0 0 0\n");
    write(&uos, "scan001.3d", "inf 0 0\nnan 1 1\n");
    write(&uos, "scan001.pose", "0 0 0\n0 0 0\n");
    inputs.push((uos, 3));
    let riegl = dir.join("riegl");
    std::fs::create_dir(&riegl).unwrap();
    write(&riegl, "scan000.txt", "2\nnan 0 0 1 0 0 0.5\n0 inf 0 1 0 0 0.5\n");
    write(&riegl, "scan000.dat", "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n");
    inputs.push((riegl, 2));
    inputs.push((las_with_nan_offset(dir), 2));
    for (path, skipped) in inputs {
        for chunk_size in [1, 2, 1 << 16] {
            let opts = ReadOptions { chunk_size, ..ReadOptions::default() };
            let what = format!("{} (chunk {chunk_size})", path.display());
            let p = path.clone();
            let got = within(60, &what, move || read_path(&p, &opts));
            let got = got.unwrap_or_else(|e| panic!("{what}: {e}"));
            assert_eq!((got.points, got.skipped), (0, skipped), "{what}");
            let reason = got.reason.unwrap_or_else(|| panic!("{what}: no reason"));
            let want =
                format!("{}: no finite points ({skipped} non-finite dropped)", path.display());
            assert_eq!(reason, want, "{what}");
        }
    }
}

/// A LAS file (written by the `las` crate) whose x offset is then patched to NaN, so
/// every coordinate `raw × scale + offset` is NaN.
fn las_with_nan_offset(dir: &Path) -> PathBuf {
    let path = dir.join("nan.las");
    let mut builder = las::Builder::from((1, 2));
    builder.point_format = las::point::Format::new(0).unwrap();
    let header = builder.into_header().unwrap();
    let mut w = las::Writer::from_path(&path, header).unwrap();
    for x in [1.0, 2.0] {
        w.write_point(las::Point { x, y: 0.0, z: 0.0, ..Default::default() }).unwrap();
    }
    w.close().unwrap();
    drop(w);
    let mut bytes = std::fs::read(&path).unwrap();
    // LAS 1.2 header: x, y, z scale factors at byte 131, offsets at 155.
    bytes[155..163].copy_from_slice(&f64::NAN.to_le_bytes());
    std::fs::write(&path, bytes).unwrap();
    path
}

/// `--scan-range` that selects nothing says so, with the count the input has; finite points
/// give no reason.
#[test]
fn a_scan_range_that_selects_nothing_is_named() {
    let d = tempfile::tempdir().unwrap();
    let g = write(
        d.path(),
        "one.graph",
        graph_bytes(1, &[(vec![[1.0, 2.0, 3.0]], [0.0; 3], IDENTITY_Q)]),
    );
    let opts = ReadOptions { scans: Some(5..6), ..ReadOptions::default() };
    let got = read_path(&g, &opts).unwrap();
    assert_eq!(got.points, 0);
    let want = format!("--scan-range 5..6 selects no scan of {} (it has 1)", g.display());
    assert_eq!(got.reason.as_deref(), Some(want.as_str()));
    let log = write(d.path(), "two.log", "NODE 0 0 0 0 0 0\n1 2 3\nNODE 0 0 0 0 0 0\n4 5 6\n");
    let got = read_path(&log, &opts).unwrap();
    let want = format!("--scan-range 5..6 selects no scan of {} (it has 2)", log.display());
    assert_eq!(got.reason.as_deref(), Some(want.as_str()));
    // A one-scan input is scan 0: a range without 0 selects nothing, one with it all.
    let xyz = write(d.path(), "a.xyz", "1 2 3\n");
    let got = read_path(&xyz, &opts).unwrap();
    let want = format!("--scan-range 5..6 selects no scan of {} (it has 1)", xyz.display());
    assert_eq!((got.points, got.reason.as_deref()), (0, Some(want.as_str())));
    let got = read_path(&xyz, &ReadOptions { scans: Some(0..3), ..ReadOptions::default() });
    let got = got.unwrap();
    assert_eq!((got.points, got.reason), (1, None));
    let got = read_path(&g, &ReadOptions::default()).unwrap();
    assert_eq!((got.points, got.reason), (1, None));
}

// ---------------------------------------------------------------------------------------
// 3: headers that declare fewer records than the file holds.

/// Warned with both counts; an error under strict, at the first undeclared record.
fn assert_under_declared(bytes: Vec<u8>, name: &str, format: Format, words: &[&str], at: &str) {
    let got = read_bytes(bytes.clone(), name, format, &ReadOptions::default())
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    assert_eq!(got.warnings.len(), 1, "{name}: {:?}", got.warnings);
    let w = &got.warnings[0];
    assert!(w.starts_with(&format!("{name}: {at}: ")), "{w}");
    for word in words {
        assert!(w.contains(word), "{name}: warning {w:?} lacks {word:?}");
    }
    let e = read_bytes(bytes, name, format, &strict()).unwrap_err().to_string();
    assert!(e.starts_with(&format!("{name}: {at}: ")) && e.contains("--strict"), "{e}");
    for word in words {
        assert!(e.contains(word), "{name}: error {e:?} lacks {word:?}");
    }
}

#[test]
fn ply_with_more_records_than_declared_is_warned_or_strict_error() {
    let pts = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]];
    let b = binary_ply(2, &pts);
    let at = format!("byte {}", b.len() - 12);
    assert_under_declared(b, "b.ply", Format::Ply, &["declares 2 vertex records", "holds 3"], &at);
    let text = ascii_ply(2, "1 2 3\n4 5 6\n7 8 9\n\n10 11 12\n");
    assert_under_declared(
        text.into_bytes(),
        "a.ply",
        Format::Ply,
        &["declares 2 vertex records", "holds 4"],
        "line 10",
    );
    // After a list element (faces): the extra bytes, since they make no whole count.
    let mut b = b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n".to_vec();
    pts.iter().for_each(|p| b.extend(f32s(p)));
    b.push(3);
    b.extend([0i32, 1, 2].iter().flat_map(|v| v.to_le_bytes()));
    b.extend([9u8; 5]);
    let at = format!("byte {}", b.len() - 5);
    assert_under_declared(b, "f.ply", Format::Ply, &["5 bytes follow", "1 face records"], &at);
    // The declared count exactly: no warning.
    let got = read_bytes(binary_ply(3, &pts), "ok.ply", Format::Ply, &ReadOptions::default());
    assert!(got.unwrap().warnings.is_empty());
}

#[test]
fn pcd_with_more_points_than_declared_is_warned_or_strict_error() {
    // Ascii: POINTS 2, three point lines (after the header's 10 lines, line 13 is extra).
    let text = pcd_header(2, 1, 2, "ascii") + "1 2 3\n4 5 6\n7 8 9\n";
    assert_under_declared(
        text.into_bytes(),
        "a.pcd",
        Format::Pcd,
        &["declares POINTS 2", "holds 3"],
        "line 13",
    );
    // Binary: one record more than POINTS.
    let mut b = pcd_header(2, 1, 2, "binary").into_bytes();
    let body = b.len();
    b.extend(f32s(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]));
    let at = format!("byte {}", body + 24);
    assert_under_declared(b, "b.pcd", Format::Pcd, &["declares POINTS 2", "holds 3"], &at);
    // Compressed: non-zero bytes after the block (zeros are PCL's padding: no warning).
    let mut b = pcd_compressed(&[[1.0, 2.0, 3.0]]);
    let end = b.len();
    b.extend([0u8; 100]);
    let got = read_bytes(b.clone(), "pad.pcd", Format::Pcd, &ReadOptions::default()).unwrap();
    assert!(got.warnings.is_empty(), "{:?}", got.warnings);
    b.extend([1u8, 2, 3]);
    let at = format!("byte {end}");
    assert_under_declared(b, "c.pcd", Format::Pcd, &["103 bytes follow", "1 points"], &at);
}

/// PCD: POINTS is what sizes the body; a WIDTH × HEIGHT that differs is warned with
/// both (PCL rejects such a file), an error under strict.
#[test]
fn pcd_points_against_width_times_height() {
    let mut b = pcd_header(3, 1, 2, "binary").into_bytes();
    b.extend(f32s(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]));
    assert_under_declared(
        b.clone(),
        "wh.pcd",
        Format::Pcd,
        &["POINTS 2", "WIDTH 3 x HEIGHT 1 = 3"],
        "line 9",
    );
    let got = read_bytes(b, "wh.pcd", Format::Pcd, &ReadOptions::default()).unwrap();
    assert_eq!(got.points, 2);
}

#[test]
fn graph_with_trailing_data_or_a_low_node_count() {
    let nodes = [
        (vec![[1.0, 2.0, 3.0]], [0.0; 3], IDENTITY_Q),
        (vec![[4.0, 5.0, 6.0], [7.0, 8.0, 9.0]], [1.0, 0.0, 0.0], IDENTITY_Q),
    ];
    let mut b = graph_bytes(2, &nodes);
    let end = b.len();
    b.extend([7u8; 10]);
    let at = format!("byte {end}");
    assert_under_declared(b, "t.graph", Format::Graph, &["10 bytes follow", "2 nodes"], &at);
    // A header that declares one node of two: what follows node 0 is no edge list.
    let b = graph_bytes(1, &nodes);
    let e = read_bytes(b, "low.graph", Format::Graph, &ReadOptions::default()).unwrap_err();
    let e = e.to_string();
    assert!(e.starts_with("low.graph: byte ") && e.contains("1 nodes"), "{e}");
    // A node count that cannot fit the file is caught before anything is allocated.
    let mut b = graph_bytes(0, &[]);
    b[..4].copy_from_slice(&u32::MAX.to_le_bytes());
    let e = read_bytes(b, "huge.graph", Format::Graph, &ReadOptions::default()).unwrap_err();
    assert!(e.to_string().contains("4294967295 nodes need at least"), "{e}");
}

// ---------------------------------------------------------------------------------------
// 4: byte-order marks and first lines.

fn xyz(text: &str) -> Result<Outcome, Error> {
    read_bytes(text.as_bytes().to_vec(), "t.xyz", Format::Xyz, &ReadOptions::default())
}

#[test]
fn a_byte_order_mark_is_not_a_header() {
    assert_eq!(xyz("\u{feff}1 2 3\n4 5 6\n").unwrap().points, 2);
    assert_eq!(xyz("\u{feff}x,y,z\n1,2,3\n").unwrap().points, 1);
    // Columns named after the mark are still found.
    let r = Reader::new(
        Cursor::new("\u{feff}id,Z,Y,X\n0,3,2,1\n"),
        "t",
        Format::Xyz,
        &ReadOptions::default(),
    )
    .unwrap();
    let scans: Vec<_> = r.scans_iter().collect::<Result<_, _>>().unwrap();
    assert_eq!(scans[0].points, [Point3::new(1.0, 2.0, 3.0)]);
}

#[test]
fn only_column_names_make_a_header() {
    for header in [
        "x y z",
        "X,Y,Z,intensity",
        "\"x\";\"y\";\"z\"",
        "//X,Y,Z,R,G,B",
        "// anything",
        "  x\ty\tz",
    ] {
        let got = xyz(&format!("{header}\n1 2 3\n")).unwrap_or_else(|e| panic!("{header:?}: {e}"));
        assert_eq!(got.points, 1, "{header:?}");
    }
    for bad in ["1.0 2.0 abc", "12,34 garbage", "abc 1 2", "x y z!", "12,34", "x 2 3"] {
        let e = xyz(&format!("{bad}\n1 2 3\n")).unwrap_err().to_string();
        assert!(e.starts_with("t.xyz: line 1: "), "{bad:?}: {e}");
    }
    // `nan` is a value, not a name: the line is a (dropped) point.
    let got = xyz("nan nan nan\n1 2 3\n").unwrap();
    assert_eq!((got.points, got.skipped), (1, 1));
}

// ---------------------------------------------------------------------------------------
// 5: memory is bounded by the line cap.

const MIB: usize = 1 << 20;

/// A reader that counts what is taken from it.
struct Counting<R> {
    inner: R,
    taken: Arc<AtomicU64>,
}

impl<R: Read> Read for Counting<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.taken.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }
}

/// Read a stream in `format` and return the error and the bytes taken from the source.
fn stream_err(src: impl Read + Send + 'static, format: Format) -> (String, u64) {
    let taken = Arc::new(AtomicU64::new(0));
    let counting = Counting { inner: src, taken: taken.clone() };
    let read = BufReader::with_capacity(64 << 10, counting);
    let res =
        Reader::new(read, "s", format, &ReadOptions::default()).and_then(|mut r| drain(&mut r));
    let e = res.expect_err("a line past the cap must be an error");
    (e.to_string(), taken.load(Ordering::Relaxed))
}

#[test]
fn a_stream_of_zeros_or_one_endless_line_stops_at_the_cap() {
    let long_line = || Cursor::new(vec![b'1'; 3 * MIB]);
    for format in [Format::Xyz, Format::Uos, Format::RieglTxt, Format::GraphLog] {
        let (e, taken) = stream_err(std::io::repeat(0).take(3 << 20), format);
        assert!(e.starts_with("s: line 1: ") && e.contains("binary data"), "{format}: {e}");
        assert!(taken <= (MIB + (64 << 10)) as u64, "{format}: read {taken} bytes");
        let (e, taken) = stream_err(long_line(), format);
        assert!(
            e.starts_with("s: line 1: ") && e.contains("longer than 1048576 bytes"),
            "{format}: {e}"
        );
        assert!(taken <= (MIB + (64 << 10)) as u64, "{format}: read {taken} bytes");
    }
    // A line of exactly the cap is fine.
    let mut text = "1 2 3".to_owned();
    text.push_str(&" ".repeat(MIB - text.len()));
    text.push_str("\n4 5 6\n");
    assert_eq!(xyz(&text).unwrap().points, 2);
}

#[test]
fn long_lines_in_ascii_bodies_headers_and_pose_files() {
    let long = "7".repeat(2 * MIB);
    // The bodies of ascii PLY and PCD, after headers of 7 and 10 lines.
    let (e, _) = stream_err(Cursor::new(ascii_ply(2, &format!("1 2 3\n{long}\n"))), Format::Ply);
    assert!(e.contains("line 9: ") && e.contains("longer than"), "{e}");
    let pcd = pcd_header(2, 1, 2, "ascii") + &format!("{long}\n");
    let (e, _) = stream_err(Cursor::new(pcd), Format::Pcd);
    assert!(e.contains("line 11: ") && e.contains("longer than"), "{e}");
    // A header line without end.
    let (e, taken) = stream_err(Cursor::new(format!("ply\ncomment {long}\n")), Format::Ply);
    assert!(e.contains("line 2") && e.contains("1048576"), "{e}");
    assert!(taken <= (MIB + (64 << 10)) as u64, "read {taken} bytes");
    let (e, _) = stream_err(Cursor::new(format!("{PCD_HEAD}{long}")), Format::Pcd);
    assert!(e.contains("line 6") && e.contains("1048576"), "{e}");
    // Pose files of a uos and a riegl folder, and a .frames file.
    let d = tempfile::tempdir().unwrap();
    for (ext, pose) in [("3d", "pose"), ("3d", "frames"), ("txt", "dat")] {
        let dir = d.path().join(pose);
        std::fs::create_dir(&dir).unwrap();
        let points = if ext == "txt" { "1\n1 2 3 1 0 0 0\n" } else { "1 2 3\n" };
        write(&dir, &format!("scan000.{ext}"), points);
        let p = write(&dir, &format!("scan000.{pose}"), format!("0 0 0\n{long}\n"));
        let e = read_path(&dir, &ReadOptions::default()).unwrap_err().to_string();
        let want = format!("{}: line 2: ", p.display());
        assert!(e.starts_with(&want) && e.contains("longer than"), "{pose}: {e}");
    }
}

// ---------------------------------------------------------------------------------------
// 6 + 7: graphs on stdin, and with many nodes.

/// 30,000 nodes of one to three points, each shifted by its own translation: every point
/// comes back where its node put it, from a file and from a stream (spilled to a file).
#[test]
fn a_graph_of_thirty_thousand_small_nodes_reads_back() {
    let n = 30_000usize;
    let nodes: Vec<GraphNode> = (0..n)
        .map(|i| {
            let pts = (0..=i % 3).map(|k| [k as f64, 0.5, -(i as f64)]).collect();
            (pts, [i as f64, 0.0, 0.0], IDENTITY_Q)
        })
        .collect();
    let bytes = graph_bytes(n as u32, &nodes);
    let d = tempfile::tempdir().unwrap();
    let path = write(d.path(), "many.graph", &bytes);
    let from_file = Reader::from_path(&path, &ReadOptions::default()).unwrap();
    let from_stream =
        Reader::new(Cursor::new(bytes), "<stdin>", Format::Graph, &ReadOptions::default()).unwrap();
    for r in [from_file, from_stream] {
        let scans: Vec<_> = r.scans_iter().collect::<Result<_, _>>().unwrap();
        assert_eq!(scans.len(), n);
        for (i, s) in scans.iter().enumerate() {
            assert_eq!(s.info.origin, Point3::new(i as f64, 0.0, 0.0));
            let want: Vec<Point3> =
                (0..=i % 3).map(|k| Point3::new(k as f64 + i as f64, 0.5, -(i as f64))).collect();
            assert_eq!(s.points, want, "node {i}");
        }
    }
}

// ---------------------------------------------------------------------------------------
// 8: messages.

#[cfg(unix)]
#[test]
fn missing_files_and_symlink_loops_are_told_apart() {
    let d = tempfile::tempdir().unwrap();
    let missing = d.path().join("missing.xyz");
    let e = read_path(&missing, &ReadOptions::default()).unwrap_err().to_string();
    assert_eq!(e, format!("{}: no such file or directory", missing.display()));
    let (a, b) = (d.path().join("a.xyz"), d.path().join("b.xyz"));
    std::os::unix::fs::symlink(&b, &a).unwrap();
    let e = read_path(&a, &ReadOptions::default()).unwrap_err().to_string();
    assert_eq!(e, format!("{}: broken symbolic link (its target does not exist)", a.display()));
    std::os::unix::fs::symlink(&a, &b).unwrap();
    let e = read_path(&a, &ReadOptions::default()).unwrap_err().to_string();
    assert!(e.starts_with(&format!("{}: ", a.display())), "{e}");
    assert!(e.contains("too many levels of symbolic links") && e.contains("symlink loop"), "{e}");
    assert!(!e.contains("os error") && !e.contains('\n'), "{e}");
}

#[test]
fn strict_names_the_first_non_finite_point_of_a_compressed_pcd() {
    let b = pcd_compressed(&[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, f32::NAN, 9.0]]);
    let e = read_bytes(b, "c.pcd", Format::Pcd, &strict()).unwrap_err().to_string();
    // Point 2's y: after the x column (3 × 4 bytes) and two y values.
    assert!(e.starts_with("c.pcd: point 2 ") && e.contains("byte 20 of the decompressed"), "{e}");
}

#[test]
fn a_3dmatch_pose_log_is_not_taken_for_an_octomap_log() {
    let block = "0 1 60\n1 0 0 0.5\n0 1 0 0\n0 0 1 0\n0 0 0 1\n";
    let e = read_bytes(
        block.repeat(2).into_bytes(),
        "p.log",
        Format::GraphLog,
        &ReadOptions::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.starts_with("p.log: line 1: not an OctoMap log") && e.contains("3DMatch/Redwood"),
        "{e}"
    );
    // Points before any NODE that are not such a block keep the plain message.
    let e = read_bytes(b"1 2 3\n".to_vec(), "q.log", Format::GraphLog, &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("before the first NODE line"), "{e}");
}

#[test]
fn non_finite_points_are_counted_against_their_own_scan() {
    let dir = tempfile::tempdir().unwrap();
    let scans = dir.path().join("scans");
    std::fs::create_dir(&scans).unwrap();
    // 1.xyz ends in non-finite points; with one point a chunk they come after its last
    // chunk of points, on their own.
    write(&scans, "0.xyz", "0 0 1\n");
    write(&scans, "1.xyz", "1 1 1\nnan 0 0\n0 inf 0\n");
    write(&scans, "2.xyz", "nan 0 0\n2 2 2\n");
    write(&scans, "3.xyz", "3 3 3\n");
    for chunk_size in [1, 2, 1 << 16] {
        let opts = ReadOptions { chunk_size, ..ReadOptions::default() };
        let mut r = Reader::from_path(&scans, &opts).unwrap();
        drain(&mut r).unwrap();
        assert_eq!(r.skipped(), 3);
        assert_eq!(r.skipped_by_scan(), [("1.xyz", 2), ("2.xyz", 1)], "chunks of {chunk_size}");
    }
}
