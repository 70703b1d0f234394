//! How a version-4 block stores the log-odds of its known cells: in the smallest of three
//! forms, named by the two top bits of the block's code word.
//!
//! ```text
//! kind  form                                                   bytes (k known cells)
//!    0  each: the k log-odds (f32), in index order              4k
//!    1  one: a log-odds (f32) that every known cell holds       4
//!    2  palette: p − 1 (u8), p log-odds (f32), then an index    1 + 4p + ⌈k·w / 8⌉
//!       per cell of w bits, w the least of 1, 2, 4, 8 with
//!       2^w ≥ p, packed from bit 0 of the first byte up
//! ```
//!
//! Maps hold few distinct values and blocks fewer: after the KITTI frame at 0.05 m the map
//! holds two, and 143,008 of its 157,060 blocks one (92 % of the cells); after 20 scans of
//! a simulated street the map holds 45, and 63 % of its blocks 2 to 5. So a block is mostly
//! its mask, and the file is a fifth to a ninth of version 3's (docs/FORMATS.md). The
//! writer picks the form from the values alone (one when they are all equal, a palette of at
//! most 16 in order of first appearance when it is smaller, else each), so the same cells
//! give the same bytes; the reader takes any form of any size that decodes.

use rmap_geom::block::BLOCK_CELLS;

/// Where the form sits in a block's code word; the bits between the code and it are 0.
pub(super) const KIND_SHIFT: u32 = 62;

/// The most values a palette the writer makes holds: a block with more distinct values is
/// stored each (the reader takes palettes of up to 256).
const PALETTE_MAX: usize = 16;

/// A block's values' form.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Kind {
    Each,
    One,
    Palette,
}

impl Kind {
    /// The form named by the two bits `bits` (`None` for the unused fourth).
    pub(super) fn from_bits(bits: u64) -> Option<Kind> {
        match bits {
            0 => Some(Kind::Each),
            1 => Some(Kind::One),
            2 => Some(Kind::Palette),
            _ => None,
        }
    }

    pub(super) fn bits(self) -> u64 {
        match self {
            Kind::Each => 0,
            Kind::One => 1,
            Kind::Palette => 2,
        }
    }

    /// The bytes `k` values take in this form; `first` is the first of them (a palette's
    /// size), looked at only for a palette.
    pub(super) fn len(self, k: usize, first: u8) -> usize {
        match self {
            Kind::Each => 4 * k,
            Kind::One => 4,
            Kind::Palette => {
                let p = usize::from(first) + 1;
                1 + 4 * p + (k * index_bits(p)).div_ceil(8)
            }
        }
    }
}

/// The bits of a palette's indices: the least of 1, 2, 4, 8 that tell `p` values apart.
fn index_bits(p: usize) -> usize {
    match p {
        0..=2 => 1,
        3..=4 => 2,
        5..=16 => 4,
        _ => 8,
    }
}

/// What is wrong with a block's values: the offset in its values' bytes, and why.
#[derive(Debug, PartialEq)]
pub(super) enum BadValue {
    NotFinite { at: usize, value: f32 },
    Index { at: usize, index: u8, palette: usize },
}

/// Append the values' bytes in the smallest form; returns the form.
pub(super) fn encode(out: &mut Vec<u8>, values: &[f32]) -> Kind {
    let Some(first) = values.first().map(|v| v.to_bits()) else {
        return Kind::Each;
    };
    // One branch-free pass (vectorized) for the common case.
    if values.iter().fold(true, |all, v| all & (v.to_bits() == first)) {
        out.extend_from_slice(&first.to_le_bytes());
        return Kind::One;
    }
    if let Some(Palette { values: palette, len: p, index }) = palette(values) {
        let k = values.len();
        let w = index_bits(p);
        if 1 + 4 * p + (k * w).div_ceil(8) < 4 * k {
            out.push((p - 1) as u8);
            for v in &palette[..p] {
                out.extend_from_slice(&v.to_le_bytes());
            }
            let at = out.len();
            out.resize(at + (k * w).div_ceil(8), 0);
            for (i, &j) in index[..k].iter().enumerate() {
                out[at + i * w / 8] |= j << (i * w % 8);
            }
            return Kind::Palette;
        }
    }
    let at = out.len();
    out.resize(at + 4 * values.len(), 0);
    for (c, v) in out[at..].chunks_exact_mut(4).zip(values) {
        c.copy_from_slice(&v.to_le_bytes());
    }
    Kind::Each
}

