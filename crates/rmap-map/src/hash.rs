//! The `hash` backend: a hash table of cells.
//!
//! Two layouts are kept so that the benchmark can compare them:
//! [`PlainHash`] (one entry per cell, keyed by Morton code) and [`BlockHash`]
//! (8×8×8 blocks per entry, each a presence mask and a dense array of its known
//! cells' values). Rays update long runs of neighbouring cells; with blocks, a
//! scan's update costs one lookup per block instead of one per cell.

use rmap_geom::CellKey;

use crate::hashing::U64Map;
use crate::model::Update;
use crate::par::for_each_disjoint;

use crate::scan::{BLOCK_CELLS, BLOCK_LEVEL, BlockMask, ScanUpdate, UpdateBlock};
use crate::store::{CellBlock, OccupancyStore};

/// One entry per cell: `HashMap<morton, log-odds>`.
#[derive(Debug, Default, Clone)]
pub struct PlainHash {
    cells: U64Map<f32>,
}

impl PlainHash {
    /// An empty table.
    pub fn new() -> Self {
        Self::default()
    }
}

impl OccupancyStore for PlainHash {
    fn name(&self) -> &'static str {
        "hash"
    }

    fn get(&self, key: CellKey) -> Option<f32> {
        self.cells.get(&key.morton()).copied()
    }

    fn set(&mut self, key: CellKey, value: f32) {
        self.cells.insert(key.morton(), value);
    }

    fn update(&mut self, key: CellKey, update: &Update) -> f32 {
        let e = self.cells.entry(key.morton());
        match e {
            std::collections::hash_map::Entry::Occupied(mut o) => {
                let v = update.apply(Some(*o.get()));
                o.insert(v);
                v
            }
            std::collections::hash_map::Entry::Vacant(vac) => *vac.insert(update.apply(None)),
        }
    }

    fn for_each_cell(&self, visit: &mut dyn FnMut(CellKey, f32)) {
        for (&m, &v) in &self.cells {
            visit(CellKey::from_morton(m), v);
        }
    }

    fn len(&self) -> usize {
        self.cells.len()
    }

    fn memory_bytes(&self) -> usize {
        // hashbrown: one (key, value) slot plus one control byte per bucket.
        let buckets = if self.cells.capacity() == 0 {
            0
        } else {
            (self.cells.capacity() * 8 / 7).next_power_of_two()
        };
        std::mem::size_of::<Self>() + buckets * (std::mem::size_of::<(u64, f32)>() + 1)
    }
}

/// A block of 8³ cells: which are known, and their values in local-index order.
#[derive(Debug, Clone, Default)]
struct Block {
    known: BlockMask,
    values: Vec<f32>,
}

impl Block {
    /// Make every cell of `add` known (new ones NaN, recognised as unknown by the caller),
    /// keeping values; returns the change in `values`' capacity. The values move up in
    /// place, from the last word down (a cell's new position is never below its old one),
    /// and a word whose cells are all known already moves as one slice.
    #[inline(always)]
    fn grow(&mut self, add: &BlockMask) -> isize {
        let new_known = self.known | *add;
        if new_known == self.known {
            return 0;
        }
        let capacity = self.values.capacity();
        let total = new_known.count();
        if self.values.is_empty() {
            // A new block (most blocks of a scan that maps new ground): all cells new.
            self.known = new_known;
            self.values = vec![f32::NAN; total];
            return self.values.capacity() as isize - capacity as isize;
        }
        let (mut src, mut dst) = (self.values.len(), total);
        // Exactly the cells known: the table stays as compact as it was.
        self.values.reserve_exact(total - src);
        self.values.resize(total, f32::NAN);
        for (&old, &new) in self.known.words().iter().zip(new_known.words()).rev() {
            let n_old = old.count_ones() as usize;
            src -= n_old;
            dst -= new.count_ones() as usize;
            if old == new {
                if src != dst {
                    self.values.copy_within(src..src + n_old, dst);
                }
                continue;
            }
            let (mut s, mut d) = (src + n_old, dst + new.count_ones() as usize);
            let mut bits = new;
            while bits != 0 {
                let i = 63 - bits.leading_zeros();
                bits &= !(1u64 << i);
                d -= 1;
                let v = if old >> i & 1 == 1 {
                    s -= 1;
                    self.values[s]
                } else {
                    f32::NAN
                };
                self.values[d] = v;
            }
        }
        self.known = new_known;
        self.values.capacity() as isize - capacity as isize
    }
}

