//! Property tests: the uos, riegl_txt, .graph and .log readers never panic, whatever the
//! bytes, and a truncated valid input is either read (fewer points) or an error.

use std::io::Cursor;

use proptest::prelude::*;
use rmap_io::{Format, ReadOptions, Reader};

const FORMATS: [Format; 4] = [Format::Uos, Format::RieglTxt, Format::Graph, Format::GraphLog];

/// Read a whole stream; `Ok(points)` or the error text. Must never panic.
fn read(bytes: &[u8], format: Format, chunk_size: usize) -> Result<usize, String> {
    let opts = ReadOptions { chunk_size, ..ReadOptions::default() };
    let r = Reader::new(Cursor::new(bytes.to_vec()), "fuzz", format, &opts)
        .map_err(|e| e.to_string())?;
    let mut n = 0;
    for scan in r.scans_iter() {
        n += scan.map_err(|e| e.to_string())?.points.len();
    }
    Ok(n)
}

/// A valid `.graph` of `nodes` nodes with `per` points each.
fn graph(nodes: usize, per: usize) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend((nodes as u32).to_le_bytes());
    for id in 0..nodes {
        b.extend((per as u32).to_le_bytes());
        for k in 0..per {
            b.extend(3i32.to_le_bytes());
            for v in [k as f64, id as f64, 0.5] {
                b.extend(v.to_le_bytes());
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
        b.extend((id as u32).to_le_bytes());
    }
    b.extend(0u32.to_le_bytes());
    b
}

fn valid_text(format: Format) -> &'static [u8] {
    match format {
        Format::Uos => b"2 x 1\n100 200 300\n-1.5 2e2 7 9\n# c\n4 5 6\n",
        Format::RieglTxt => b"2\n1 2 3 4 5 6 7\n-1 -2 -3 0 0 0 0\n",
        _ => b"# log\nNODE 0 0 0 0 0 0\n1 2 3\n4 5 6\nNODE 1 2 3 0.1 0.2 0.3\n7 8 9\n",
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512),
                                chunk in 1usize..8) {
        for format in FORMATS {
            let _ = read(&bytes, format, chunk);
        }
    }

    #[test]
    fn random_text_never_panics(text in "[0-9 .eE+\\-#\nNODEx,naif\t]{0,300}", chunk in 1usize..8) {
        for format in FORMATS {
            let _ = read(text.as_bytes(), format, chunk);
        }
    }

    /// Truncating a valid graph anywhere gives an error naming a byte offset (the
    /// structure no longer adds up), never a panic.
    #[test]
    fn truncated_graph_is_an_error(cut in 0usize..(4 + 3 * (4 + 5 * 28 + 64 + 4) + 4)) {
        let g = graph(3, 5);
        prop_assert_eq!(read(&g, Format::Graph, 4), Ok(15));
        let e = read(&g[..cut], Format::Graph, 4).unwrap_err();
        prop_assert!(e.contains("fuzz"), "{}", e);
    }

    /// Overwriting one byte of a valid graph never panics (lying counts and markers).
    #[test]
    fn corrupted_graph_never_panics(at in 0usize..(4 + 2 * (4 + 3 * 28 + 64 + 4) + 4),
                                    byte in any::<u8>()) {
        let mut g = graph(2, 3);
        g[at] = byte;
        let _ = read(&g, Format::Graph, 2);
    }

    /// Truncating valid text never panics; what is read is a prefix.
    #[test]
    fn truncated_text_never_panics(cut in 0usize..80) {
        for format in [Format::Uos, Format::RieglTxt, Format::GraphLog] {
            let full = valid_text(format);
            let whole = read(full, format, 3);
            prop_assert!(whole.is_ok(), "{:?}: {:?}", format, whole);
            if let Ok(n) = read(&full[..cut.min(full.len())], format, 3) {
                prop_assert!(n <= whole.unwrap());
            }
        }
    }
}