/// A block's distinct values (as bits, in order of first appearance: `values[..len]`) and
/// each cell's index among them. On the stack: a save makes one per block.
struct Palette {
    values: [u32; PALETTE_MAX],
    len: usize,
    index: [u8; BLOCK_CELLS],
}

/// The palette of `values`; `None` past [`PALETTE_MAX`] distinct values.
fn palette(values: &[f32]) -> Option<Palette> {
    let mut p = Palette { values: [0; PALETTE_MAX], len: 0, index: [0; BLOCK_CELLS] };
    let mut last = 0;
    for (i, v) in values.iter().take(BLOCK_CELLS).enumerate() {
        let bits = v.to_bits();
        // Neighbours mostly share a value: try the last one first.
        if p.len == 0 || p.values[last] != bits {
            last = match p.values[..p.len].iter().position(|&q| q == bits) {
                Some(j) => j,
                None if p.len < PALETTE_MAX => {
                    p.values[p.len] = bits;
                    p.len += 1;
                    p.len - 1
                }
                None => return None,
            };
        }
        p.index[i] = last as u8;
    }
    Some(p)
}

/// Decode the values' bytes (`bytes` exactly as long as [`Kind::len`] says) into `out` (one
/// per known cell), read as `model::read_log_odds` does; the first bad value is the error.
pub(super) fn decode(kind: Kind, bytes: &[u8], out: &mut [f32]) -> Result<(), BadValue> {
    let f32_at = |o: usize| {
        crate::model::read_log_odds(f32::from_le_bytes(bytes[o..o + 4].try_into().expect("4")))
    };
    match kind {
        Kind::Each => {
            for (v, c) in out.iter_mut().zip(bytes.chunks_exact(4)) {
                *v = crate::model::read_log_odds(f32::from_le_bytes([c[0], c[1], c[2], c[3]]));
            }
            first_not_finite(out)
                .map_or(Ok(()), |j| Err(BadValue::NotFinite { at: 4 * j, value: out[j] }))
        }
        Kind::One => {
            out.fill(one(bytes)?);
            Ok(())
        }
        Kind::Palette => {
            let p = usize::from(bytes[0]) + 1;
            // Past the palette NaN, so that one check after the lookups finds a bad index.
            let mut table = [f32::NAN; 256];
            for (j, t) in table[..p].iter_mut().enumerate() {
                *t = f32_at(1 + 4 * j);
                if !t.is_finite() {
                    return Err(BadValue::NotFinite { at: 1 + 4 * j, value: *t });
                }
            }
            let (index, w) = (&bytes[1 + 4 * p..], index_bits(p));
            let mask = (1u16 << w) - 1;
            let index_of = |i: usize| ((u16::from(index[i * w / 8]) >> (i * w % 8)) & mask) as u8;
            for (i, v) in out.iter_mut().enumerate() {
                *v = table[usize::from(index_of(i))];
            }
            first_not_finite(out).map_or(Ok(()), |j| {
                Err(BadValue::Index { at: 1 + 4 * p + j * w / 8, index: index_of(j), palette: p })
            })
        }
    }
}

/// The value of a block of one (its 4 bytes), read as [`decode`] reads it.
pub(super) fn one(bytes: &[u8]) -> Result<f32, BadValue> {
    let value =
        crate::model::read_log_odds(f32::from_le_bytes(bytes[..4].try_into().expect("4 bytes")));
    if !value.is_finite() {
        return Err(BadValue::NotFinite { at: 0, value });
    }
    Ok(value)
}

