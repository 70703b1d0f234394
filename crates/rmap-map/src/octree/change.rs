//! The three kinds of change a batch applies to a block: a scan's, a map file's, one cell's.

use super::build::{BuiltBlock, build_cells, build_fresh_scan};
use super::{BLOCK_CELLS, BlockMask, UNKNOWN, Update, UpdateBlock};

/// What one batch does to the cells of one 8³ block.
pub(super) trait BlockChange: Sync {
    /// The block's Morton code (its cells' codes shifted right by 9).
    fn code(&self) -> u64;
    /// The cells it changes (local Morton index).
    fn touched(&self) -> BlockMask;
    /// The new value of cell `bit`, touched, whose value is `old`.
    fn value(&self, bit: usize, old: Option<f32>) -> f32;
    /// Whether a cell of `cells` (a subset of `touched`) would change if it held `v` (a
    /// pruned node's value).
    fn changes(&self, cells: &BlockMask, v: f32) -> bool {
        cells.iter().any(|b| self.value(b, Some(v)) != v)
    }
    /// The brick of this change applied to a block whose cells are all unknown.
    fn build_fresh(&self, threshold: f32) -> BuiltBlock {
        build_from_unknown(self, threshold)
    }
    /// Update the cells `byte` of the 8 `leaves` below depth-20 node `j` of depth-19 node `w`
    /// (cells `64 w + 8 j ..`) by [`BlockChange::value`]; returns the change in known cells
    /// and in known cells at or above `threshold`.
    #[inline]
    fn apply8(
        &self,
        w: usize,
        j: usize,
        byte: u64,
        leaves: &mut [f32; 8],
        threshold: f32,
    ) -> Counts {
        update_leaves(byte, leaves, threshold, |k, old| {
            self.value(w * 64 + j * 8 + k, if old.is_nan() { None } else { Some(old) })
        })
    }
}

/// Set the leaves `byte` of `leaves` to `new(k, old value)` (NaN unknown); returns the
/// change in known cells and in known cells at or above `threshold`.
#[inline(always)]
fn update_leaves(
    byte: u64,
    leaves: &mut [f32; 8],
    threshold: f32,
    new: impl Fn(usize, f32) -> f32,
) -> Counts {
    let mut counts = Counts::default();
    let mut b = byte;
    while b != 0 {
        let k = b.trailing_zeros() as usize;
        b &= b - 1;
        let old = leaves[k];
        let value = new(k, old);
        leaves[k] = value;
        counts.add(old, value, threshold);
    }
    counts
}

/// Changes in a brick's counts of known cells, and of known cells at or above a threshold.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Counts {
    pub(super) known: isize,
    pub(super) at_least: isize,
}

impl Counts {
    /// A cell went from `old` to `new` (NaN unknown; NaN compares below any threshold).
    #[inline(always)]
    fn add(&mut self, old: f32, new: f32, threshold: f32) {
        self.known += !new.is_nan() as isize - !old.is_nan() as isize;
        self.at_least += (new >= threshold) as isize - (old >= threshold) as isize;
    }
}

/// [`BlockChange::build_fresh`] from each touched cell's new value.
fn build_from_unknown(change: &(impl BlockChange + ?Sized), threshold: f32) -> BuiltBlock {
    let touched = change.touched();
    let mut values = [0.0; BLOCK_CELLS];
    let mut n = 0;
    for b in touched.iter() {
        values[n] = change.value(b, None);
        n += 1;
    }
    build_cells(&touched, &values[..n], threshold)
}

/// A scan's update of one block: `hit` for occupied cells, `miss` for free ones.
pub(super) struct ScanChange<'a> {
    pub(super) block: &'a UpdateBlock,
    pub(super) hit: &'a Update,
    pub(super) miss: &'a Update,
}

impl BlockChange for ScanChange<'_> {
    fn code(&self) -> u64 {
        self.block.code
    }

    fn touched(&self) -> BlockMask {
        self.block.free | self.block.occupied
    }

    #[inline(always)]
    fn value(&self, bit: usize, old: Option<f32>) -> f32 {
        if self.block.occupied.contains(bit) { self.hit.apply(old) } else { self.miss.apply(old) }
    }

    fn changes(&self, cells: &BlockMask, v: f32) -> bool {
        let (free, occupied) =
            (cells.intersects(&self.block.free), cells.intersects(&self.block.occupied));
        (free && self.miss.apply(Some(v)) != v) || (occupied && self.hit.apply(Some(v)) != v)
    }

    #[inline(always)]
    fn apply8(
        &self,
        w: usize,
        j: usize,
        byte: u64,
        leaves: &mut [f32; 8],
        threshold: f32,
    ) -> Counts {
        let ob = (self.block.occupied.words()[w] >> (8 * j)) & 0xff;
        let (hit, miss) = (*self.hit, *self.miss);
        update_leaves(byte, leaves, threshold, |k, old| {
            // The update picked by a select: which cells of a byte are occupied follows the
            // scan, which no predictor learns (`Update::apply` clamps with selects too). (All
            // 8 leaves at once, as selects, took as long: 3DTK scans 0.0758 s against
            // 0.0756 s, 9 rounds.)
            let occupied = (ob >> k) & 1 != 0;
            let update = Update {
                delta: if occupied { hit.delta } else { miss.delta },
                min: if occupied { hit.min } else { miss.min },
                max: if occupied { hit.max } else { miss.max },
            };
            update.apply((!old.is_nan()).then_some(old))
        })
    }

    #[inline(always)]
    fn build_fresh(&self, threshold: f32) -> BuiltBlock {
        // From unknown every occupied cell becomes one value and every free one another.
        let (hit, miss) = (self.hit.apply(None), self.miss.apply(None));
        let (free, occupied) = (&self.block.free, &self.block.occupied);
        build_fresh_scan(free, occupied, hit, miss, threshold)
            .unwrap_or_else(|| build_from_unknown(self, threshold))
    }
}

/// Cells of one block set to given values (`values` in local Morton order).
pub(super) struct SetChange<'a> {
    pub(super) code: u64,
    pub(super) touched: BlockMask,
    pub(super) values: &'a [f32],
}

impl BlockChange for SetChange<'_> {
    fn code(&self) -> u64 {
        self.code
    }

    fn touched(&self) -> BlockMask {
        self.touched
    }

    #[inline]
    fn value(&self, bit: usize, _old: Option<f32>) -> f32 {
        // The rank of `bit` among the touched cells indexes `values`.
        self.values.get(self.touched.rank(bit)).copied().unwrap_or(UNKNOWN)
    }
}

/// One cell changed by a function of its value.
pub(super) struct CellChange<F> {
    pub(super) code: u64,
    pub(super) bit: usize,
    pub(super) f: F,
}

impl<F: Fn(Option<f32>) -> f32 + Sync> BlockChange for CellChange<F> {
    fn code(&self) -> u64 {
        self.code
    }

    fn touched(&self) -> BlockMask {
        BlockMask::single(self.bit)
    }

    fn value(&self, _bit: usize, old: Option<f32>) -> f32 {
        (self.f)(old)
    }
}
