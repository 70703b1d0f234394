//! Arbitrary bytes as an `.rmap` map file (`OccupancyMap::from_bytes`).
//!
//! Byte 0 picks how much of the file's own bookkeeping to repair first, so the fuzzer
//! gets past the checks a random file never passes: bit 0 sets the counts to what the
//! bytes hold (version 2: the cell count at 120; versions 3 and 4: the trailer's block and
//! cell counts over the whole blocks that fit), bit 1 rewrites the CRC-32. A map that loads
//! must write a version-4 file that loads as the same map (the tile bytes 15 and 120–127 are
//! checked too) and writes back its own bytes.
#![no_main]

use std::path::Path;

// Versions 2 to 4 start their cells at byte 128 (see crates/rmap-map/src/file/mod.rs).
const HEADER: usize = 128;
const BLOCK_HEAD: usize = 72;
const TRAILER: usize = 20;

fn version(b: &[u8]) -> Option<u32> {
    Some(u32::from_le_bytes(b.get(8..12)?.try_into().ok()?))
}

fn fix_crc(b: &mut [u8]) {
    let end = b.len() - 4;
    let crc = crc32(&b[..end]);
    b[end..].copy_from_slice(&crc.to_le_bytes());
}

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Some((&fix, body)) = data.split_first() else { return };
    let mut b = body.to_vec();
    let v = version(&b);
    if fix & 1 == 1 && matches!(v, Some(3 | 4)) && b.len() >= HEADER + TRAILER {
        let end = b.len() - TRAILER;
        let (mut at, mut blocks, mut cells) = (HEADER, 0u64, 0u64);
        while at + BLOCK_HEAD <= end {
            let k: usize = (0..8)
                .map(|w| u64::from_le_bytes(b[at + 8 + 8 * w..][..8].try_into().unwrap()))
                .map(|w| w.count_ones() as usize)
                .sum();
            // Version 4's code word names the values' form in its top two bits.
            let word = u64::from_le_bytes(b[at..at + 8].try_into().unwrap());
            let len = match if v == Some(3) { 0 } else { word >> 62 } {
                0 => 4 * k,
                1 => 4,
                2 if at + BLOCK_HEAD < end => {
                    // A palette of p, then k indices of w bits (2^w ≥ p; w 1, 2, 4 or 8).
                    let p = b[at + BLOCK_HEAD] as usize + 1;
                    let w = [1, 2, 4, 8].into_iter().find(|&w| 1 << w >= p).unwrap();
                    1 + 4 * p + (k * w).div_ceil(8)
                }
                _ => break,
            };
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
    } else if fix & 1 == 1 && b.len() >= HEADER + 4 {
        let n = ((b.len() - HEADER - 4) / 16) as u64;
        b.truncate(HEADER + 16 * n as usize + 4);
        b[120..128].copy_from_slice(&n.to_le_bytes());
    }
    if fix & 2 == 2 && b.len() >= 4 {
        fix_crc(&mut b);
    }
    match rmap_map::OccupancyMap::from_bytes(&b, Path::new(rmap_fuzz::NAME)) {
        Ok(map) => {
            let written = map.to_bytes();
            let back = rmap_map::OccupancyMap::from_bytes(&written, Path::new("v4.rmap"))
                .expect("a version-4 file written from a loaded map loads");
            assert!(back.cells_sorted() == map.cells_sorted(), "the cells changed");
            assert!(back.tile() == map.tile(), "the tile changed");
            assert!(back.to_bytes() == written, "a written map does not write back its bytes");
        }
        Err(e) => rmap_fuzz::check_error(&e),
    }
});

/// CRC-32 (IEEE), bitwise: the fuzz crate need not depend on crc32fast for one checksum.
fn crc32(bytes: &[u8]) -> u32 {
    let mut c = !0u32;
    for &x in bytes {
        c ^= u32::from(x);
        for _ in 0..8 {
            c = if c & 1 == 1 { (c >> 1) ^ 0xEDB8_8320 } else { c >> 1 };
        }
    }
    !c
}
