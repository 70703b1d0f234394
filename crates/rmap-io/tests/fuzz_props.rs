//! The fuzz targets' properties on stable, in `cargo test` (see fuzz/README.md for the
//! coverage-guided runs): arbitrary bytes, and valid files with mutated headers and
//! bodies, into every stream reader — xyz, ply, pcd, las/laz, kitti, graph, log — never
//! panic or hang; a read either fails with one line naming the input, or returns only
//! finite points. Also: under-declared and over-declared counts, PCD WIDTH x HEIGHT,
//! very long lines, LAZ.
//!
//! Each read runs under a watchdog: a reader that loops forever fails the test run (exit
//! 101 with the input printed) instead of stalling CI.

use std::io::{Cursor, Write};
use std::sync::mpsc;
use std::time::Duration;

use proptest::prelude::*;
use rmap_geom::Point3;
use rmap_io::{Chunk, Format, ReadOptions, Reader};

const NAME: &str = "fuzz-input";
const STREAM_FORMATS: [Format; 7] = [
    Format::Xyz,
    Format::Ply,
    Format::Pcd,
    Format::Las,
    Format::Kitti,
    Format::Graph,
    Format::GraphLog,
];

/// What a read gave: the points, the dropped count and the warnings; or the error.
#[derive(Debug)]
struct Read {
    points: Vec<Point3>,
    skipped: u64,
    warnings: Vec<String>,
}

/// Read `bytes` to the end under a watchdog, checking what must hold for any input.
fn read(bytes: &[u8], format: Format, opts: &ReadOptions) -> Result<Read, String> {
    let (tx, rx) = mpsc::channel();
    let (input, o) = (bytes.to_vec(), opts.clone());
    std::thread::spawn(move || {
        let _ = tx.send(read_unguarded(input, format, &o));
    });
    match rx.recv_timeout(Duration::from_secs(20)) {
        Ok(r) => r,
        Err(mpsc::RecvTimeoutError::Timeout) => {
            // The reader thread cannot be stopped: end the test binary so CI moves on.
            // (Straight to stderr: the test harness would swallow eprintln! at exit.)
            let _ = writeln!(
                std::io::stderr(),
                "HANG: the {format} reader ran past 20 s on {} bytes (chunk {}, strict {}): {:?}",
                bytes.len(),
                opts.chunk_size,
                opts.strict,
                String::from_utf8_lossy(&bytes[..bytes.len().min(400)])
            );
            std::process::exit(101);
        }
        // The thread panicked: the panic message is already on stderr.
        Err(mpsc::RecvTimeoutError::Disconnected) => panic!("the {format} reader panicked"),
    }
}

fn read_unguarded(bytes: Vec<u8>, format: Format, opts: &ReadOptions) -> Result<Read, String> {
    let mut reader = Reader::new(Cursor::new(bytes), NAME, format, opts).map_err(one_line)?;
    let mut chunk = Chunk::default();
    let mut points = Vec::new();
    let mut skipped = 0;
    while reader.read_chunk(&mut chunk).map_err(one_line)? {
        assert!(chunk.points.len() <= opts.chunk_size.max(1), "{format}: chunk over its size");
        skipped += chunk.skipped;
        points.extend_from_slice(&chunk.points);
    }
    assert_eq!(reader.points_read(), points.len() as u64, "{format}: points_read");
    for p in &points {
        assert!(p.iter().all(|v| v.is_finite()), "{format}: non-finite point {p}");
    }
    // A batch of only non-finite points at the end comes with the final `false`: the
    // reader's own count includes it.
    assert!(skipped <= reader.skipped(), "{format}: skipped {skipped} > {}", reader.skipped());
    let skipped = reader.skipped();
    if opts.strict {
        assert_eq!(skipped, 0, "{format}: --strict dropped points instead of failing");
    }
    let warnings = reader.take_warnings();
    for w in &warnings {
        assert!(w.starts_with(NAME) && !w.contains('\n'), "{format}: warning {w:?}");
    }
    Ok(Read { points, skipped, warnings })
}

