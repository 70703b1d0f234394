//! 8×8×8 blocks of grid cells: the unit in which scans are integrated and maps stored.
//!
//! A block is named by its cells' Morton codes shifted right by `3 · BLOCK_LEVEL`; inside it
//! each cell has a local index 0..512 in Morton order, bit `i` of a [`BlockMask`].

use crate::CellKey;

/// Cells per axis of a block is `2^BLOCK_LEVEL`.
pub const BLOCK_LEVEL: u32 = 3;
/// Cells in a block (8³).
pub const BLOCK_CELLS: usize = 1 << (3 * BLOCK_LEVEL);
/// 64-bit words in a [`BlockMask`].
pub const BLOCK_WORDS: usize = BLOCK_CELLS / 64;

/// A set of the cells of one block: bit `i` is the cell with local Morton index `i`
/// (word `i / 64`, bit `i % 64` of it, the map file's layout).
///
/// Bit arguments are local indices below [`BLOCK_CELLS`]; a larger one panics, as an array
/// index would.
///
/// ```
/// use rmap_geom::block::BlockMask;
/// let mut m = BlockMask::EMPTY;
/// m.set(3);
/// m.set(70);
/// m.set(511);
/// assert_eq!(m.count(), 3);
/// assert!(m.contains(70) && !m.contains(69));
/// assert_eq!(m.rank(70), 1); // one set bit below 70
/// assert_eq!(m.iter().collect::<Vec<_>>(), [3, 70, 511]);
/// ```
#[derive(Debug, Clone, Copy, Default, Eq)]
#[repr(transparent)]
pub struct BlockMask([u64; BLOCK_WORDS]);

impl std::hash::Hash for BlockMask {
    /// The words, as the derived hash did (equal masks have equal words).
    fn hash<H: std::hash::Hasher>(&self, state: &mut H) {
        self.0.hash(state);
    }
}

impl PartialEq for BlockMask {
    /// Branch-free over the words (the derived comparison of the array calls `memcmp`, 1.6 %
    /// of a KITTI frame's one-thread insertion at 0.1 m, in the hash store's update).
    #[inline(always)]
    fn eq(&self, other: &Self) -> bool {
        self.0.iter().zip(&other.0).fold(0, |d, (a, b)| d | (a ^ b)) == 0
    }
}

impl BlockMask {
    /// No cell.
    pub const EMPTY: Self = BlockMask([0; BLOCK_WORDS]);
    /// Every cell of the block.
    pub const FULL: Self = BlockMask([u64::MAX; BLOCK_WORDS]);

    /// An empty mask.
    #[inline]
    pub const fn new() -> Self {
        Self::EMPTY
    }

    /// The mask whose word `w` holds bits `64w..64w + 64` (the file format's words).
    #[inline]
    pub const fn from_words(words: [u64; BLOCK_WORDS]) -> Self {
        BlockMask(words)
    }

    /// The mask of one cell.
    #[inline]
    pub fn single(bit: usize) -> Self {
        let mut m = Self::EMPTY;
        m.set(bit);
        m
    }

    /// The 64-bit words, lowest bits first.
    #[inline]
    pub const fn words(&self) -> &[u64; BLOCK_WORDS] {
        &self.0
    }

    /// The 64-bit words, to change a word at a time.
    #[inline]
    pub fn words_mut(&mut self) -> &mut [u64; BLOCK_WORDS] {
        &mut self.0
    }

    /// Add cell `bit`.
    #[inline(always)]
    pub fn set(&mut self, bit: usize) {
        self.0[bit >> 6] |= 1 << (bit & 63);
    }

    /// Whether cell `bit` is in the set.
    #[inline(always)]
    pub fn contains(&self, bit: usize) -> bool {
        self.0[bit >> 6] >> (bit & 63) & 1 == 1
    }

    /// The number of cells in the set.
    #[inline(always)]
    pub fn count(&self) -> usize {
        self.0.iter().map(|w| w.count_ones() as usize).sum()
    }

