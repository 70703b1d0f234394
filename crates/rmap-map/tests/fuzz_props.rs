//! The map file reader (`OccupancyMap::from_bytes`) on arbitrary and mutated bytes: never
//! a panic; an error names the file and a byte; a file that loads writes back the same
//! bytes. The mutated cases repair the cell count and CRC-32 so the checks behind them
//! are reached (the `map_file` fuzz target does the same, see fuzz/README.md).

use std::path::Path;

use proptest::prelude::*;
use rmap_geom::{Grid, Point3};
use rmap_map::{InsertOptions, MapParams, OccupancyMap, Structure};

// Version 2's layout: cells from byte 128, their count the u64 at byte 120.
const HEADER: usize = 128;

/// A small real map of `structure`.
fn sample(structure: Structure) -> Vec<u8> {
    let grid = Grid::cuboid([0.1, 0.2, 0.3]).unwrap();
    let mut m = OccupancyMap::new(MapParams::new(structure, grid)).unwrap();
    let pts: Vec<Point3> =
        (0..40).map(|i| Point3::new(1.0 + (i % 5) as f64 * 0.13, i as f64 * 0.05, 0.4)).collect();
    m.insert_scan(&Point3::new(0.0, 0.0, 1.0), &pts, &InsertOptions::default()).unwrap();
    m.to_bytes()
}

/// Make the cell count and the checksum agree with the bytes.
fn repair(b: &mut Vec<u8>) {
    if b.len() < HEADER + 4 {
        return;
    }
    let n = (b.len() - HEADER - 4) / 16;
    b.truncate(HEADER + 16 * n + 4);
    b[120..128].copy_from_slice(&(n as u64).to_le_bytes());
    let end = b.len() - 4;
    let crc = crc32fast::hash(&b[..end]);
    b[end..].copy_from_slice(&crc.to_le_bytes());
}

fn check(b: &[u8]) {
    match OccupancyMap::from_bytes(b, Path::new("fuzz.rmap")) {
        Ok(map) => {
            // Byte 15 is checked too (0 in version 2, a tile's split in version 3).
            assert!(map.to_bytes() == b, "a loaded map does not write back its bytes");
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
            b[8..12].copy_from_slice(&2u32.to_le_bytes());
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
        assert!(b.len() > HEADER + 4 + 16, "{s}: an empty sample tests nothing");
        check(&b);
        OccupancyMap::from_bytes(&b, Path::new("m.rmap")).unwrap();
        // `repair` must know the layout: a repaired sample is the sample.
        let mut r = b.clone();
        repair(&mut r);
        assert!(r == b, "{s}: repair changed a valid map (a stale layout?)");
    }
}