/// Where laz (0.13, `ChunkTable::read`) finds the chunk count of a LAZ file: the i64 at
/// the start of the point data (or, when it does not point past there, the last 8 bytes)
/// locates the table, whose second u32 is the count. True when that count exceeds the file
/// length: every chunk takes at least a byte, so such a count is a lie.
fn laz_chunk_count_exceeds_file(b: &[u8]) -> bool {
    let u32_at = |o: usize| b.get(o..o + 4).map(|s| u32::from_le_bytes(s.try_into().unwrap()));
    let i64_at = |o: usize| b.get(o..o + 8).map(|s| i64::from_le_bytes(s.try_into().unwrap()));
    if b.len() < 227 || b[104] & 0x80 == 0 {
        return false;
    }
    let Some(start) = u32_at(96).map(|v| v as usize) else { return false };
    let Some(mut table) = i64_at(start) else { return false };
    if table <= start as i64 {
        match i64_at(b.len() - 8) {
            Some(t) if t > start as i64 => table = t,
            _ => return false,
        }
    }
    let count = usize::try_from(table).ok().and_then(|t| u32_at(t.checked_add(4)?));
    count.is_some_and(|n| n as usize > b.len())
}

/// An error's text, checked to be one line naming the input.
fn one_line(e: rmap_io::Error) -> String {
    let msg = e.to_string();
    assert!(msg.starts_with(NAME), "the error does not name the input: {msg}");
    assert!(!msg.contains('\n'), "the error is not one line: {msg:?}");
    msg
}

fn opts(chunk_size: usize, strict: bool) -> ReadOptions {
    ReadOptions { chunk_size, strict, ..ReadOptions::default() }
}

// ---- valid seeds, one or more per format ------------------------------------------------

fn xyz_text(points: &[[f32; 3]]) -> Vec<u8> {
    let mut s = String::from("# x y z\n");
    for p in points {
        s.push_str(&format!("{} {} {}\n", p[0], p[1], p[2]));
    }
    s.into_bytes()
}

/// PLY's and PCD's bodies alike: float32 `x y z` records, or one text line a point.
fn push_body(b: &mut Vec<u8>, points: &[[f32; 3]], binary: bool) {
    for p in points {
        if binary {
            p.iter().for_each(|v| b.extend_from_slice(&v.to_le_bytes()));
        } else {
            b.extend_from_slice(format!("{} {} {}\n", p[0], p[1], p[2]).as_bytes());
        }
    }
}

fn ply(points: &[[f32; 3]], declared: usize, binary: bool) -> Vec<u8> {
    let enc = if binary { "binary_little_endian" } else { "ascii" };
    let mut b = format!(
        "ply\nformat {enc} 1.0\nelement vertex {declared}\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    )
    .into_bytes();
    push_body(&mut b, points, binary);
    b
}

fn pcd(points: &[[f32; 3]], width: usize, height: usize, declared: usize, binary: bool) -> Vec<u8> {
    let data = if binary { "binary" } else { "ascii" };
    let mut b = format!(
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {width}\nHEIGHT {height}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {declared}\nDATA {data}\n"
    )
    .into_bytes();
    push_body(&mut b, points, binary);
    b
}

/// A LAS 1.2 (or, `compressed`, LAZ) file written by the las crate.
fn las_file(points: &[[f32; 3]], compressed: bool) -> Vec<u8> {
    let mut header = las::Builder::from((1, 2));
    header.point_format = las::point::Format::new(0).unwrap();
    header.point_format.is_compressed = compressed;
    let t = las::Transform { scale: 0.001, offset: 0.0 };
    header.transforms = las::Vector { x: t, y: t, z: t };
    let mut w = las::Writer::new(Cursor::new(Vec::new()), header.into_header().unwrap()).unwrap();
    for p in points {
        let point =
            las::Point { x: p[0] as f64, y: p[1] as f64, z: p[2] as f64, ..Default::default() };
        w.write_point(point).unwrap();
    }
    w.into_inner().unwrap().into_inner()
}

fn kitti(points: &[[f32; 3]]) -> Vec<u8> {
    let mut b = Vec::new();
    for p in points {
        for v in [p[0], p[1], p[2], 0.5] {
            b.extend_from_slice(&v.to_le_bytes());
        }
    }
    b
}

/// A `.graph` of one node holding `points`, declaring `declared` of them.
fn graph(points: &[[f32; 3]], declared: u32) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend(1u32.to_le_bytes());
    b.extend(declared.to_le_bytes());
    for p in points {
        b.extend(3i32.to_le_bytes());
        for v in p {
            b.extend(f64::from(*v).to_le_bytes());
        }
    }
    b.extend(3i32.to_le_bytes());
    for v in [1.0f64, 2.0, 3.0] {
        b.extend(v.to_le_bytes());
    }
    b.extend(4i32.to_le_bytes());
    for v in [1.0f64, 0.0, 0.0, 0.0] {
        b.extend(v.to_le_bytes());
    }
    b.extend(0u32.to_le_bytes()); // node id
    b.extend(0u32.to_le_bytes()); // no edges
    b
}