    /// Whether the set has no cell.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.0.iter().all(|&w| w == 0)
    }

    /// The number of cells in the set below `bit`: the position of `bit`'s value in a dense
    /// array of the set's values in index order.
    #[inline(always)]
    pub fn rank(&self, bit: usize) -> usize {
        let w = bit >> 6;
        let below: usize = self.0[..w].iter().map(|x| x.count_ones() as usize).sum();
        below + (self.0[w] & ((1u64 << (bit & 63)) - 1)).count_ones() as usize
    }

    /// The cells in either set.
    #[inline(always)]
    pub fn union(&self, other: &Self) -> Self {
        let mut m = *self;
        m |= *other;
        m
    }

    /// The cells in both sets.
    #[inline(always)]
    pub fn and(&self, other: &Self) -> Self {
        let mut m = *self;
        m &= *other;
        m
    }

    /// The cells of `self` not in `other`.
    #[inline(always)]
    pub fn and_not(&self, other: &Self) -> Self {
        BlockMask(std::array::from_fn(|w| self.0[w] & !other.0[w]))
    }

    /// Whether the sets share a cell.
    #[inline]
    pub fn intersects(&self, other: &Self) -> bool {
        !self.and(other).is_empty()
    }

    /// The cells of the set in increasing index order.
    #[inline]
    pub fn iter(&self) -> Bits {
        Bits { words: self.0, w: 0, bits: self.0[0] }
    }

    /// The cells of the set in increasing index order, each with its [`BlockMask::rank`] in
    /// `among` (a dense array of `among`'s values, updated at `self`'s cells): the count
    /// below is carried word to word, not recounted per cell.
    #[inline]
    pub fn iter_ranked(&self, among: &BlockMask) -> RankedBits {
        RankedBits { bits: self.iter(), among: among.0, below: 0 }
    }
}

impl std::ops::BitOrAssign for BlockMask {
    #[inline(always)]
    fn bitor_assign(&mut self, rhs: Self) {
        for (a, b) in self.0.iter_mut().zip(rhs.0) {
            *a |= b;
        }
    }
}

impl std::ops::BitOr for BlockMask {
    type Output = Self;
    #[inline(always)]
    fn bitor(self, rhs: Self) -> Self {
        self.union(&rhs)
    }
}

impl std::ops::BitAndAssign for BlockMask {
    #[inline(always)]
    fn bitand_assign(&mut self, rhs: Self) {
        for (a, b) in self.0.iter_mut().zip(rhs.0) {
            *a &= b;
        }
    }
}

impl std::ops::BitAnd for BlockMask {
    type Output = Self;
    #[inline(always)]
    fn bitand(self, rhs: Self) -> Self {
        self.and(&rhs)
    }
}

impl IntoIterator for &BlockMask {
    type Item = usize;
    type IntoIter = Bits;
    #[inline]
    fn into_iter(self) -> Bits {
        self.iter()
    }
}

impl FromIterator<usize> for BlockMask {
    fn from_iter<I: IntoIterator<Item = usize>>(bits: I) -> Self {
        let mut m = Self::EMPTY;
        bits.into_iter().for_each(|b| m.set(b));
        m
    }
}

/// The cells of a [`BlockMask`] in increasing index order ([`BlockMask::iter`]).
#[derive(Debug, Clone)]
pub struct Bits {
    words: [u64; BLOCK_WORDS],
    /// The word being taken apart, and its bits not yet handed out.
    w: usize,
    bits: u64,
}

impl Iterator for Bits {
    type Item = usize;

    #[inline(always)]
    fn next(&mut self) -> Option<usize> {
        while self.bits == 0 {
            self.w += 1;
            self.bits = *self.words.get(self.w)?;
        }
        let i = self.bits.trailing_zeros() as usize;
        self.bits &= self.bits - 1;
        Some(self.w * 64 + i)
    }

    /// The loops over words and bits written out: what `for_each` and the other internal
    /// iterations run, as tight as the hand-written loops were.
    #[inline(always)]
    fn fold<B, F: FnMut(B, usize) -> B>(self, init: B, mut f: F) -> B {
        let mut acc = init;
        let (start, mut bits) = (self.w, self.bits);
        for w in start..BLOCK_WORDS {
            if w != start {
                bits = self.words[w];
            }
            while bits != 0 {
                let i = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                acc = f(acc, w * 64 + i);
            }
        }
        acc
    }
}

impl std::iter::FusedIterator for Bits {}

/// The cells of a [`BlockMask`] with their ranks in another ([`BlockMask::iter_ranked`]).
#[derive(Debug, Clone)]
pub struct RankedBits {
    bits: Bits,
    among: [u64; BLOCK_WORDS],
    /// `among`'s cells in the words below the current one.
    below: usize,
}

impl Iterator for RankedBits {
    type Item = (usize, usize);

    #[inline(always)]
    fn next(&mut self) -> Option<(usize, usize)> {
        let b = &mut self.bits;
        while b.bits == 0 {
            self.below += self.among.get(b.w)?.count_ones() as usize;
            b.w += 1;
            b.bits = *b.words.get(b.w)?;
        }
        let i = b.bits.trailing_zeros();
        b.bits &= b.bits - 1;
        let word = self.among.get(b.w).copied().unwrap_or(0);
        Some((b.w * 64 + i as usize, self.below + (word & ((1u64 << i) - 1)).count_ones() as usize))
    }

