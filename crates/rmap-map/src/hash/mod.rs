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
use crate::par::for_each_disjoint_slice;

use crate::scan::{BLOCK_CELLS, BLOCK_LEVEL, BlockMask, ScanUpdate, UpdateBlock};
use crate::store::{CellBlock, OccupancyStore};

mod kernel;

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

/// A block of 8³ cells: which are known, and where their values lie in the table's
/// [`Arena`] (in local-index order).
#[derive(Debug, Clone, Copy, Default)]
struct Block {
    known: BlockMask,
    /// The block's first value in [`Arena::cells`].
    start: usize,
    /// Its values: `known.count()`.
    len: u32,
    /// The cells reserved for it at `start` (at least `len`).
    cap: u32,
}

impl Block {
    fn range(&self) -> std::ops::Range<usize> {
        self.start..self.start + self.len as usize
    }
}

/// Every block's values in one buffer, each block a slot of it.
///
/// One buffer rather than a `Vec` per block: a fresh 0.05 m frame's 70 MB of values were
/// 120 k small `malloc`s, each first touched a 4 KiB page at a time (glibc's heap is never
/// huge-paged), and a revisited block that gained cells was `realloc`ed, moving all its
/// values. Here a new block gets a slot of exactly its cells (a single frame costs no byte
/// more than its values), a block that outgrows its slot moves once to one with room to
/// grow ([`slot_with_room`]), and the slot it leaves is kept for later blocks: the smallest
/// free slot that fits is taken, its rest kept free in turn (a slot kept for its own size
/// only was left unused by a drive's blocks, whose sizes change as they fill: 20 % of the
/// buffer after 100 scans).
#[derive(Debug, Clone, Default)]
struct Arena {
    cells: Vec<f32>,
    /// `free[c]`: the starts of unused slots of `c` cells.
    free: Vec<Vec<usize>>,
    /// Bit `c`: `free[c]` is not empty.
    sizes: [u64; FREE_WORDS],
    /// Cells in free slots.
    free_cells: usize,
}

/// Words of [`Arena::sizes`]: a bit for each slot size 0..=512.
const FREE_WORDS: usize = BLOCK_CELLS / 64 + 1;

/// The slot a block of `n` cells moves to when it outgrows its own: an eighth more, so that
/// a block that keeps gaining cells (a drive's revisited ground) moves a few times at most.
fn slot_with_room(n: u32) -> u32 {
    (n + n / 8).next_multiple_of(8).min(BLOCK_CELLS as u32)
}

impl Arena {
    /// A slot of `cap` cells: the smallest free one that fits (its rest kept free), else the
    /// end of the buffer (`end`, advanced; the caller extends `cells` to it). Returns its
    /// start; its cells hold whatever they held (a block's cells beyond its values are never
    /// read).
    fn take(&mut self, cap: u32, end: &mut usize) -> usize {
        if let Some(size) = self.smallest_free(cap as usize)
            && let Some(start) = self.free.get_mut(size).and_then(Vec::pop)
        {
            if self.free[size].is_empty() {
                self.sizes[size / 64] &= !(1 << (size % 64));
            }
            self.free_cells -= size;
            self.give_back(start + cap as usize, (size - cap as usize) as u32);
            return start;
        }
        let start = *end;
        *end += cap as usize;
        start
    }

    /// The smallest size at least `cap` with a free slot.
    fn smallest_free(&self, cap: usize) -> Option<usize> {
        let mut w = cap / 64;
        let mut bits = self.sizes.get(w)? & (!0u64 << (cap % 64));
        loop {
            if bits != 0 {
                return Some(w * 64 + bits.trailing_zeros() as usize);
            }
            w += 1;
            bits = *self.sizes.get(w)?;
        }
    }

    /// Keep the slot at `start` of `cap` cells for reuse.
    fn give_back(&mut self, start: usize, cap: u32) {
        let c = cap as usize;
        if c == 0 || c > BLOCK_CELLS {
            return;
        }
        if self.free.is_empty() {
            self.free = vec![Vec::new(); BLOCK_CELLS + 1];
        }
        self.free[c].push(start);
        self.sizes[c / 64] |= 1 << (c % 64);
        self.free_cells += c;
    }