/// What an update did to a block, for the table's running totals.
#[derive(Debug, Clone, Copy, Default)]
struct BlockDelta {
    /// Cells made known.
    added: usize,
    /// Change in the cells at or above the tracked threshold.
    at_least: isize,
    /// Change in the capacity of the block's values.
    capacity: isize,
}

/// `count_split` at one threshold, kept up to date cell by cell (see
/// [`OccupancyStore::track_threshold`]).
#[derive(Debug, Clone, Copy)]
struct Tracked {
    threshold: f32,
    at_least: usize,
}

/// Whether `v` (a cell's value, `None` when unknown) counts at or above `threshold`.
#[inline]
fn at_least(v: Option<f32>, threshold: f32) -> isize {
    v.is_some_and(|v| v >= threshold) as isize
}

/// Spatially blocked hash table: block Morton code → a block in a slab.
///
/// The slab (rather than blocks stored in the map) lets a scan's update run on all cores:
/// each update block's store block is found or added first, then distinct blocks are
/// updated in parallel.
///
/// Its counts and bytes are running totals, so the per-scan metrics row costs no walk of
/// the table.
#[derive(Debug, Default)]
pub struct BlockHash {
    index: U64Map<u32>,
    blocks: Vec<(u64, Block)>,
    len: usize,
    /// The capacity of every block's `values`, summed.
    values_capacity: usize,
    tracked: Option<Tracked>,
}

impl Clone for BlockHash {
    fn clone(&self) -> Self {
        let blocks = self.blocks.clone();
        // A cloned `Vec` has its own capacity.
        let values_capacity = blocks.iter().map(|b| b.1.values.capacity()).sum();
        BlockHash {
            index: self.index.clone(),
            blocks,
            len: self.len,
            values_capacity,
            tracked: self.tracked,
        }
    }
}

impl BlockHash {
    /// An empty table.
    pub fn new() -> Self {
        Self::default()
    }

    #[inline]
    fn split(key: CellKey) -> (u64, usize) {
        let m = key.morton();
        (m >> (3 * BLOCK_LEVEL), (m as usize) & (BLOCK_CELLS - 1))
    }

    fn block(&self, code: u64) -> Option<&Block> {
        let &i = self.index.get(&code)?;
        self.blocks.get(i as usize).map(|b| &b.1)
    }

    /// The slab index of block `code`, added empty if new.
    fn block_index(&mut self, code: u64) -> usize {
        let next = self.blocks.len() as u32;
        let i = *self.index.entry(code).or_insert(next);
        if i == next {
            self.blocks.push((code, Block::default()));
        }
        i as usize
    }
}