    /// As [`Bits::fold`], the rank carried in a register.
    #[inline(always)]
    fn fold<B, F: FnMut(B, (usize, usize)) -> B>(self, init: B, mut f: F) -> B {
        let mut acc = init;
        let (start, mut bits, mut below) = (self.bits.w, self.bits.bits, self.below);
        for w in start..BLOCK_WORDS {
            if w != start {
                bits = self.bits.words[w];
            }
            let among = self.among[w];
            while bits != 0 {
                let i = bits.trailing_zeros();
                bits &= bits - 1;
                acc = f(
                    acc,
                    (
                        w * 64 + i as usize,
                        below + (among & ((1u64 << i) - 1)).count_ones() as usize,
                    ),
                );
            }
            below += among.count_ones() as usize;
        }
        acc
    }
}

impl std::iter::FusedIterator for RankedBits {}

/// Bits 0..3 spread to bits 0, 3, 6: the local Morton index within a block, per axis.
const SPREAD8: [usize; 8] = [0, 1, 8, 9, 64, 65, 72, 73];

/// The local Morton index of the cell at block-local coordinates `l` (each 0..8).
#[inline(always)]
pub fn local_bit(l: [i32; 3]) -> usize {
    // `& 7` is a no-op for callers' values; it lets the compiler drop bounds checks.
    SPREAD8[(l[0] & 7) as usize]
        | SPREAD8[(l[1] & 7) as usize] << 1
        | SPREAD8[(l[2] & 7) as usize] << 2
}

/// A key's coordinates within its block. `KEY_MIN` is a multiple of 8, so the low 3 bits
/// of a key are those of its unsigned form.
#[inline(always)]
pub fn local(key: CellKey) -> [i32; 3] {
    [key.x & 7, key.y & 7, key.z & 7]
}

/// Bits per axis of a [`packed_cell`].
pub const PACKED_AXIS_BITS: u32 = 21;

/// A key as one integer: its unsigned coordinates, 21 bits each (x lowest). One step along
/// an axis adds ±1 shifted to that axis's field, as long as the key stays in the extent.
#[inline(always)]
pub fn packed_cell(key: CellKey) -> u64 {
    let [ux, uy, uz] = key.unsigned().map(u64::from);
    ux | uy << PACKED_AXIS_BITS | uz << (2 * PACKED_AXIS_BITS)
}

/// [`packed_cell`] with the in-block bits cleared: the low `BLOCK_LEVEL` bits of each field.
pub const PACKED_BLOCK_MASK: u64 = {
    let low = (1u64 << BLOCK_LEVEL) - 1;
    !(low | low << PACKED_AXIS_BITS | low << (2 * PACKED_AXIS_BITS))
};

/// The block holding `key` as one integer, [`packed_cell`] of its first cell (cheaper than
/// its Morton code, for lookups).
#[inline(always)]
pub fn packed_block(key: CellKey) -> u64 {
    packed_cell(key) & PACKED_BLOCK_MASK
}

/// The first cell of the block [`packed_block`] packed.
#[inline(always)]
pub fn unpack_block(packed: u64) -> CellKey {
    let field = (1u64 << PACKED_AXIS_BITS) - 1;
    let u = |shift: u32| ((packed >> shift) & field) as u32;
    CellKey::from_unsigned([u(0), u(PACKED_AXIS_BITS), u(2 * PACKED_AXIS_BITS)])
}

/// The Morton code of the block holding `key`.
#[inline(always)]
pub fn block_code(key: CellKey) -> u64 {
    key.morton() >> (3 * BLOCK_LEVEL)
}

/// The local linear index `x | y << 3 | z << 6` of a [`packed_cell`].
#[inline(always)]
pub(crate) fn packed_linear(p: u64) -> u64 {
    (p & 7) | (p >> (PACKED_AXIS_BITS - 3) & 0o70) | (p >> (2 * PACKED_AXIS_BITS - 6) & 0o700)
}

