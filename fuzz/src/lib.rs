//! The checks the fuzz targets share: each takes arbitrary bytes, feeds them to one of
//! rmap's readers and asserts what must hold for ANY input — no panic (libFuzzer reports
//! one as a crash), and either an error that is one line naming the input, or a result
//! whose numbers are finite. A hang shows up as a libFuzzer timeout, a lying count that
//! allocates without bound as an out-of-memory report.

use std::io::Cursor;
use std::path::Path;

use rmap_io::{Chunk, Format, ReadOptions, Reader};

/// The name every input is read under, so errors can be checked for naming it.
pub const NAME: &str = "fuzz-input";

/// Options picked by the first byte of a fuzz input (so the fuzzer explores them):
/// bit 0 `--strict`, bits 1..=3 the chunk size (1, 2, 3, 7, 64, 1000, 65536, 1<<20).
pub fn options(flags: u8) -> ReadOptions {
    const CHUNKS: [usize; 8] = [1, 2, 3, 7, 64, 1000, 1 << 16, 1 << 20];
    ReadOptions {
        strict: flags & 1 == 1,
        chunk_size: CHUNKS[usize::from(flags >> 1) & 7],
        ..ReadOptions::default()
    }
}

/// An error must be one line and name the input.
pub fn check_error(e: &impl std::fmt::Display) {
    let msg = e.to_string();
    assert!(msg.contains(NAME), "the error does not name the input: {msg}");
    assert!(!msg.contains('\n'), "the error is not one line: {msg:?}");
}

/// Read `data` (first byte: [`options`]) as `format` from a stream, chunk by chunk.
pub fn read_stream(data: &[u8], format: Format) {
    let Some((&flags, body)) = data.split_first() else { return };
    let opts = options(flags);
    match Reader::new(Cursor::new(body.to_vec()), NAME, format, &opts) {
        Ok(reader) => drain(reader, &opts),
        Err(e) => check_error(&e),
    }
}

/// Read a file or folder through [`Reader::from_path`].
pub fn read_path(path: &Path, opts: &ReadOptions) {
    match Reader::from_path(path, opts) {
        Ok(reader) => drain(reader, opts),
        Err(e) => {
            let msg = e.to_string();
            assert!(!msg.contains('\n'), "the error is not one line: {msg:?}");
        }
    }
}

/// Read to the end, checking every chunk: finite points, at most a chunk's worth, a scan
/// the reader knows, warnings one line each.
fn drain(mut reader: Reader, opts: &ReadOptions) {
    let mut chunk = Chunk::default();
    let mut total = 0u64;
    loop {
        match reader.read_chunk(&mut chunk) {
            Ok(true) => {
                assert!(chunk.points.len() <= opts.chunk_size.max(1), "chunk over its size");
                for p in &chunk.points {
                    assert!(
                        p.x.is_finite() && p.y.is_finite() && p.z.is_finite(),
                        "non-finite point {p:?} returned"
                    );
                }
                if opts.strict {
                    assert_eq!(chunk.skipped, 0, "--strict dropped points instead of failing");
                }
                total += chunk.points.len() as u64;
            }
            Ok(false) => break,
            Err(e) => {
                let msg = e.to_string();
                assert!(!msg.contains('\n'), "the error is not one line: {msg:?}");
                break;
            }
        }
    }
    assert_eq!(reader.points_read(), total, "points_read disagrees with the chunks");
    for s in reader.scans() {
        let o = s.origin;
        assert!(o.x.is_finite() && o.y.is_finite() && o.z.is_finite(), "non-finite origin");
    }
    for w in reader.take_warnings() {
        assert!(!w.contains('\n'), "a warning is not one line: {w:?}");
    }
}