impl Block {
    /// Apply one scan's update to this block; `threshold` is the tracked one (NaN: none).
    /// Only the touched cells are visited, a word of the masks at a time. A cell's position
    /// among the values is its rank among the known cells; counting it per cell was a third
    /// of the update (`count_ones` is a dozen instructions without the `popcnt` extension),
    /// so where every known cell of a word is touched (every word of a new block) the
    /// positions are taken in order, and where most are, the known cells are walked.
    ///
    /// Always inlined, with [`Block::grow`], so that [`kernel`]'s `popcnt` clone compiles
    /// the whole update (every `count_ones`) with the feature.
    #[inline(always)]
    fn apply(
        &mut self,
        ub: &UpdateBlock,
        hit: &Update,
        miss: &Update,
        threshold: f32,
    ) -> BlockDelta {
        let before = self.values.len();
        let touched = ub.free | ub.occupied;
        let capacity = self.grow(&touched);
        let mut change = 0isize;
        let mut below = 0usize;
        let words = touched.words().iter().zip(self.known.words()).zip(ub.occupied.words());
        for ((&touched, &known), &occupied) in words {
            let n = known.count_ones() as usize;
            // `grow` made every touched cell known: the word's values are `below..below + n`.
            let Some(values) = self.values.get_mut(below..below + n) else { break };
            below += n;
            if touched == 0 {
                continue;
            }
            if touched == known && occupied == 0 {
                values.iter_mut().for_each(|v| update_cell(v, miss, threshold, &mut change));
            } else if touched == known || n <= 2 * touched.count_ones() as usize {
                // The known cells in order, updating the touched ones.
                let mut bits = known;
                for v in values.iter_mut() {
                    let i = bits.trailing_zeros();
                    bits &= bits - 1;
                    if touched >> i & 1 == 1 {
                        let u = if occupied >> i & 1 == 1 { hit } else { miss };
                        update_cell(v, u, threshold, &mut change);
                    }
                }
            } else {
                let mut bits = touched;
                while bits != 0 {
                    let i = bits.trailing_zeros();
                    bits &= bits - 1;
                    let u = if occupied >> i & 1 == 1 { hit } else { miss };
                    let r = (known & ((1u64 << i) - 1)).count_ones() as usize;
                    if let Some(v) = values.get_mut(r) {
                        update_cell(v, u, threshold, &mut change);
                    }
                }
            }
        }
        BlockDelta { added: self.values.len() - before, at_least: change, capacity }
    }
}

/// Update one cell's value (NaN: unknown) and the change in the cells at or above
/// `threshold` (NaN compares false: an unknown cell, or no threshold, counts nowhere).
#[inline(always)]
fn update_cell(v: &mut f32, u: &Update, threshold: f32, change: &mut isize) {
    let old = *v;
    let new = u.apply((!old.is_nan()).then_some(old));
    *change += (new >= threshold) as isize - (old >= threshold) as isize;
    *v = new;
}

impl BlockHash {
    fn threshold(&self) -> f32 {
        self.tracked.map_or(f32::NAN, |t| t.threshold)
    }

    /// Fold a block's delta into the running totals.
    fn account(&mut self, d: BlockDelta) {
        self.len += d.added;
        self.values_capacity = self.values_capacity.saturating_add_signed(d.capacity);
        if let Some(t) = &mut self.tracked {
            t.at_least = t.at_least.saturating_add_signed(d.at_least);
        }
    }

    /// [`OccupancyStore::apply_scan`] with the blocks updated by `kernel`'s compilation.
    fn apply_scan_with(
        &mut self,
        kernel: kernel::Kernel,
        scan: &ScanUpdate,
        hit: &Update,
        miss: &Update,
    ) {
        // Room for every block of the scan being new: growing the slab and the index
        // block by block copied them over and over (8 % of a 0.05 m frame).
        self.index.reserve(scan.blocks().len());
        self.blocks.reserve(scan.blocks().len());
        let mut jobs: Vec<(usize, &UpdateBlock)> =
            scan.blocks().iter().map(|ub| (self.block_index(ub.code), ub)).collect();
        jobs.sort_unstable_by_key(|j| j.0);
        let threshold = self.threshold();
        let deltas = for_each_disjoint(&mut self.blocks, &jobs, &|(_, b), ub| {
            kernel.apply(b, ub, hit, miss, threshold)
        });
        for d in deltas {
            self.account(d);
        }
    }

    /// `count_split` by a walk of every value.
    fn count_walked(&self, threshold: f32) -> usize {
        self.blocks.iter().map(|(_, b)| b.values.iter().filter(|&&v| v >= threshold).count()).sum()
    }
}