    /// Extend `cells` to `end`. The first growth is exact (a single frame's table holds
    /// nothing but its values) and zeroed by the allocator (`calloc`: fresh pages, not
    /// written here, so they are first touched by the threads that fill them, in parallel;
    /// a fill here cost a frame's update a serial pass over its 18 MB at 0.1 m, page faults
    /// and all); later ones add an eighth, so that a drive's buffer grows a few dozen times
    /// in all, not once a scan (a buffer this big is its own mapping, which `realloc` moves
    /// without copying). The new cells' values are never read before they are written.
    fn extend_to(&mut self, end: usize) {
        let (len, capacity) = (self.cells.len(), self.cells.capacity());
        if len == 0 && end > capacity {
            self.cells = vec![0.0; end];
            return;
        }
        if end > capacity {
            let want = end.max(capacity + capacity / 8);
            self.cells.reserve_exact(want - len);
        }
        if end > len {
            self.cells.resize(end, 0.0);
        }
    }

    fn bytes(&self) -> usize {
        self.cells.capacity() * std::mem::size_of::<f32>()
            + self.free.capacity() * std::mem::size_of::<Vec<usize>>()
            + self.free.iter().map(|l| l.capacity() * std::mem::size_of::<usize>()).sum::<usize>()
    }
}

/// Make the cells of `new` known in `values` (a block's slot, `new.count()` long), whose
/// first `old.count()` cells hold the values of `old` (a subset of `new`); the cells new to
/// it become NaN. The values move up in place, from the last word down (a cell's new
/// position is never below its old one). Within a word with few new cells, the old cells
/// between two new ones move together, as one run, from the highest run down (a word whose
/// cells are all known already is one run); in a word with many, each old cell moves on its
/// own.
#[inline(always)]
fn spread(values: &mut [f32], old: &BlockMask, new: &BlockMask) {
    let (mut src, mut dst) = (old.count(), values.len());
    for (&old, &new) in old.words().iter().zip(new.words()).rev() {
        let n_old = old.count_ones() as usize;
        src -= n_old;
        dst -= new.count_ones() as usize;
        let mut fresh = new & !old;
        if (fresh.count_ones() as usize) * 4 > n_old {
            // Many new cells among few old ones (a scan reaching into a block's unknown
            // part): each old value to its rank among the new cells, from the highest, then
            // NaN at the new cells, with no branch on whether a cell is new.
            let mut s = src + n_old;
            let mut bits = old;
            while bits != 0 {
                let i = 63 - bits.leading_zeros();
                bits &= !(1u64 << i);
                s -= 1;
                let to = dst + (new & ((1u64 << i) - 1)).count_ones() as usize;
                if let Some(&v) = values.get(s)
                    && let Some(d) = values.get_mut(to)
                {
                    *d = v;
                }
            }
            while fresh != 0 {
                let i = fresh.trailing_zeros();
                fresh &= fresh - 1;
                if let Some(v) =
                    values.get_mut(dst + (new & ((1u64 << i) - 1)).count_ones() as usize)
                {
                    *v = f32::NAN;
                }
            }
            continue;
        }
        // The word's old cells not moved yet: ranks `..top` among its old cells.
        let mut top = n_old;
        while fresh != 0 {
            // The highest new cell; the old cells above it (up to the last run) move up by
            // the new cells at or below it, `k` of them, and it lands just below them.
            let i = 63 - fresh.leading_zeros();
            let k = fresh.count_ones() as usize;
            fresh &= !(1u64 << i);
            let below = (old & ((1u64 << i) - 1)).count_ones() as usize;
            move_up(values, src + below..src + top, dst + below + k);
            if let Some(v) = values.get_mut(dst + below + k - 1) {
                *v = f32::NAN;
            }
            top = below;
        }
        move_up(values, src..src + top, dst);
    }
}