fn graph_log(points: &[[f32; 3]]) -> Vec<u8> {
    let mut s = String::from("NODE 0 0 0 0 0 0\n");
    for p in points {
        s.push_str(&format!("{} {} {}\n", p[0], p[1], p[2]));
    }
    s.into_bytes()
}

/// Every seed of every stream format, with what it is.
fn seeds(points: &[[f32; 3]]) -> Vec<(Vec<u8>, Format, &'static str)> {
    let n = points.len();
    vec![
        (xyz_text(points), Format::Xyz, "xyz"),
        (ply(points, n, false), Format::Ply, "ply ascii"),
        (ply(points, n, true), Format::Ply, "ply binary"),
        (pcd(points, n, 1, n, false), Format::Pcd, "pcd ascii"),
        (pcd(points, n, 1, n, true), Format::Pcd, "pcd binary"),
        (las_file(points, false), Format::Las, "las"),
        (las_file(points, true), Format::Las, "laz"),
        (kitti(points), Format::Kitti, "kitti"),
        (graph(points, n as u32), Format::Graph, "graph"),
        (graph_log(points), Format::GraphLog, "log"),
    ]
}

fn coords() -> impl Strategy<Value = Vec<[f32; 3]>> {
    prop::collection::vec(prop::array::uniform3(-1000.0f32..1000.0), 1..24)
}

/// One edit of a byte string: overwrite, insert, delete, duplicate a span, or cut.
#[derive(Debug, Clone)]
enum Edit {
    Set(f64, u8),
    Insert(f64, Vec<u8>),
    Delete(f64, usize),
    Repeat(f64, usize),
    Cut(f64),
}

fn edit() -> impl Strategy<Value = Edit> {
    // Digits and separators as well as any byte, so text stays text often enough to
    // reach past the first line.
    let text_byte = prop_oneof![any::<u8>(), prop::sample::select(b"0123456789 .-e\n,#".to_vec())];
    prop_oneof![
        (0.0f64..1.0, text_byte).prop_map(|(a, b)| Edit::Set(a, b)),
        (0.0f64..1.0, prop::collection::vec(any::<u8>(), 1..8))
            .prop_map(|(a, v)| Edit::Insert(a, v)),
        (0.0f64..1.0, 1usize..16).prop_map(|(a, n)| Edit::Delete(a, n)),
        (0.0f64..1.0, 1usize..64).prop_map(|(a, n)| Edit::Repeat(a, n)),
        (0.0f64..1.0).prop_map(Edit::Cut),
    ]
}