impl OccupancyStore for BlockHash {
    fn name(&self) -> &'static str {
        "hash"
    }

    fn get(&self, key: CellKey) -> Option<f32> {
        let (code, bit) = Self::split(key);
        let b = self.block(code)?;
        if b.known.contains(bit) { b.values.get(b.known.rank(bit)).copied() } else { None }
    }

    fn set(&mut self, key: CellKey, value: f32) {
        let (code, bit) = Self::split(key);
        let i = self.block_index(code);
        let threshold = self.threshold();
        let Some((_, b)) = self.blocks.get_mut(i) else { return };
        let mut d = BlockDelta::default();
        if !b.known.contains(bit) {
            d.capacity = b.grow(&BlockMask::single(bit));
            d.added = 1;
        }
        let r = b.known.rank(bit);
        if let Some(v) = b.values.get_mut(r) {
            let old = if v.is_nan() { None } else { Some(*v) };
            *v = value;
            d.at_least = at_least(Some(value), threshold) - at_least(old, threshold);
        }
        self.account(d);
    }

    fn update(&mut self, key: CellKey, update: &Update) -> f32 {
        let v = update.apply(self.get(key));
        self.set(key, v);
        v
    }

    fn apply_scan(&mut self, scan: &ScanUpdate, hit: &Update, miss: &Update) {
        self.apply_scan_with(kernel::Kernel::detect(), scan, hit, miss);
    }

    fn set_blocks(&mut self, blocks: Vec<CellBlock>) {
        self.index.reserve(blocks.len());
        self.blocks.reserve(blocks.len());
        for cb in blocks {
            let n = cb.values.len();
            if n != cb.known.count() {
                continue;
            }
            let i = self.block_index(cb.code);
            let Some((_, b)) = self.blocks.get_mut(i) else { continue };
            if b.values.is_empty() {
                // A new block (loading a map): the file's block is the table's block.
                let threshold = self.tracked.map_or(f32::NAN, |t| t.threshold);
                let d = BlockDelta {
                    added: n,
                    at_least: cb.values.iter().filter(|&&v| v >= threshold).count() as isize,
                    capacity: cb.values.capacity() as isize - b.values.capacity() as isize,
                };
                *b = Block { known: cb.known, values: cb.values };
                self.account(d);
            } else {
                for (r, bit) in cb.known.iter().enumerate() {
                    let m = cb.code << (3 * BLOCK_LEVEL) | bit as u64;
                    self.set(CellKey::from_morton(m), cb.values[r]);
                }
            }
        }
    }

    fn for_each_block(&self, visit: &mut dyn FnMut(u64, &BlockMask, &[f32])) {
        let mut order: Vec<u32> = (0..self.blocks.len() as u32).collect();
        order.sort_unstable_by_key(|&i| self.blocks[i as usize].0);
        for i in order {
            let (code, b) = &self.blocks[i as usize];
            if !b.values.is_empty() {
                visit(*code, &b.known, &b.values);
            }
        }
    }

    fn for_each_cell(&self, visit: &mut dyn FnMut(CellKey, f32)) {
        for &(code, ref b) in &self.blocks {
            for (bit, &v) in b.known.iter().zip(&b.values) {
                visit(CellKey::from_morton(code << (3 * BLOCK_LEVEL) | bit as u64), v);
            }
        }
    }

    fn len(&self) -> usize {
        self.len
    }

    fn track_threshold(&mut self, threshold: f32) {
        let at_least = self.count_walked(threshold);
        self.tracked = Some(Tracked { threshold, at_least });
    }

    fn count_split(&self, threshold: f32) -> (usize, usize) {
        let at_least = match self.tracked {
            Some(t) if t.threshold == threshold => t.at_least,
            // Values only: no key is rebuilt.
            _ => self.count_walked(threshold),
        };
        (at_least, self.len - at_least)
    }

    fn memory_bytes(&self) -> usize {
        let buckets = if self.index.capacity() == 0 {
            0
        } else {
            (self.index.capacity() * 8 / 7).next_power_of_two()
        };
        std::mem::size_of::<Self>()
            + buckets * (std::mem::size_of::<(u64, u32)>() + 1)
            + self.blocks.capacity() * std::mem::size_of::<(u64, Block)>()
            + self.values_capacity * std::mem::size_of::<f32>()
    }
}