/// The first value that is not finite, after one branch-free pass for the common case.
fn first_not_finite(values: &[f32]) -> Option<usize> {
    if values.iter().fold(true, |all, v| all & v.is_finite()) {
        return None;
    }
    values.iter().position(|v| !v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn round_trip(values: &[f32]) -> (Kind, usize) {
        let mut bytes = vec![7u8];
        let kind = encode(&mut bytes, values);
        let len = kind.len(values.len(), bytes[1]);
        assert_eq!(bytes.len(), 1 + len, "{kind:?}");
        let mut out = vec![0.0; values.len()];
        decode(kind, &bytes[1..], &mut out).unwrap();
        assert_eq!(out, values);
        (kind, len)
    }

    #[test]
    fn each_form_where_it_is_smallest() {
        assert_eq!(round_trip(&[0.4; 300]), (Kind::One, 4));
        assert_eq!(round_trip(&[-2.0]), (Kind::One, 4));
        let two: Vec<f32> = (0..100).map(|i| if i % 3 == 0 { 0.85 } else { -0.4 }).collect();
        assert_eq!(round_trip(&two), (Kind::Palette, 1 + 8 + 13));
        // Two cells of two values: a palette (10 bytes) is not smaller than each (8).
        assert_eq!(round_trip(&[1.0, 2.0]), (Kind::Each, 8));
        let many: Vec<f32> = (0..200).map(|i| (i % 17) as f32).collect();
        assert_eq!(round_trip(&many), (Kind::Each, 800));
        let sixteen: Vec<f32> = (0..200).map(|i| (i % 16) as f32).collect();
        assert_eq!(round_trip(&sixteen), (Kind::Palette, 1 + 64 + 100));
        let five: Vec<f32> = (0..9).map(|i| (i % 5) as f32).collect();
        assert_eq!(round_trip(&five), (Kind::Palette, 1 + 20 + 5));
    }

    #[test]
    fn a_palette_is_in_order_of_first_appearance() {
        let mut bytes = Vec::new();
        // Three values of three cells: each (12 bytes) is smaller than a palette (14).
        assert_eq!(encode(&mut bytes, &[3.0, -1.0, 0.5]), Kind::Each);
        let v: Vec<f32> = [3.0, 3.0, -1.0, 3.0, 0.5, -1.0].repeat(4);
        bytes.clear();
        assert_eq!(encode(&mut bytes, &v), Kind::Palette);
        assert_eq!(bytes[0], 2);
        let pal: Vec<f32> = (0..3)
            .map(|j| f32::from_le_bytes(bytes[1 + 4 * j..][..4].try_into().unwrap()))
            .collect();
        assert_eq!(pal, [3.0, -1.0, 0.5]);
        // Two bits an index, from bit 0 up: 0, 0, 1, 0 | 2, 1, 0, 0 | 1, 0, 2, 1 | ...
        assert_eq!(&bytes[13..], &[0x10, 0x06, 0x61, 0x10, 0x06, 0x61]);
    }

    #[test]
    fn bad_values_and_indices_are_found_where_they_are() {
        let mut out = [0.0f32; 3];
        let mut each: Vec<u8> =
            [1.0f32, f32::INFINITY, 2.0].iter().flat_map(|v| v.to_le_bytes()).collect();
        assert!(matches!(
            decode(Kind::Each, &each, &mut out),
            Err(BadValue::NotFinite { at: 4, .. })
        ));
        each.truncate(4);
        each[..4].copy_from_slice(&f32::NAN.to_le_bytes());
        assert!(matches!(
            decode(Kind::One, &each, &mut out),
            Err(BadValue::NotFinite { at: 0, .. })
        ));
        // A palette of three, then the 2-bit indices 1, 0, 3: the third is past it.
        let mut pal = vec![2u8];
        for v in [0.5f32, -0.5, 2.0] {
            pal.extend_from_slice(&v.to_le_bytes());
        }
        pal.push(1 | 3 << 4);
        assert_eq!(
            decode(Kind::Palette, &pal, &mut out),
            Err(BadValue::Index { at: 13, index: 3, palette: 3 })
        );
        pal[13] = 1 | 2 << 4;
        decode(Kind::Palette, &pal, &mut out).unwrap();
        assert_eq!(out, [-0.5, 0.5, 2.0]);
        pal[5..9].copy_from_slice(&f32::NEG_INFINITY.to_le_bytes());
        assert!(matches!(
            decode(Kind::Palette, &pal, &mut out),
            Err(BadValue::NotFinite { at: 5, .. })
        ));
        // -0.0 reads as 0.0 in every form.
        let mut z = [1.0f32];
        decode(Kind::One, &(-0.0f32).to_le_bytes(), &mut z).unwrap();
        assert!(z[0] == 0.0 && z[0].is_sign_positive());
    }

    proptest! {
        #[test]
        fn values_round_trip(
            k in 1usize..=BLOCK_CELLS,
            choices in prop::collection::vec(-30i32..30, 1..24),
            seed in any::<u64>(),
        ) {
            let mut s = seed;
            let values: Vec<f32> = (0..k)
                .map(|_| {
                    s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                    choices[(s >> 33) as usize % choices.len()] as f32 * 0.1
                })
                .collect();
            let (kind, len) = round_trip(&values);
            prop_assert!(len <= 4 * k);
            let distinct = {
                let mut d: Vec<u32> = values.iter().map(|v| v.to_bits()).collect();
                d.sort_unstable();
                d.dedup();
                d.len()
            };
            prop_assert_eq!(kind == Kind::One, distinct == 1);
        }
    }
}
