//! The map file reader (`OccupancyMap::from_bytes`) on arbitrary and mutated bytes: never
//! a panic; an error names the file and a byte; a file that loads writes a version-4 file
//! of the same map (its tile bytes 15 and 120–127 are checked too), which writes back its own
//! bytes, and a version-4 file rmap wrote is written back byte for byte. The mutated cases repair the counts and CRC-32 so the checks behind them
//! are reached (the `map_file` fuzz target does the same, see fuzz/README.md).

use std::path::Path;

use proptest::prelude::*;
use rmap_geom::{Grid, Point3};
use rmap_map::{BlockMask, InsertOptions, MapParams, OccupancyMap, Structure};

// Versions 2 to 4 start their cells at byte 128. Version 2: the cell count is the u64 at
// byte 120, cells 16 bytes each. Versions 3 and 4: blocks of a code word (u64), a mask
// (8 × u64) and the log-odds of the set bits, then the block count, the cell count (u64
// each) and the CRC-32. Version 3's log-odds are 4 bytes each; version 4's take the form
// the code word's top two bits name: 4 per cell (0), 4 (1), or 1 + 4p + ⌈k·w / 8⌉ for a
// palette of p, whose first byte is p − 1, and k indices of w bits (2^w ≥ p; w 1, 2, 4, 8).
const HEADER: usize = 128;
const BLOCK_HEAD: usize = 72;
const TRAILER: usize = 20;

/// A small real map of `structure`.
fn sample(structure: Structure) -> Vec<u8> {
    let grid = Grid::cuboid([0.1, 0.2, 0.3]).unwrap();
    let mut m = OccupancyMap::new(MapParams::new(structure, grid)).unwrap();
    let pts: Vec<Point3> =
        (0..40).map(|i| Point3::new(1.0 + (i % 5) as f64 * 0.13, i as f64 * 0.05, 0.4)).collect();
    m.insert_scan(&Point3::new(0.0, 0.0, 1.0), &pts, &InsertOptions::default()).unwrap();
    m.to_bytes()
}

fn version(b: &[u8]) -> Option<u32> {
    Some(u32::from_le_bytes(b.get(8..12)?.try_into().ok()?))
}

fn fix_crc(b: &mut [u8]) {
    let end = b.len() - 4;
    let crc = crc32fast::hash(&b[..end]);
    b[end..].copy_from_slice(&crc.to_le_bytes());
}

/// The bytes the values of block `at` (of version `v`, with `k` known cells) take, if its
/// form is known and its palette's size lies before `end`.
fn values_len(b: &[u8], v: u32, at: usize, k: usize, end: usize) -> Option<usize> {
    let word = u64::from_le_bytes(b[at..at + 8].try_into().unwrap());
    match if v == 3 { 0 } else { word >> 62 } {
        0 => Some(4 * k),
        1 => Some(4),
        2 if at + BLOCK_HEAD < end => {
            let p = b[at + BLOCK_HEAD] as usize + 1;
            let w = [1, 2, 4, 8].into_iter().find(|&w| 1 << w >= p).unwrap();
            Some(1 + 4 * p + (k * w).div_ceil(8))
        }
        _ => None,
    }
}

/// Make the counts and the checksum agree with the bytes: for versions 3 and 4 the whole
/// blocks that fit are kept and counted.
fn repair(b: &mut Vec<u8>) {
    if let Some(v @ (3 | 4)) = version(b) {
        if b.len() < HEADER + TRAILER {
            return;
        }
        let end = b.len() - TRAILER;
        let (mut at, mut blocks, mut cells) = (HEADER, 0u64, 0u64);
        while at + BLOCK_HEAD <= end {
            let word = |w: usize| u64::from_le_bytes(b[at + 8 + 8 * w..][..8].try_into().unwrap());
            let k = BlockMask::from_words(std::array::from_fn(word)).count();
            let Some(len) = values_len(b, v, at, k, end) else { break };
            if at + BLOCK_HEAD + len > end {
                break;
            }
            at += BLOCK_HEAD + len;
            blocks += 1;
            cells += k as u64;
        }
        b.truncate(at);
        b.extend_from_slice(&blocks.to_le_bytes());
        b.extend_from_slice(&cells.to_le_bytes());
        b.extend_from_slice(&[0; 4]);
        fix_crc(b);
        return;
    }
    if b.len() < HEADER + 4 {
        return;
    }
    let n = (b.len() - HEADER - 4) / 16;
    b.truncate(HEADER + 16 * n + 4);
    b[120..128].copy_from_slice(&(n as u64).to_le_bytes());
    fix_crc(b);
}

fn check(b: &[u8]) {
    match OccupancyMap::from_bytes(b, Path::new("fuzz.rmap")) {
        Ok(map) => {
            // Written as version 4 (a file of another writer may have chosen other forms),
            // which loads as the same map and writes back its own bytes.
            let written = map.to_bytes();
            let back = OccupancyMap::from_bytes(&written, Path::new("v4.rmap")).unwrap();
            assert!(back.cells_sorted() == map.cells_sorted() && back.params() == map.params());
            assert!(back.tile() == map.tile());
            assert!(back.to_bytes() == written, "a written map does not write back its bytes");
        }
        Err(e) => {
            let msg = e.to_string();
            assert!(msg.contains("fuzz.rmap") && !msg.contains('\n'), "{msg}");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes(mut b in prop::collection::vec(any::<u8>(), 0..400), magic in any::<bool>()) {
        if magic && b.len() >= 12 {
            b[..8].copy_from_slice(b"RMAPOCC\0");
            let v = 2 + (b.len() % 3) as u32;
            b[8..12].copy_from_slice(&v.to_le_bytes());
            repair(&mut b);
        }
        check(&b);
    }

    #[test]
    fn mutated_maps(
        s in prop::sample::select(Structure::ALL.to_vec()),
        edits in prop::collection::vec((0.0f64..1.0, any::<u8>()), 1..4),
        header_only in any::<bool>(),
        fix in any::<bool>(),
    ) {
        let mut b = sample(s);
        let span = if header_only { HEADER } else { b.len() };
        for (at, byte) in edits {
            let i = ((span as f64) * at) as usize;
            b[i] = byte;
        }
        if fix {
            repair(&mut b);
        }
        check(&b);
    }

    #[test]
    fn truncated_maps_are_errors(s in prop::sample::select(Structure::ALL.to_vec()), cut in 0.0f64..1.0) {
        let b = sample(s);
        let keep = ((b.len() as f64) * cut) as usize;
        prop_assert!(OccupancyMap::from_bytes(&b[..keep], Path::new("m.rmap")).is_err());
    }
}

#[test]
fn samples_load() {
    for s in Structure::ALL {
        let b = sample(s);
        assert!(b.len() > HEADER + BLOCK_HEAD + TRAILER, "{s}: an empty sample tests nothing");
        check(&b);
        let map = OccupancyMap::from_bytes(&b, Path::new("m.rmap")).unwrap();
        assert!(map.to_bytes() == b, "{s}: a loaded map does not write back its bytes");
        // `repair` must know the layout: a repaired sample is the sample.
        let mut r = b.clone();
        repair(&mut r);
        assert!(r == b, "{s}: repair changed a valid map (a stale layout?)");
    }
}