/// [`Block::apply`] compiled twice: as is, for any x86-64 (whose baseline has no `popcnt`, so
/// `count_ones` is a dozen instructions), and with `popcnt` enabled, chosen at run time.
mod kernel {
    #![allow(unsafe_code)] // calling a `#[target_feature]` function once the feature is detected

    use super::{Block, BlockDelta, Update, UpdateBlock};

    /// Which compilation of [`Block::apply`] runs. Only [`Kernel::detect`] makes one that
    /// asks for `popcnt`, so holding it proves the CPU has the instruction.
    #[derive(Debug, Clone, Copy)]
    pub(super) struct Kernel {
        popcnt: bool,
    }

    impl Kernel {
        /// The portable compilation, whatever the CPU (the fallback, and the tests' reference).
        #[cfg_attr(not(test), allow(dead_code))]
        pub(super) const PORTABLE: Kernel = Kernel { popcnt: false };

        /// The fastest compilation this CPU runs (std caches the CPUID query, so this is one
        /// atomic load).
        #[inline]
        pub(super) fn detect() -> Kernel {
            #[cfg(target_arch = "x86_64")]
            let popcnt = std::arch::is_x86_feature_detected!("popcnt");
            #[cfg(not(target_arch = "x86_64"))]
            let popcnt = false;
            Kernel { popcnt }
        }

        /// Whether this is the `popcnt` compilation.
        #[cfg_attr(not(test), allow(dead_code))]
        pub(super) fn has_popcnt(self) -> bool {
            self.popcnt
        }

        /// `block.apply(...)` in this compilation.
        #[inline(always)]
        pub(super) fn apply(
            self,
            block: &mut Block,
            ub: &UpdateBlock,
            hit: &Update,
            miss: &Update,
            threshold: f32,
        ) -> BlockDelta {
            #[cfg(target_arch = "x86_64")]
            if self.popcnt {
                // SAFETY: `popcnt` is true only in a `Kernel` from `detect`, which found the
                // CPU has the instruction.
                return unsafe { apply_popcnt(block, ub, hit, miss, threshold) };
            }
            #[cfg(not(target_arch = "x86_64"))]
            let _ = self.popcnt;
            block.apply(ub, hit, miss, threshold)
        }
    }

