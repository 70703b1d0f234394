//! Arbitrary bytes as an `.rmap` map file (`OccupancyMap::from_bytes`).
//!
//! Byte 0 picks how much of the file's own bookkeeping to repair first, so the fuzzer
//! gets past the checks a random file never passes: bit 0 sets the cell count to what the
//! length holds, bit 1 rewrites the CRC-32. A map that loads must write back the same bytes
//! (its cells are strictly increasing, so the order is the file's own).
#![no_main]

use std::path::Path;

// Version 2's layout: cells from byte 128, their count the u64 at byte 120.
const HEADER: usize = 128;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Some((&fix, body)) = data.split_first() else { return };
    let mut b = body.to_vec();
    if fix & 1 == 1 && b.len() >= HEADER + 4 {
        let n = ((b.len() - HEADER - 4) / 16) as u64;
        b.truncate(HEADER + 16 * n as usize + 4);
        b[120..128].copy_from_slice(&n.to_le_bytes());
    }
    if fix & 2 == 2 && b.len() >= 4 {
        let end = b.len() - 4;
        let crc = crc32(&b[..end]);
        b[end..].copy_from_slice(&crc.to_le_bytes());
    }
    match rmap_map::OccupancyMap::from_bytes(&b, Path::new(rmap_fuzz::NAME)) {
        Ok(map) => {
            // Byte 15 is checked too (0 in version 2, a tile's split in version 3).
            assert!(map.to_bytes() == b, "a loaded map does not write back its own bytes");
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