/// `values.copy_within(from, to)` for a move up (`to >= from.start`), without a call for
/// the short runs most moves are.
#[inline(always)]
fn move_up(values: &mut [f32], from: std::ops::Range<usize>, to: usize) {
    let n = from.len();
    if to == from.start || n == 0 {
        return;
    }
    if n > 16 {
        values.copy_within(from, to);
        return;
    }
    // From the top down: the ranges may overlap, and the target lies above.
    for j in (0..n).rev() {
        if let Some(&v) = values.get(from.start + j)
            && let Some(d) = values.get_mut(to + j)
        {
            *d = v;
        }
    }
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

/// Spatially blocked hash table: block Morton code → a block in a slab, its values in one
/// arena (a buffer of every block's values).
///
/// The slab and the arena (rather than blocks stored in the map) let a scan's update run on
/// all cores: each update block's store block is found or added, and given room for its new
/// cells, first; then distinct slots of the arena are updated in parallel.
///
/// Its counts and bytes are running totals, so the per-scan metrics row costs no walk of
/// the table.
#[derive(Debug, Default, Clone)]
pub struct BlockHash {
    index: U64Map<u32>,
    blocks: Vec<(u64, Block)>,
    values: Arena,
    len: usize,
    tracked: Option<Tracked>,
}

/// One block of a scan's update, once its slot has room: its known cells before the update,
/// and its values' slot `start..start + n` after it.
#[derive(Debug, Clone, Copy)]
struct Job<'a> {
    start: usize,
    n: u32,
    known: BlockMask,
    ub: &'a UpdateBlock,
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

    /// The values of `b`.
    fn values_of(&self, b: &Block) -> &[f32] {
        self.values.cells.get(b.range()).unwrap_or(&[])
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

    /// Give block `b` (of the slab; `values` and `len` the table's) a slot with room for `n`
    /// cells, its values at the slot's start as before once `room` is [`Room::finish`]ed,
    /// and its `len` the new count; its `known` is left for the caller. The cells beyond its
    /// old values hold anything.
    fn grow_block(values: &mut Arena, len: &mut usize, b: &mut Block, n: u32, room: &mut Room) {
        if n > b.cap {
            let cap = if b.len == 0 { n } else { slot_with_room(n) };
            let start = values.take(cap, &mut room.end);
            if b.len > 0 {
                room.moves.push((b.start, b.len as usize, start));
            }
            if b.cap > 0 {
                // Free at once for the blocks after it in this scan: their moves into it come
                // after its own move out of it (`Room::finish` moves in this order), and a new
                // block's values are written after every move. Kept until the scan ended, the
                // slots of a second KITTI frame's growing blocks went unused in it, and the
                // buffer doubled.
                values.give_back(b.start, b.cap);
            }
            (b.start, b.cap) = (start, cap);
        }
        *len += (n - b.len) as usize;
        b.len = n;
    }
}

/// The arena's changes while a scan's blocks are given room ([`BlockHash::grow_block`]),
/// made once all have theirs.
#[derive(Debug, Default)]
struct Room {
    /// The arena's length after the change.
    end: usize,
    /// (from, len, to) of the values of blocks that move, in the order they are made.
    moves: Vec<(usize, usize, usize)>,
}

impl Room {
    fn new(values: &Arena) -> Room {
        Room { end: values.cells.len(), ..Room::default() }
    }

    /// Extend the arena and move the values of the blocks that moved, in the order they
    /// moved (a slot one left may be the one a later one moves into).
    fn finish(self, values: &mut Arena) {
        values.extend_to(self.end);
        for (from, len, to) in self.moves {
            values.cells.copy_within(from..from + len, to);
        }
    }
}

/// Apply one scan's update to a block: `values` is its slot (its known cells after the
/// update, `(known | touched).count()` long), the first `known.count()` holding the values
/// of `known` (its cells before; the rest, and all of a new block's slot, hold anything); `threshold` is the tracked one (NaN: none). Returns the
/// change in the cells at or above it.
///
/// Only the touched cells are visited, a word of the masks at a time. A cell's position
/// among the values is its rank among the known cells; counting it per cell was a third
/// of the update (`count_ones` is a dozen instructions without the `popcnt` extension),
/// so where every known cell of a word is touched (every word of a new block) the
/// positions are taken in order.
///
/// Always inlined, with [`spread`], so that [`kernel`]'s `popcnt` clone compiles the whole
/// update (every `count_ones`) with the feature.
#[inline(always)]
fn apply_block(
    values: &mut [f32],
    known: &BlockMask,
    ub: &UpdateBlock,
    hit: &Update,
    miss: &Update,
    threshold: f32,
) -> isize {
    let touched = ub.free | ub.occupied;
    if known.is_empty() {
        return fill_new_block(values, ub, hit, miss, threshold);
    }
    let new_known = *known | touched;
    if new_known != *known {
        spread(values, known, &new_known);
    }
    let mut change = 0isize;
    let mut below = 0usize;
    let words = touched.words().iter().zip(new_known.words()).zip(ub.occupied.words());
    for ((&touched, &known), &occupied) in words {
        let n = known.count_ones() as usize;
        // Every touched cell is known now: the word's values are `below..below + n`.
        let Some(values) = values.get_mut(below..below + n) else { break };
        below += n;
        if touched == 0 {
            continue;
        }
        if touched == known && occupied == 0 {
            change += update_all(values, miss, threshold);
        } else if touched == known {
            // Every known cell touched: their values in order.
            let mut bits = known;
            for v in values.iter_mut() {
                let i = bits.trailing_zeros();
                bits &= bits - 1;
                let u = if occupied >> i & 1 == 1 { hit } else { miss };
                change += update_cell(v, u, threshold) as isize;
            }
        } else {
            // The touched cells, each at its rank among the known ones. (A walk over the
            // known cells that tested each for a touch, taken where most were touched, was
            // a quarter of a 100-scan drive's mispredicted branches.)
            let mut bits = touched;
            while bits != 0 {
                let i = bits.trailing_zeros();
                bits &= bits - 1;
                let u = if occupied >> i & 1 == 1 { hit } else { miss };
                let r = (known & ((1u64 << i) - 1)).count_ones() as usize;
                if let Some(v) = values.get_mut(r) {
                    change += update_cell(v, u, threshold) as isize;
                }
            }
        }
    }
    change
}

/// [`apply_block`] for a block that was not known: its slot's cells (whatever they hold) get
/// the values of cells updated from unknown, in the order of `ub`'s cells.
#[inline(always)]
fn fill_new_block(
    values: &mut [f32],
    ub: &UpdateBlock,
    hit: &Update,
    miss: &Update,
    threshold: f32,
) -> isize {
    let (h, m) = (hit.apply(None), miss.apply(None));
    let mut at = 0;
    for (&free, &occupied) in ub.free.words().iter().zip(ub.occupied.words()) {
        let touched = free | occupied;
        let n = touched.count_ones() as usize;
        let Some(values) = values.get_mut(at..at + n) else { break };
        at += n;
        if occupied == 0 {
            values.fill(m);
        } else if free == 0 {
            values.fill(h);
        } else {
            let mut bits = touched;
            for v in values.iter_mut() {
                let i = bits.trailing_zeros();
                bits &= bits - 1;
                *v = if occupied >> i & 1 == 1 { h } else { m };
            }
        }
    }
    // From unknown (counted nowhere) to these; NaN (no threshold) compares false.
    let (occupied, free) = (ub.occupied.count() as isize, ub.free.count() as isize);
    occupied * (h >= threshold) as isize + free * (m >= threshold) as isize
}

/// [`update_cell`] on every cell of `values`: with the count summed as `i32` the loop
/// compiles to vector instructions. The cells of a word that a scan touches all with one
/// update are most of a later scan's cells.
#[inline(always)]
fn update_all(values: &mut [f32], u: &Update, threshold: f32) -> isize {
    values.iter_mut().map(|v| update_cell(v, u, threshold)).sum::<i32>() as isize
}

/// Update one cell's value (NaN: unknown, which starts at 0 as `Update::apply(None)` has it)
/// and return the change in the cells at or above `threshold` (NaN compares false: an unknown
/// cell, or no threshold, counts nowhere).
#[inline(always)]
fn update_cell(v: &mut f32, u: &Update, threshold: f32) -> i32 {
    let old = *v;
    let new = u.apply(Some(if old.is_nan() { 0.0 } else { old }));
    *v = new;
    (new >= threshold) as i32 - (old >= threshold) as i32
}

impl BlockHash {
    fn threshold(&self) -> f32 {
        self.tracked.map_or(f32::NAN, |t| t.threshold)
    }

    /// Fold a change in the cells at or above the tracked threshold into its count.
    fn account(&mut self, at_least: isize) {
        if let Some(t) = &mut self.tracked {
            t.at_least = t.at_least.saturating_add_signed(at_least);
        }
    }

    /// Make cell `bit` of block `i` known; its value's position, and whether it was known
    /// (if not, the value there is NaN or, in a block that was empty, anything).
    fn make_known(&mut self, i: usize, bit: usize) -> Option<(usize, bool)> {
        let (_, b) = self.blocks.get_mut(i)?;
        let was_known = b.known.contains(bit);
        if !was_known {
            let mut known = b.known;
            known.set(bit);
            let mut room = Room::new(&self.values);
            Self::grow_block(&mut self.values, &mut self.len, b, b.len + 1, &mut room);
            room.finish(&mut self.values);
            if let Some(values) = self.values.cells.get_mut(b.range())
                && !b.known.is_empty()
            {
                spread(values, &b.known, &known);
            }
            b.known = known;
        }
        Some((b.start + b.known.rank(bit), was_known))
    }

    /// [`OccupancyStore::apply_scan`] with the blocks updated by `kernel`'s compilation.
    fn apply_scan_with(
        &mut self,
        kernel: kernel::Kernel,
        scan: &ScanUpdate,
        hit: &Update,
        miss: &Update,
    ) {
        let ubs = scan.blocks();
        // Room for every block of the scan being new: growing the slab and the index
        // block by block copied them over and over (8 % of a 0.05 m frame).
        self.index.reserve(ubs.len());
        self.blocks.reserve(ubs.len());
        let old_blocks = self.blocks.len();
        // One pass: each block found or added to the slab and given room, its job made. The
        // blocks a scan adds enter the index later, beside the update.
        let mut room = Room::new(&self.values);
        let mut jobs: Vec<Job> = Vec::with_capacity(ubs.len());
        for ub in ubs {
            let touched = ub.free | ub.occupied;
            let (values, len) = (&mut self.values, &mut self.len);
            let slab = match self.index.get(&ub.code) {
                Some(&i) => i as usize,
                None => {
                    // A scan's blocks are distinct: this one is added once.
                    self.blocks.push((ub.code, Block::default()));
                    self.blocks.len() - 1
                }
            };
            let Some((_, b)) = self.blocks.get_mut(slab) else { continue };
            let (before, known) = (b.known, b.known | touched);
            if known != before {
                Self::grow_block(values, len, b, known.count() as u32, &mut room);
                b.known = known;
            }
            // The job carries the cells known before: the update reads no block again.
            jobs.push(Job { start: b.start, n: b.len, known: before, ub });
        }
        room.finish(&mut self.values);
        // Slots in buffer order, so that the parallel update can split the buffer (one
        // thread takes them in any order; a new map's are in order already).
        if rayon::current_num_threads() > 1 && !jobs.is_sorted_by_key(|j| j.start) {
            jobs.sort_unstable_by_key(|j| j.start);
        }
        let threshold = self.threshold();
        let (index, blocks, cells) = (&mut self.index, &self.blocks, &mut self.values.cells);
        let (changes, ()) = rayon::join(
            || {
                for_each_disjoint_slice(
                    cells,
                    &jobs,
                    &|j: &Job| j.start..j.start + j.n as usize,
                    &|values, j| kernel.apply(values, &j.known, j.ub, hit, miss, threshold),
                )
            },
            || {
                for (i, (code, _)) in blocks.iter().enumerate().skip(old_blocks) {
                    index.insert(*code, i as u32);
                }
            },
        );
        self.account(changes.iter().sum());
    }

    /// A map file's blocks as a table (the file's load): `heads` (code, known cells, start
    /// of its values in `values`) in increasing code order, each block's values in bit order
    /// at `start..start + known.count()`; `values` becomes the arena as it is. Tracks
    /// `threshold` (counted in parallel).
    pub(crate) fn from_file_blocks(
        heads: &[(u64, BlockMask, usize)],
        values: Vec<f32>,
        threshold: f32,
    ) -> BlockHash {
        use rayon::prelude::*;
        let mut index = U64Map::default();
        index.reserve(heads.len());
        let mut blocks = Vec::with_capacity(heads.len());
        let ((), at_least) = rayon::join(
            || {
                for (i, &(code, known, start)) in heads.iter().enumerate() {
                    let len = known.count() as u32;
                    index.insert(code, i as u32);
                    blocks.push((code, Block { known, start, len, cap: len }));
                }
            },
            || {
                values
                    .par_chunks(1 << 16)
                    .map(|c| c.iter().filter(|&&v| v >= threshold).count())
                    .sum()
            },
        );
        BlockHash {
            index,
            blocks,
            len: values.len(),
            values: Arena { cells: values, ..Arena::default() },
            tracked: Some(Tracked { threshold, at_least }),
        }
    }

    /// `count_split` by a walk of every value.
    fn count_walked(&self, threshold: f32) -> usize {
        self.blocks
            .iter()
            .map(|(_, b)| self.values_of(b).iter().filter(|&&v| v >= threshold).count())
            .sum()
    }
}

impl OccupancyStore for BlockHash {
    fn name(&self) -> &'static str {
        "hash"
    }

    fn get(&self, key: CellKey) -> Option<f32> {
        let (code, bit) = Self::split(key);
        let b = self.block(code)?;
        if b.known.contains(bit) { self.values_of(b).get(b.known.rank(bit)).copied() } else { None }
    }

    fn set(&mut self, key: CellKey, value: f32) {
        let (code, bit) = Self::split(key);
        let i = self.block_index(code);
        let threshold = self.threshold();
        let Some((at, was_known)) = self.make_known(i, bit) else { return };
        if let Some(v) = self.values.cells.get_mut(at) {
            let old = was_known.then_some(*v);
            *v = value;
            let change = at_least(Some(value), threshold) - at_least(old, threshold);
            self.account(change);
        }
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
        // The values of a loaded map are copied in once: reserved for all of them first.
        let total: usize = blocks.iter().map(|b| b.values.len()).sum();
        if self.values.cells.is_empty() {
            self.values.cells.reserve_exact(total);
        }
        let threshold = self.threshold();
        for cb in blocks {
            let n = cb.values.len();
            if n != cb.known.count() {
                continue;
            }
            let i = self.block_index(cb.code);
            let Some((_, b)) = self.blocks.get(i) else { continue };
            if b.len == 0 && b.cap == 0 {
                // A new block (loading a map): its values go to the end of the buffer.
                let start = self.values.cells.len();
                self.values.cells.extend_from_slice(&cb.values);
                let Some((_, b)) = self.blocks.get_mut(i) else { continue };
                *b = Block { known: cb.known, start, len: n as u32, cap: n as u32 };
                self.len += n;
                self.account(cb.values.iter().filter(|&&v| v >= threshold).count() as isize);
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
            if b.len > 0 {
                visit(*code, &b.known, self.values_of(b));
            }
        }
    }

    fn for_each_cell(&self, visit: &mut dyn FnMut(CellKey, f32)) {
        for &(code, ref b) in &self.blocks {
            for (bit, &v) in b.known.iter().zip(self.values_of(b)) {
                visit(CellKey::from_morton(code << (3 * BLOCK_LEVEL) | bit as u64), v);
            }
        }
    }

    fn len(&self) -> usize {
        self.len
    }

    fn track_threshold(&mut self, threshold: f32) {
        if self.tracked.is_some_and(|t| t.threshold == threshold) {
            return; // kept up to date all along
        }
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
            + self.values.bytes()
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
    /// partly known already: every path of `apply_block`.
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
    fn every_compilation_of_the_update_matches_the_portable_one() {
        // Each compilation this CPU runs (on one without `popcnt`, only the portable one:
        // every x86-64 CPU of the last fifteen years has it, and AVX2 since 2013–2015).
        let m = crate::model::SensorModel::default();
        let kernels = kernel::Kernel::all_detected();
        assert_eq!(kernels[0], kernel::Kernel::PORTABLE);
        let mut tables: Vec<BlockHash> = kernels.iter().map(|_| BlockHash::new()).collect();
        for t in &mut tables {
            t.track_threshold(m.threshold_log());
        }
        let bits = |c: &[(u64, f32)]| c.iter().map(|&(k, v)| (k, v.to_bits())).collect::<Vec<_>>();
        for (round, scan) in scans_of_every_density().iter().enumerate() {
            for (t, &k) in tables.iter_mut().zip(&kernels) {
                t.apply_scan_with(k, scan, &m.hit(), &m.miss());
            }
            let (portable, others) = tables.split_first().expect("the portable table");
            let cells = bits(&sorted_cells(portable));
            let threshold = m.threshold_log();
            for (t, k) in others.iter().zip(&kernels[1..]) {
                // Bit for bit, NaN-free: a value that differed in its last bit would show.
                assert_eq!(bits(&sorted_cells(t)), cells, "round {round}, {k:?}");
                assert_eq!(portable.len(), t.len(), "round {round}, {k:?}");
                assert_eq!(portable.count_split(threshold), t.count_split(threshold));
                assert_eq!(portable.memory_bytes(), t.memory_bytes(), "round {round}, {k:?}");
            }
        }
        assert!(tables[0].len() > 1000);
    }

    /// One block's update by every compilation against the portable one, on blocks and
    /// scans drawn at random: any mix of known, touched and occupied cells, values at and
    /// beyond the clamping bounds, hit and miss with bounds of their own, thresholds that
    /// cells sit on.
    #[test]
    fn one_block_updates_agree_bit_for_bit() {
        let mut rng = crate::testkit::Rng::new(41);
        let kernels = kernel::Kernel::all_detected();
        // Every x86-64 machine this runs on has `popcnt` at least: something is compared.
        #[cfg(target_arch = "x86_64")]
        assert!(kernels.len() > 1, "only the portable compilation: {kernels:?}");
        // Each word of a mask empty, full, or with a cell in 2, 3, 9 or 64 set.
        let mask = |rng: &mut crate::testkit::Rng| {
            let mut m = BlockMask::EMPTY;
            for w in 0..BLOCK_CELLS / 64 {
                let one_in = [0u64, 1, 1, 2, 3, 9, 64][rng.range(0, 7) as usize];
                for bit in 0..64 {
                    if one_in > 0 && rng.next_u64().is_multiple_of(one_in) {
                        m.set(w * 64 + bit);
                    }
                }
            }
            m
        };
        for round in 0..400 {
            let known = if round % 7 == 0 { BlockMask::EMPTY } else { mask(&mut rng) };
            let (free, occupied) = (mask(&mut rng), mask(&mut rng));
            let free: BlockMask = free.iter().filter(|&b| !occupied.contains(b)).collect();
            let ub = UpdateBlock { code: 0, free, occupied };
            let new_known = known | free | occupied;
            let picks = [-2.0f32, -1.25, -0.4, 0.0, 0.85, 1.5, 3.5, -3.5];
            let pick = |rng: &mut crate::testkit::Rng| picks[rng.range(0, 8) as usize];
            let hit = Update { delta: 0.85, min: -2.0, max: 3.5 };
            let miss = Update { delta: -0.4, min: pick(&mut rng).min(-1.25), max: 1.5 };
            let threshold = if round % 5 == 0 { f32::NAN } else { pick(&mut rng) };
            let mut start = vec![0f32; new_known.count()];
            for v in start.iter_mut().take(known.count()) {
                // Some values off the grid of sums, some on the bounds.
                *v = pick(&mut rng) + (rng.range(0, 3) as f32) * 0.1;
            }
            let mut reference = start.clone();
            let change =
                kernel::Kernel::PORTABLE.apply(&mut reference, &known, &ub, &hit, &miss, threshold);
            for &k in &kernels[1..] {
                let mut values = start.clone();
                let c = k.apply(&mut values, &known, &ub, &hit, &miss, threshold);
                let bits = |v: &[f32]| v.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&values), bits(&reference), "round {round}, {k:?}");
                assert_eq!(c, change, "round {round}, {k:?}");
            }
        }
    }

    #[test]
    fn new_blocks_in_reused_slots_match_the_plain_table() {
        // Blocks that outgrow their slots leave them free; later scans' new blocks (and single
        // cells set into new blocks) take them with the old blocks' values still in them, and
        // the arena's fresh cells are zero, not NaN: none of that may show.
        let m = crate::model::SensorModel::default();
        let mut rng = crate::testkit::Rng::new(23);
        let (mut blocks, mut plain) = (BlockHash::new(), PlainHash::new());
        blocks.track_threshold(0.0);
        let mut reused = 0;
        for round in 0..40 {
            let centre = CellKey::new(round % 7 * 11 - 30, round % 4 * 9, round % 3 - 1);
            let scan = crate::testkit::random_scan(&mut rng, centre, 12);
            let free_before = blocks.values.free_cells;
            blocks.apply_scan(&scan, &m.hit(), &m.miss());
            plain.apply_scan(&scan, &m.hit(), &m.miss());
            reused += (blocks.values.free_cells < free_before) as usize;
            let k = CellKey::new(rng.range(-60, 60), rng.range(-20, 50), rng.range(-4, 4));
            let v = rng.range(-3, 4) as f32 * 0.5;
            blocks.set(k, v);
            plain.set(k, v);
            assert_eq!(sorted_cells(&blocks), sorted_cells(&plain), "round {round}");
            let walked = blocks.count_walked(0.0);
            assert_eq!(blocks.count_split(0.0).0, walked, "round {round}");
        }
        assert!(reused > 5, "free slots taken in {reused} rounds");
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
            // Every block's slot lies in the buffer, no two overlap, and none is a free slot.
            let mut slots: Vec<(usize, usize)> =
                t.blocks.iter().map(|b| (b.1.start, b.1.cap as usize)).collect();
            for (c, list) in t.values.free.iter().enumerate() {
                slots.extend(list.iter().map(|&s| (s, c)));
            }
            slots.retain(|s| s.1 > 0);
            slots.sort_unstable();
            assert!(slots.windows(2).all(|w| w[0].0 + w[0].1 <= w[1].0), "round {round}");
            assert!(slots.last().is_none_or(|s| s.0 + s.1 <= t.values.cells.len()));
            assert!(t.blocks.iter().all(|b| b.1.len as usize == b.1.known.count()));
            let listed: usize = t.values.free.iter().enumerate().map(|(c, l)| c * l.len()).sum();
            assert_eq!(listed, t.values.free_cells, "round {round}");
        }
        // The totals did move: many cells, some of them occupied.
        let (occupied, free) = t.count_split(m.threshold_log());
        assert!(occupied > 0 && free > 10 * occupied, "{occupied} {free}");
    }
}