    /// [`Block::apply`] (inlined whole) with `popcnt`: `count_ones` is one instruction.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "popcnt")]
    fn apply_popcnt(
        block: &mut Block,
        ub: &UpdateBlock,
        hit: &Update,
        miss: &Update,
        threshold: f32,
    ) -> BlockDelta {
        block.apply(ub, hit, miss, threshold)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plain_hash_conforms() {
        crate::testkit::conformance(PlainHash::new);
    }

    #[test]
    fn block_hash_conforms() {
        crate::testkit::conformance(BlockHash::new);
    }

    #[test]
    fn block_hash_tracking_a_threshold_conforms() {
        crate::testkit::conformance_tracking(BlockHash::new);
    }

    /// Scans whose words have all, most and few of their known cells touched, in blocks
    /// partly known already: every path of `Block::apply`.
    fn scans_of_every_density() -> Vec<ScanUpdate> {
        let mut rng = crate::testkit::Rng::new(11);
        (0..15)
            .map(|round| {
                let one_in = [1, 2, 3, 16, 64][round % 5];
                let (mut free, mut occupied) = (Vec::new(), Vec::new());
                for x in 0..16 {
                    for y in 0..16 {
                        for z in 0..8 {
                            if rng.next_u64().is_multiple_of(one_in) {
                                let k = CellKey::new(x, y, z);
                                if rng.next_u64().is_multiple_of(5) {
                                    occupied.push(k)
                                } else {
                                    free.push(k)
                                }
                            }
                        }
                    }
                }
                ScanUpdate::from_keys(&free, &occupied)
            })
            .collect()
    }

    fn sorted_cells(s: &dyn OccupancyStore) -> Vec<(u64, f32)> {
        let mut c = Vec::new();
        s.for_each_cell(&mut |k, v| c.push((k.morton(), v)));
        c.sort_by_key(|c| c.0);
        c
    }

    #[test]
    fn scans_of_every_density_match_the_plain_table() {
        let m = crate::model::SensorModel::default();
        let (mut blocks, mut plain) = (BlockHash::new(), PlainHash::new());
        blocks.track_threshold(m.threshold_log());
        for (round, scan) in scans_of_every_density().iter().enumerate() {
            blocks.apply_scan(scan, &m.hit(), &m.miss());
            plain.apply_scan(scan, &m.hit(), &m.miss());
            assert_eq!(sorted_cells(&blocks), sorted_cells(&plain), "round {round}");
            let walked = blocks.count_walked(m.threshold_log());
            assert_eq!(blocks.count_split(m.threshold_log()).0, walked, "round {round}");
        }
        assert!(blocks.count_split(m.threshold_log()).0 > 0);
    }

    #[test]
    fn the_popcnt_update_matches_the_portable_one() {
        // On a CPU without `popcnt` both tables take the portable path and this checks nothing
        // more than the test above; every x86-64 CPU of the last fifteen years has it.
        let m = crate::model::SensorModel::default();
        let (mut portable, mut detected) = (BlockHash::new(), BlockHash::new());
        portable.track_threshold(m.threshold_log());
        detected.track_threshold(m.threshold_log());
        let (fast, slow) = (kernel::Kernel::detect(), kernel::Kernel::PORTABLE);
        assert!(!slow.has_popcnt());
        for (round, scan) in scans_of_every_density().iter().enumerate() {
            portable.apply_scan_with(slow, scan, &m.hit(), &m.miss());
            detected.apply_scan_with(fast, scan, &m.hit(), &m.miss());
            let cells = sorted_cells(&portable);
            // Bit for bit, NaN-free: a value that differed in its last bit would show.
            let bits =
                |c: &[(u64, f32)]| c.iter().map(|&(k, v)| (k, v.to_bits())).collect::<Vec<_>>();
            assert_eq!(bits(&sorted_cells(&detected)), bits(&cells), "round {round}");
            assert_eq!(portable.len(), detected.len(), "round {round}");
            let threshold = m.threshold_log();
            assert_eq!(portable.count_split(threshold), detected.count_split(threshold));
            assert_eq!(portable.memory_bytes(), detected.memory_bytes(), "round {round}");
        }
        assert!(portable.len() > 1000);
    }

    #[test]
    fn running_totals_match_a_walk() {
        let m = crate::model::SensorModel::default();
        let mut rng = crate::testkit::Rng::new(7);
        let mut t = BlockHash::new();
        t.set(CellKey::new(1, 2, 3), 0.7);
        t.track_threshold(m.threshold_log());
        for round in 0..30 {
            let centre = CellKey::new(round % 5 * 9, 0, round % 3);
            let scan = crate::testkit::random_scan(&mut rng, centre, 30);
            t.apply_scan(&scan, &m.hit(), &m.miss());
            t.set(CellKey::new(rng.range(-40, 40), rng.range(-40, 40), 1), rng.range(-2, 3) as f32);
            let walked = t.count_walked(m.threshold_log());
            assert_eq!(t.count_split(m.threshold_log()), (walked, t.len - walked), "round {round}");
            let cap: usize = t.blocks.iter().map(|b| b.1.values.capacity()).sum();
            assert_eq!(t.values_capacity, cap, "round {round}");
        }
        // The totals did move: many cells, some of them occupied.
        let (occupied, free) = t.count_split(m.threshold_log());
        assert!(occupied > 0 && free > 10 * occupied, "{occupied} {free}");
    }
}