/// Local Morton index by local linear index `x | y << 3 | z << 6`.
pub(crate) const LINEAR_TO_BIT: [u16; BLOCK_CELLS] = {
    const fn s(v: usize) -> usize {
        (v & 1) | (v & 2) << 2 | (v & 4) << 4
    }
    let mut t = [0u16; BLOCK_CELLS];
    let mut i = 0;
    while i < BLOCK_CELLS {
        t[i] = (s(i & 7) | s(i >> 3 & 7) << 1 | s(i >> 6 & 7) << 2) as u16;
        i += 1;
    }
    t
};

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The model: one bool per cell.
    fn model(bits: &[usize]) -> [bool; BLOCK_CELLS] {
        let mut m = [false; BLOCK_CELLS];
        bits.iter().for_each(|&b| m[b] = true);
        m
    }

    fn mask(bits: &[usize]) -> BlockMask {
        bits.iter().copied().collect()
    }

    fn cells() -> impl Strategy<Value = Vec<usize>> {
        // Sparse, dense and whole-word sets alike.
        prop_oneof![
            prop::collection::vec(0..BLOCK_CELLS, 0..12),
            prop::collection::vec(0..BLOCK_CELLS, 0..600),
            (0..BLOCK_WORDS, 0..BLOCK_WORDS)
                .prop_map(|(a, b)| (64 * a.min(b)..64 * a.max(b)).collect()),
        ]
    }

    proptest! {
        #[test]
        fn masks_agree_with_a_bool_per_cell(a in cells(), b in cells()) {
            let (ma, mb) = (mask(&a), mask(&b));
            let (xa, xb) = (model(&a), model(&b));
            let set = |f: &dyn Fn(usize) -> bool| (0..BLOCK_CELLS).filter(|&i| f(i)).collect::<Vec<_>>();
            prop_assert_eq!(ma.iter().collect::<Vec<_>>(), set(&|i| xa[i]));
            prop_assert_eq!(ma.count(), xa.iter().filter(|&&x| x).count());
            prop_assert_eq!(ma.is_empty(), !xa.contains(&true));
            let mut below = 0;
            for (i, &x) in xa.iter().enumerate() {
                prop_assert_eq!(ma.contains(i), x);
                prop_assert_eq!(ma.rank(i), below);
                below += x as usize;
            }
            prop_assert_eq!(ma.union(&mb).iter().collect::<Vec<_>>(), set(&|i| xa[i] || xb[i]));
            prop_assert_eq!(ma | mb, ma.union(&mb));
            prop_assert_eq!(ma.and(&mb).iter().collect::<Vec<_>>(), set(&|i| xa[i] && xb[i]));
            prop_assert_eq!(ma & mb, ma.and(&mb));
            prop_assert_eq!(ma.and_not(&mb).iter().collect::<Vec<_>>(), set(&|i| xa[i] && !xb[i]));
            prop_assert_eq!(ma.intersects(&mb), (0..BLOCK_CELLS).any(|i| xa[i] && xb[i]));
            prop_assert_eq!(BlockMask::from_words(*ma.words()), ma);
            let ranked: Vec<_> = ma.iter().map(|i| (i, mb.rank(i))).collect();
            prop_assert_eq!(ma.iter_ranked(&mb).collect::<Vec<_>>(), ranked.clone());
            // `for_each` runs the folds, `collect` the `next`s; also from midway.
            let (mut bits, mut with_ranks) = (Vec::new(), Vec::new());
            ma.iter().for_each(|i| bits.push(i));
            ma.iter_ranked(&mb).for_each(|p| with_ranks.push(p));
            prop_assert_eq!(&bits, &set(&|i| xa[i]));
            prop_assert_eq!(&with_ranks, &ranked);
            let (mut it, mut rit) = (ma.iter(), ma.iter_ranked(&mb));
            let (first, rfirst) = (it.next(), rit.next());
            let mut rest = Vec::new();
            it.for_each(|i| rest.push(i));
            prop_assert_eq!(first.into_iter().chain(rest).collect::<Vec<_>>(), bits);
            let mut rrest = Vec::new();
            rit.for_each(|p| rrest.push(p));
            prop_assert_eq!(rfirst.into_iter().chain(rrest).collect::<Vec<_>>(), ranked);
        }
    }

    #[test]
    fn words_are_the_file_layout() {
        let mut m = BlockMask::new();
        m.set(0);
        m.set(65);
        m.set(511);
        assert_eq!(m.words(), &[1, 2, 0, 0, 0, 0, 0, 1 << 63]);
        m.words_mut()[3] = u64::MAX;
        assert_eq!(m.count(), 67);
        assert_eq!(BlockMask::single(130), BlockMask::from_words([0, 0, 4, 0, 0, 0, 0, 0]));
        assert_eq!(BlockMask::FULL.count(), BLOCK_CELLS);
        assert_eq!(BlockMask::FULL.iter().count(), BLOCK_CELLS);
        assert_eq!(BlockMask::EMPTY.iter().next(), None);
    }

    #[test]
    fn local_bits_are_the_low_morton_bits() {
        for k in [CellKey::new(0, 0, 0), CellKey::new(-3, 17, 1029), CellKey::new(-1048576, 5, -9)]
        {
            assert_eq!(local_bit(local(k)) as u64, k.morton() & (BLOCK_CELLS as u64 - 1));
            let l = local(k);
            let linear = (l[0] | l[1] << 3 | l[2] << 6) as usize;
            assert_eq!(LINEAR_TO_BIT[linear] as usize, local_bit(l));
            assert_eq!(packed_linear(packed_cell(k)), linear as u64);
            assert_eq!(block_code(k), k.morton() >> 9);
            assert_eq!(packed_block(unpack_block(packed_block(k))), packed_block(k));
            assert_eq!(unpack_block(packed_block(k)).morton(), k.morton() & !511);
        }
    }
}