fn apply(bytes: &mut Vec<u8>, edit: &Edit, header_only: bool) {
    let span = if header_only { bytes.len().min(240) } else { bytes.len() };
    let at = |f: f64| ((span as f64) * f) as usize;
    match edit {
        Edit::Set(f, b) if !bytes.is_empty() => {
            let i = at(*f).min(bytes.len() - 1);
            bytes[i] = *b;
        }
        Edit::Insert(f, v) => {
            let i = at(*f).min(bytes.len());
            bytes.splice(i..i, v.iter().copied());
        }
        Edit::Delete(f, n) => {
            let i = at(*f).min(bytes.len());
            bytes.drain(i..(i + n).min(bytes.len()));
        }
        Edit::Repeat(f, n) => {
            let i = at(*f).min(bytes.len());
            let dup: Vec<u8> = bytes[i..(i + n).min(bytes.len())].to_vec();
            bytes.splice(i..i, dup);
        }
        Edit::Cut(f) => bytes.truncate(at(*f)),
        Edit::Set(..) => {}
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_into_every_stream_reader(
        bytes in prop::collection::vec(any::<u8>(), 0..1024),
        chunk in prop::sample::select(vec![1usize, 3, 64, 1 << 16]),
        strict in any::<bool>(),
    ) {
        for format in STREAM_FORMATS {
            let _ = read(&bytes, format, &opts(chunk, strict));
        }
    }

    #[test]
    fn arbitrary_bytes_behind_a_valid_header(
        tail in prop::collection::vec(any::<u8>(), 0..512),
        points in coords(),
    ) {
        for (seed, format, _) in seeds(&points) {
            // Keep the header (or the first records), then anything.
            let keep = seed.len().min(if format == Format::Las { 227 } else { 200 });
            let mut bytes = seed[..keep].to_vec();
            bytes.extend_from_slice(&tail);
            let _ = read(&bytes, format, &opts(7, false));
        }
    }

    #[test]
    fn mutated_files_never_panic(
        points in coords(),
        edits in prop::collection::vec(edit(), 1..5),
        header_only in any::<bool>(),
        chunk in prop::sample::select(vec![1usize, 5, 1 << 16]),
        strict in any::<bool>(),
    ) {
        for (mut bytes, format, _) in seeds(&points) {
            for e in &edits {
                apply(&mut bytes, e, header_only);
            }
            let _ = read(&bytes, format, &opts(chunk, strict));
        }
    }

    /// Binary bodies cut anywhere short of their end are errors, never fewer points.
    #[test]
    fn truncated_binary_files_are_errors(points in coords(), cut in 0.0f64..1.0) {
        for (bytes, format, what) in seeds(&points) {
            if what.contains("ascii") || what == "xyz" || what == "log" {
                continue;
            }
            let mut keep = ((bytes.len() as f64) * cut) as usize;
            if what == "kitti" && keep.is_multiple_of(16) {
                // Headerless: a cut between records is a shorter valid file.
                keep += 1;
            }
            let r = read(&bytes[..keep], format, &opts(1 << 16, false));
            prop_assert!(r.is_err(), "{} cut to {} of {} bytes read: {:?}", what, keep, bytes.len(), r);
        }
    }

    /// A header declaring fewer points than the body holds reads exactly the declared
    /// ones (or fails): never the body's count. (That it also warns is pending, see
    /// `under_declared_counts_warn`.)
    #[test]
    fn under_declared_counts(points in coords(), fewer in 1usize..24) {
        let n = points.len();
        let declared = n.saturating_sub(fewer);
        let files = [
            (ply(&points, declared, false), Format::Ply, "ply ascii"),
            (ply(&points, declared, true), Format::Ply, "ply binary"),
            (pcd(&points, declared, 1, declared, false), Format::Pcd, "pcd ascii"),
            (pcd(&points, declared, 1, declared, true), Format::Pcd, "pcd binary"),
        ];
        for (bytes, format, what) in files {
            if let Ok(r) = read(&bytes, format, &opts(3, false)) {
                prop_assert_eq!(r.points.len(), declared, "{}: {} declared of {}", what, declared, n);
            }
        }
    }

    /// A header declaring more points than the body holds is an error.
    #[test]
    fn over_declared_counts_are_errors(points in coords(), more in 1usize..1_000_000) {
        let n = points.len();
        let declared = n + more;
        let files = [
            (ply(&points, declared, false), Format::Ply, "ply ascii"),
            (ply(&points, declared, true), Format::Ply, "ply binary"),
            (pcd(&points, declared, 1, declared, false), Format::Pcd, "pcd ascii"),
            (pcd(&points, declared, 1, declared, true), Format::Pcd, "pcd binary"),
            (graph(&points, declared as u32), Format::Graph, "graph"),
            (las_file(&points, false), Format::Las, "las"),
        ];
        for (bytes, format, what) in files {
            if what == "las" {
                // LAS: the legacy point count (u32 at byte 107).
                let mut b = bytes.clone();
                b[107..111].copy_from_slice(&(declared as u32).to_le_bytes());
                let r = read(&b, format, &opts(1 << 16, false));
                prop_assert!(r.is_err(), "las: {} declared of {} read: {:?}", declared, n, r.map(|r| r.points.len()));
                continue;
            }
            let r = read(&bytes, format, &opts(1 << 16, false));
            prop_assert!(r.is_err(), "{}: {} declared of {} read: {:?}", what, declared, n, r.map(|r| r.points.len()));
        }
    }

    /// Whatever PCD's WIDTH, HEIGHT and POINTS say, no more points come out than the body
    /// holds, and the points that do are the body's.
    #[test]
    fn pcd_width_height(points in coords(), w in 0usize..40, h in 0usize..4, declared in 0usize..40, binary in any::<bool>()) {
        let bytes = pcd(&points, w, h, declared, binary);
        if let Ok(r) = read(&bytes, Format::Pcd, &opts(4, false)) {
            prop_assert!(r.points.len() <= points.len());
            // (That WIDTH x HEIGHT != POINTS is refused is pending: see
            // `pcd_width_times_height_must_be_points`.)
            for (got, want) in r.points.iter().zip(&points) {
                // Text holds the f32's shortest decimal, which reads back as that f64.
                let v = |x: f32| if binary { f64::from(x) } else { x.to_string().parse().unwrap() };
                prop_assert_eq!(*got, Point3::new(v(want[0]), v(want[1]), v(want[2])));
            }
        }
    }

    /// Very long lines (no newline for 100 kB) in the text formats: an error or a read.
    #[test]
    fn long_lines(len in 50_000usize..150_000, fill in prop::sample::select(b"1 .e-,x".to_vec()), newline in any::<bool>()) {
        let mut line = vec![fill; len];
        if newline {
            line.push(b'\n');
        }
        for (prefix, format) in [
            (&b""[..], Format::Xyz),
            (b"NODE 0 0 0 0 0 0\n", Format::GraphLog),
            (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n", Format::Ply),
            (b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n", Format::Pcd),
        ] {
            let mut bytes = prefix.to_vec();
            bytes.extend_from_slice(&line);
            let _ = read(&bytes, format, &opts(1 << 16, false));
            // And as a header line: the header readers bound what they buffer.
            let mut header = line.clone();
            header.extend_from_slice(prefix);
            let _ = read(&header, format, &opts(1 << 16, false));
        }
    }

    /// LAZ bodies: corrupted compressed bytes never panic or read non-finite points.
    #[test]
    fn corrupted_laz(points in coords(), at in 0.0f64..1.0, byte in any::<u8>()) {
        let mut bytes = las_file(&points, true);
        let i = 227 + ((bytes.len() - 227) as f64 * at) as usize;
        let i = i.min(bytes.len() - 1);
        bytes[i] = byte;
        let _ = read(&bytes, Format::Las, &opts(5, false));
    }
}

#[test]
fn every_seed_reads_its_points() {
    // The seeds above are valid: the properties mutate real files, not noise.
    let points = [[1.0f32, 2.0, 3.0], [-4.5, 5.25, 6.0], [7.0, 8.0, -9.0]];
    for (bytes, format, what) in seeds(&points) {
        let r = read(&bytes, format, &opts(2, true)).unwrap_or_else(|e| panic!("{what}: {e}"));
        assert_eq!(r.points.len(), 3, "{what}");
        assert_eq!(r.skipped, 0, "{what}");
        let far = r
            .points
            .iter()
            .zip(&points)
            .map(|(a, b)| (a - Point3::new(b[0].into(), b[1].into(), b[2].into())).norm());
        // LAS stores millimetre integers; graph points are moved by the node pose.
        if !matches!(format, Format::Las | Format::Graph) {
            assert!(far.clone().all(|d| d == 0.0), "{what}: {:?}", r.points);
        }
    }
}

/// The hang of issue 9: a chunk of only non-finite points at the end of a text input made
/// `Reader::read_chunk` loop forever. Runs under the watchdog, so a hang fails (exit 101)
/// rather than stalls.
#[test]
fn non_finite_tail_does_not_hang() {
    for (text, chunk) in [("nan nan nan\n", 1 << 16), ("1 2 3\nnan 0 0\n", 1)] {
        let r = read(text.as_bytes(), Format::Xyz, &opts(chunk, false));
        assert!(r.is_err() || r.is_ok_and(|r| r.skipped == 1), "{text:?}");
    }
}

/// Found by `mutated_files_never_panic`: a LAZ file whose chunk table declares ~4 billion
/// chunks makes `las::Reader::new` (laz 0.13 `ChunkTable::with_capacity`) allocate 16 bytes
/// a chunk up front — 64 GB here — and the process aborts ("memory allocation of
/// 65191193568 bytes failed"), in `rmap stats` too. The fix belongs in rmap-io's LAS
/// backend: check the count against the file length before handing the file to `las`.
/// rmap-io now checks the count against the file length first.
#[test]
fn laz_lying_chunk_count_is_an_error() {
    let mut b = las_file(&[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], true);
    let start = u32::from_le_bytes(b[96..100].try_into().unwrap()) as usize;
    let table = i64::from_le_bytes(b[start..start + 8].try_into().unwrap()) as usize;
    b[table + 4..table + 8].copy_from_slice(&0xF2DA_0000u32.to_le_bytes());
    assert!(laz_chunk_count_exceeds_file(&b), "the helper must see the lie it guards");
    let r = read_unguarded(b, Format::Las, &opts(1 << 16, false));
    assert!(r.is_err(), "{r:?}");
}

#[test]
fn laz_seed_has_a_chunk_table_the_guard_reads() {
    // The guard above is no blanket skip: a valid LAZ passes it, a lying count trips it.
    let mut b = las_file(&[[1.0, 2.0, 3.0]], true);
    assert!(!laz_chunk_count_exceeds_file(&b));
    let start = u32::from_le_bytes(b[96..100].try_into().unwrap()) as usize;
    let table = i64::from_le_bytes(b[start..start + 8].try_into().unwrap()) as usize;
    assert!(table > start && table + 8 <= b.len(), "table at {table} of {}", b.len());
    b[table + 4..table + 8].copy_from_slice(&u32::MAX.to_le_bytes());
    assert!(laz_chunk_count_exceeds_file(&b));
}

/// PCL refuses a PCD whose WIDTH x HEIGHT is not POINTS; rmap reads the POINTS it declares
/// (as pcd-rs does), warns with both counts, and refuses it under `--strict`
/// (fixtures/bad/width_height.pcd: WIDTH 2 HEIGHT 2 POINTS 3).
#[test]
fn pcd_width_times_height_must_be_points() {
    let points = [[1.0f32, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]];
    for binary in [false, true] {
        let bytes = pcd(&points, 2, 2, 3, binary);
        let r = read(&bytes, Format::Pcd, &opts(1 << 16, false)).unwrap();
        assert_eq!(r.points.len(), 3, "binary {binary}");
        assert!(r.warnings.iter().any(|w| w.contains('4') && w.contains('3')), "{:?}", r.warnings);
        let strict = read(&bytes, Format::Pcd, &opts(1 << 16, true));
        assert!(strict.is_err(), "binary {binary}: {strict:?}");
    }
}

/// A header that declares fewer records than the body holds reads the declared ones and
/// says so in a warning (issue 9).
#[test]
fn under_declared_counts_warn() {
    let points = [[1.0f32, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]];
    for binary in [false, true] {
        for (bytes, what) in
            [(ply(&points, 2, binary), "ply"), (pcd(&points, 2, 1, 2, binary), "pcd")]
        {
            let format = if what == "ply" { Format::Ply } else { Format::Pcd };
            let r = read(&bytes, format, &opts(1 << 16, false)).unwrap();
            assert_eq!(r.points.len(), 2, "{what} binary {binary}");
            assert!(!r.warnings.is_empty(), "{what} binary {binary}: no warning");
        }
    }
}
