//! The two-tier, three-pass update (see the module documentation).

use std::cell::RefCell;

use rmap_geom::block::BLOCK_WORDS;

use super::brick::Unit;
use super::change::{BlockChange, CellChange};
#[cfg(target_arch = "x86_64")]
use super::kernel::V3;
use super::prune::{Summary, summarize_block, summarize_leaves};
use super::{
    BLOCK_LEVEL, BRICK_DEPTH, Brick, CellKey, DEPTH, NONE, Node, Octree, UNKNOWN, digit,
    for_each_disjoint,
};

/// What applying a change did to a brick, for the tree's running totals.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct BrickDelta {
    /// Change in the known finest cells.
    pub(super) known: isize,
    /// Change in the known finest cells at or above the tracked threshold.
    pub(super) at_least: isize,
    /// Change in the brick's capacity in bytes.
    pub(super) bytes: isize,
}

/// What applying a change to a brick made of it.
pub(super) struct BrickUpdate {
    /// What its 8 top nodes make of the depth-18 node.
    pub(super) summary: Summary,
    pub(super) delta: BrickDelta,
    /// The brick's units before it grew, freed in the sequential pass
    /// ([`Brick::grow`]).
    pub(super) released: Vec<Unit>,
}

/// Apply `change` to one brick (`threshold` is the tracked one, NaN for none). Only
/// finest-level leaves change value: expanding or pruning a node keeps the cells it stands
/// for. Runs the compilation for AVX2, BMI1 and `popcnt` where the CPU has them ([`V3`]).
pub(super) fn apply_brick(
    brick: &mut Brick,
    change: &impl BlockChange,
    fill: Option<Node>,
    threshold: f32,
) -> BrickUpdate {
    #[cfg(target_arch = "x86_64")]
    if let Some(v3) = V3::detect() {
        return v3.apply_brick(brick, change, fill, threshold);
    }
    apply_brick_portable(brick, change, fill, threshold)
}

/// [`apply_brick`] in whatever compilation its caller has.
#[inline(always)]
pub(super) fn apply_brick_portable(
    brick: &mut Brick,
    change: &impl BlockChange,
    fill: Option<Node>,
    threshold: f32,
) -> BrickUpdate {
    if fill.is_some_and(|f| f.known().is_none()) {
        // A new brick below an unknown node: every touched cell was unknown, so the brick is
        // built bottom-up as a map file's load builds it: the tree `update_cells` makes, node
        // for node, without allocating the leaves of the nodes that prune.
        let bytes_before = brick.capacity_bytes();
        let built = change.build_fresh(threshold);
        *brick = built.brick.unwrap_or_default();
        let delta = BrickDelta {
            known: built.known as isize,
            at_least: built.at_least as isize,
            bytes: brick.capacity_bytes() as isize - bytes_before as isize,
        };
        return BrickUpdate { summary: built.summary, delta, released: Vec::new() };
    }
    update_blocks(brick, change, fill, threshold)
}

/// Stands in for the index of a block of 8 children not yet allocated: any value but `NONE`,
/// so that a summary sees an inner node.
const PENDING: u32 = u32::MAX;

/// Units of blocks that one update appends to a brick, at most: a block of inner nodes for
/// each of a brick's 8 depth-19 nodes, a block of leaves for each of their 8 children.
const APPENDED_UNITS: usize = BLOCK_WORDS * (2 + 8);

thread_local! {
    /// Each thread's buffer for [`Appended`], kept from brick to brick: made for each, its
    /// 2.5 KB were written over before one unit was appended.
    static APPENDED: RefCell<Vec<Unit>> = const { RefCell::new(Vec::new()) };
}

/// The blocks that one update appends to a brick, held until the end so that the brick
/// grows once ([`Brick::grow`]).
struct Appended {
    /// The brick's length in units before the update: the first appended unit's index.
    base: usize,
    units: Vec<Unit>,
}

impl Appended {
    fn new(base: usize) -> Self {
        let mut units = APPENDED.with_borrow_mut(std::mem::take);
        units.clear();
        units.reserve(APPENDED_UNITS);
        Appended { base, units }
    }

    /// Append the blocks to `brick` ([`Brick::grow`]); returns its units before, if it moved.
    fn append_to(self, brick: &mut Brick) -> Vec<Unit> {
        let released = brick.grow(&self.units);
        APPENDED.with_borrow_mut(|units| *units = self.units);
        released
    }

    /// A block of inner nodes: a released one of `brick`, else the next appended one.
    #[inline]
    fn alloc_nodes(&mut self, brick: &mut Brick, values: [f32; 8], children: [u32; 8]) -> u32 {
        if let Some(b) = brick.take_nodes() {
            brick.set_nodes(b, values, children);
            return b;
        }
        let b = self.base + self.units.len();
        self.units.extend_from_slice(&[Unit::from_values(values), Unit(children)]);
        b as u32
    }

    /// A block of leaves: a released one of `brick`, else the next appended one.
    #[inline]
    fn alloc_leaves(&mut self, brick: &mut Brick, values: [f32; 8]) -> u32 {
        if let Some(b) = brick.take_leaves() {
            brick.set_leaves(b, values);
            return b;
        }
        let b = self.base + self.units.len();
        self.units.push(Unit::from_values(values));
        b as u32
    }
}

/// [`apply_brick`] block by block: the touched leaves below each depth-20 node updated
/// together ([`BlockChange::apply8`]), each depth-20 and depth-19 node summarized once as
/// a recompute would, and only the blocks of nodes that keep children allocated: the tree
/// the cell-by-cell update makes, node for node.
#[inline(always)]
fn update_blocks(
    brick: &mut Brick,
    change: &impl BlockChange,
    fill: Option<Node>,
    threshold: f32,
) -> BrickUpdate {
    let bytes_before = brick.capacity_bytes();
    let mut delta = BrickDelta::default();
    let touched = change.touched();
    if let Some(f) = fill {
        *brick = Brick::filled(f.value, 2);
    }
    let mut appended = Appended::new(brick.units.len());
    // The depth-19 nodes, written back once at the end.
    let (mut v19, mut c19) = brick.nodes(0);
    for (w, &t) in touched.words().iter().enumerate() {
        if t == 0 {
            continue;
        }
        let old19 = c19[w];
        let (mut v20, mut c20) =
            if old19 != NONE { brick.nodes(old19) } else { ([v19[w]; 8], [NONE; 8]) };
        // The leaves of depth-20 nodes that get children, placed once the blocks this node
        // releases are known (they are reused first).
        let mut pending = [[UNKNOWN; 8]; 8];
        for j in 0..8 {
            let byte = (t >> (8 * j)) & 0xff;
            if byte == 0 {
                continue;
            }
            let old20 = c20[j];
            let mut leaves = if old20 != NONE { brick.leaves(old20) } else { [v20[j]; 8] };
            let counts = change.apply8(w, j, byte, &mut leaves, threshold);
            delta.known += counts.known;
            delta.at_least += counts.at_least;
            match summarize_leaves(leaves) {
                Summary::Pruned(v) => {
                    if old20 != NONE {
                        brick.release_leaves(old20);
                    }
                    (v20[j], c20[j]) = (v, NONE);
                }
                Summary::Max(v) if old20 != NONE => {
                    brick.set_leaves(old20, leaves);
                    v20[j] = v;
                }
                Summary::Max(v) => {
                    pending[j] = leaves;
                    (v20[j], c20[j]) = (v, PENDING);
                }
            }
        }
        match summarize_block(v20, c20) {
            Summary::Pruned(v) => {
                if old19 != NONE {
                    brick.release_nodes(old19);
                }
                (v19[w], c19[w]) = (v, NONE);
            }
            Summary::Max(v) => {
                v19[w] = v;
                for j in 0..8 {
                    if c20[j] == PENDING {
                        c20[j] = appended.alloc_leaves(brick, pending[j]);
                    }
                }
                if old19 != NONE {
                    brick.set_nodes(old19, v20, c20);
                } else {
                    c19[w] = appended.alloc_nodes(brick, v20, c20);
                }
            }
        }
    }
    brick.set_nodes(0, v19, c19);
    let released = appended.append_to(brick);
    delta.bytes = brick.capacity_bytes() as isize - bytes_before as isize;
    BrickUpdate { summary: summarize_block(v19, c19), delta, released }
}

/// Pass 2's work on one brick.
#[derive(Debug, Clone, Copy)]
pub(super) struct BrickJob {
    /// Index of the change applied.
    pub(super) change: usize,
    /// The brick's depth-18 node in the top arena.
    pub(super) node: usize,
    /// For a new brick, what its 8 top nodes start as.
    pub(super) fill: Option<Node>,
}

/// The path from the root to the last depth-18 node visited, in the top arena.
pub(super) struct Path {
    pub(super) nodes: [usize; BRICK_DEPTH + 1],
    /// Depth down to which `nodes` is the path of the previous block.
    pub(super) valid: usize,
    pub(super) prev: Option<u64>,
}

impl Path {
    pub(super) fn new() -> Self {
        Path { nodes: [0; BRICK_DEPTH + 1], valid: 0, prev: None }
    }

    /// The depth shared with the previous block `code` walked, capped at `valid`.
    #[inline]
    pub(super) fn shared(&self, code: u64) -> usize {
        let shared = match self.prev {
            // Block codes have 3 bits per level from the root down to depth 18.
            Some(p) if p != code => {
                BRICK_DEPTH - 1 - ((63 - (p ^ code).leading_zeros()) / 3) as usize
            }
            Some(_) => BRICK_DEPTH,
            None => 0,
        };
        shared.min(self.valid)
    }
}

impl Octree {
    /// Fold a brick's delta into the running totals.
    pub(super) fn account(&mut self, d: BrickDelta) {
        self.len = self.len.saturating_add_signed(d.known);
        self.brick_bytes = self.brick_bytes.saturating_add_signed(d.bytes);
        if let Some(t) = &mut self.tracked {
            t.at_least = t.at_least.saturating_add_signed(d.at_least);
        }
    }

    /// Apply `changes` (sorted by block code, each block once): the three passes described
    /// in the module documentation.
    pub(super) fn apply_changes<C: BlockChange>(&mut self, changes: &[C]) {
        // Pass 1: paths and brick slots, in Morton order.
        let mut jobs: Vec<(usize, BrickJob)> = Vec::with_capacity(changes.len());
        let mut path = Path::new();
        for (ci, change) in changes.iter().enumerate() {
            let code = change.code();
            let start = path.shared(code);
            path.prev = Some(code);
            path.valid = start;
            let touched = change.touched();
            let mut i = path.nodes[start];
            let mut reached = true;
            for d in start..BRICK_DEPTH {
                let Some(c) = self.top.children_for_update(i, |v| change.changes(&touched, v))
                else {
                    reached = false;
                    break;
                };
                i = (c + digit(code << (3 * BLOCK_LEVEL), d)) as usize;
                path.nodes[d + 1] = i;
                path.valid = d + 1;
            }
            if !reached {
                continue;
            }
            let n = self.top.nodes[i];
            let brick = if n.children != NONE {
                (n.children - 1, None)
            } else {
                let fill = match n.known() {
                    Some(v) if !change.changes(&touched, v) => continue,
                    Some(v) => Node { value: v, children: NONE },
                    None => Node::EMPTY,
                };
                let b = self.new_brick();
                self.top.nodes[i].children = b + 1;
                (b, Some(fill))
            };
            jobs.push((brick.0 as usize, BrickJob { change: ci, node: i, fill: brick.1 }));
        }

        // Pass 2: the bricks, in parallel.
        jobs.sort_unstable_by_key(|j| j.0);
        let threshold = self.threshold();
        let results = for_each_disjoint(&mut self.bricks, &jobs, &|brick, job| {
            apply_brick(brick, &changes[job.change], job.fill, threshold)
        });
        let mut summaries = Vec::with_capacity(results.len());
        for BrickUpdate { summary, delta, released } in results {
            self.account(delta);
            summaries.push(summary);
            // Here, in one thread, while the others wait: no heap is contended.
            drop(released);
        }

        // Pass 3: depth-18 values, then every ancestor once, deepest first, in Morton order.
        let mut done: Vec<(u64, usize)> = Vec::with_capacity(jobs.len());
        for (&(brick, BrickJob { change: ci, node: i, .. }), summary) in jobs.iter().zip(summaries)
        {
            match summary {
                Summary::Pruned(v) => {
                    self.top.nodes[i] = Node { value: v, children: NONE };
                    let released = std::mem::take(&mut self.bricks[brick]);
                    self.brick_bytes -= released.capacity_bytes();
                    self.free_bricks.push(brick as u32);
                }
                Summary::Max(v) => self.top.nodes[i].value = v,
            }
            done.push((changes[ci].code(), i));
        }
        done.sort_unstable_by_key(|d| d.0);
        let mut path = Path::new();
        for &(code, _) in &done {
            let start = path.shared(code);
            for d in (start + 1..=path.valid.min(BRICK_DEPTH - 1)).rev() {
                self.top.recompute(path.nodes[d]);
            }
            path.prev = Some(code);
            path.valid = start;
            let mut i = path.nodes[start];
            for d in start..BRICK_DEPTH {
                let c = self.top.nodes[i].children;
                if c == NONE {
                    // Pruned by a recompute above: nothing below it left to fix.
                    break;
                }
                i = (c + digit(code << (3 * BLOCK_LEVEL), d)) as usize;
                path.nodes[d + 1] = i;
                path.valid = d + 1;
            }
        }
        if path.prev.is_some() {
            for d in (0..=path.valid.min(BRICK_DEPTH - 1)).rev() {
                self.top.recompute(path.nodes[d]);
            }
        }
    }

    /// Change one cell by `f` of its value; returns the cell's value after.
    pub(super) fn modify(&mut self, key: CellKey, f: impl Fn(Option<f32>) -> f32 + Sync) -> f32 {
        let m = key.morton();
        let change = CellChange { code: m >> (3 * BLOCK_LEVEL), bit: (m as usize) & 511, f };
        self.apply_changes(std::slice::from_ref(&change));
        self.search(key, DEPTH as u32).unwrap_or(UNKNOWN)
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::super::change::ScanChange;
    use super::*;
    use crate::model::{SensorModel, Update};
    use crate::scan::{BlockMask, UpdateBlock};

    /// The units a fresh brick needs for `touched`: its top block, a block of inner nodes
    /// per touched depth-19 node, a block of leaves per touched depth-20 node.
    fn units_needed(touched: &BlockMask) -> usize {
        let words = touched.words().iter().filter(|&&t| t != 0);
        2 + words.map(|&t| 2 + (0..8).filter(|j| (t >> (8 * j)) & 0xff != 0).count()).sum::<usize>()
    }

    /// Whether `v` (a cell's value, `None` when unknown) counts at or above `threshold`.
    #[inline]
    fn at_least(v: Option<f32>, threshold: f32) -> isize {
        v.is_some_and(|v| v >= threshold) as isize
    }

    /// Give node `k` of the block of inner nodes at unit `b` children, unless it has them:
    /// 8 unknown ones below an unknown node, 8 copies of a pruned node's value (the latter
    /// only if `would_change(value)`); a block of leaves if `leaves`. Returns the children's
    /// first unit, or `None` for a pruned node left as is (OctoMap's `expandNode`).
    fn expand(
        brick: &mut Brick,
        b: u32,
        k: usize,
        leaves: bool,
        would_change: impl Fn(f32) -> bool,
    ) -> Option<u32> {
        let (mut values, mut children) = brick.nodes(b);
        if children[k] != NONE {
            return Some(children[k]);
        }
        let v = values[k];
        if !v.is_nan() && !would_change(v) {
            return None;
        }
        let free = if leaves { brick.take_leaves() } else { brick.take_nodes() };
        let c = match free {
            Some(c) => c,
            None => {
                let c = brick.units.len() as u32;
                brick.units.extend_from_slice(&[Unit::CHILDLESS; 2][..if leaves { 1 } else { 2 }]);
                c
            }
        };
        if leaves {
            brick.set_leaves(c, [v; 8]);
        } else {
            brick.set_nodes(c, [v; 8], [NONE; 8]);
        }
        children[k] = c;
        values[k] = v;
        brick.set_nodes(b, values, children);
        Some(c)
    }

    /// Recompute node `k` of the block of inner nodes at unit `b` from its children (a block
    /// of leaves if `leaves`): prune 8 equal known childless ones, else take the maximum of
    /// the known ones (OctoMap's `pruneNode` and `updateInnerOccupancy`).
    fn recompute(brick: &mut Brick, b: u32, k: usize, leaves: bool) {
        let (mut values, mut children) = brick.nodes(b);
        let c = children[k];
        if c == NONE {
            return;
        }
        let summary = if leaves {
            summarize_leaves(brick.leaves(c))
        } else {
            let (v, cc) = brick.nodes(c);
            summarize_block(v, cc)
        };
        match summary {
            Summary::Pruned(v) => {
                (values[k], children[k]) = (v, NONE);
                if leaves { brick.release_leaves(c) } else { brick.release_nodes(c) }
            }
            Summary::Max(v) => values[k] = v,
        }
        brick.set_nodes(b, values, children);
    }

    /// [`apply_brick`] cell by cell: each touched node's path expanded, each leaf updated, each
    /// node on the way recomputed. The reference the block-by-block update is tested against.
    fn update_cells(
        brick: &mut Brick,
        change: &impl BlockChange,
        fill: Option<Node>,
        threshold: f32,
    ) -> (Summary, BrickDelta) {
        let bytes_before = brick.capacity_bytes();
        let mut delta = BrickDelta::default();
        let touched = change.touched();
        if let Some(fill) = fill {
            // A new brick: every unit it may need, in one allocation.
            *brick = Brick::filled(fill.value, units_needed(&touched));
        }
        for (w, &t) in touched.words().iter().enumerate() {
            if t == 0 {
                continue;
            }
            // Node `w` at depth 19 holds the 64 cells of word `w`; byte `j` of the word is its
            // child `j` at depth 20; bit `k` of the byte is that node's leaf `k`.
            let word_mask = |bits: u64| {
                let mut m = BlockMask::EMPTY;
                m.words_mut()[w] = bits;
                m
            };
            let Some(c19) = expand(brick, 0, w, false, |v| change.changes(&word_mask(t), v)) else {
                continue;
            };
            for j in 0..8usize {
                let byte = (t >> (8 * j)) & 0xff;
                if byte == 0 {
                    continue;
                }
                let bits = byte << (8 * j);
                let Some(c20) =
                    expand(brick, c19, j, true, |v| change.changes(&word_mask(bits), v))
                else {
                    continue;
                };
                let mut b = byte;
                while b != 0 {
                    let k = b.trailing_zeros() as usize;
                    b &= b - 1;
                    let mut leaves = brick.leaves(c20);
                    let old = Some(leaves[k]).filter(|v| !v.is_nan());
                    leaves[k] = change.value(w * 64 + j * 8 + k, old);
                    let new = Some(leaves[k]).filter(|v| !v.is_nan());
                    brick.set_leaves(c20, leaves);
                    delta.known += new.is_some() as isize - old.is_some() as isize;
                    delta.at_least += at_least(new, threshold) - at_least(old, threshold);
                }
                recompute(brick, c19, j, true);
            }
            recompute(brick, 0, w, false);
        }
        delta.bytes = brick.capacity_bytes() as isize - bytes_before as isize;
        (brick.summary(), delta)
    }

    /// A brick's nodes depth first from its 8 top nodes: depth, value bits (`None` when
    /// unknown), whether it has children. Equal shapes are equal bricks but for indices.
    fn shape(brick: &Brick) -> Vec<(usize, Option<u32>, bool)> {
        fn rec(b: &Brick, first: u32, depth: usize, out: &mut Vec<(usize, Option<u32>, bool)>) {
            if depth == 2 {
                for v in b.leaves(first) {
                    out.push((depth, Some(v).filter(|v| !v.is_nan()).map(f32::to_bits), false));
                }
                return;
            }
            let (values, children) = b.nodes(first);
            for k in 0..8 {
                let known = Some(values[k]).filter(|v| !v.is_nan()).map(f32::to_bits);
                out.push((depth, known, children[k] != NONE));
                if children[k] != NONE {
                    rec(b, children[k], depth + 1, out);
                }
            }
        }
        let mut out = Vec::new();
        if !brick.units.is_empty() {
            rec(brick, 0, 0, &mut out);
        }
        out
    }

    fn summary_bits(s: Summary) -> (bool, u32) {
        match s {
            Summary::Pruned(v) => (true, v.to_bits()),
            Summary::Max(v) => (false, if v.is_nan() { u32::MAX } else { v.to_bits() }),
        }
    }

    /// A byte of cells: none, all, or any.
    fn byte() -> impl Strategy<Value = u64> {
        prop_oneof![Just(0u64), Just(0xff), 0u64..256]
    }

    /// A block's touched cells, in bytes that are often empty or full (so that nodes prune
    /// at depths 20, 19 and 18), and which of them are occupied (none, all or any).
    fn masks() -> impl Strategy<Value = (BlockMask, BlockMask)> {
        let words = prop::collection::vec(
            prop_oneof![
                Just([0u64; 8]),
                Just([0xff; 8]),
                prop::collection::vec(byte(), 8).prop_map(|b| std::array::from_fn(|j| b[j])),
            ],
            8,
        );
        let block = prop_oneof![Just(vec![[0xffu64; 8]; 8]), words];
        (block, prop::collection::vec(prop_oneof![Just(0u64), Just(u64::MAX), any::<u64>()], 8))
            .prop_map(|(w, occ)| {
                let touched: [u64; 8] = std::array::from_fn(|i| {
                    (0..8).fold(0, |acc, j| acc | (w[i][j] & 0xff) << (8 * j))
                });
                let occupied: [u64; 8] = std::array::from_fn(|i| touched[i] & occ[i]);
                let free: [u64; 8] = std::array::from_fn(|i| touched[i] & !occupied[i]);
                (BlockMask::from_words(free), BlockMask::from_words(occupied))
            })
    }

    /// The blocks reachable from a brick's top nodes: `(first unit, units)`.
    fn reachable_blocks(brick: &Brick) -> Vec<(u32, usize)> {
        let mut out = Vec::new();
        let mut stack = vec![(0u32, 0usize)];
        while let Some((b, depth)) = stack.pop() {
            let (_, children) = brick.nodes(b);
            for c in children.into_iter().filter(|&c| c != NONE) {
                if depth == 0 {
                    out.push((c, 2));
                    stack.push((c, 1));
                } else {
                    out.push((c, 1));
                }
            }
        }
        out
    }

    /// Every unit of `brick` is in exactly one block: its top block, a reachable one or a
    /// released one.
    fn assert_units_accounted(brick: &Brick) -> Result<(), TestCaseError> {
        let mut owner = vec![0u32; brick.units.len()];
        let mut blocks = reachable_blocks(brick);
        blocks.push((0, 2));
        blocks.extend(brick.released());
        for (b, n) in blocks {
            for u in b as usize..b as usize + n {
                prop_assert!(u < owner.len(), "unit {u} out of the brick");
                owner[u] += 1;
            }
        }
        prop_assert!(owner.iter().all(|&o| o == 1), "a unit lost or in two blocks: {owner:?}");
        Ok(())
    }

    /// The sensor models of the tests: OctoMap's, one whose miss clamps to the hit's value
    /// (so that mixed cells prune), and one where a miss outweighs a hit.
    fn model_updates(model: usize) -> (Update, Update) {
        let m = SensorModel::default();
        match model {
            0 => (m.hit(), m.miss()),
            1 => (m.hit(), Update { delta: 2.0, min: -1.0, max: m.hit().apply(None) }),
            _ => (Update { delta: -0.2, ..m.hit() }, Update { delta: 0.3, ..m.miss() }),
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// A brick that exists (built by earlier changes, cell by cell, below an unknown or a
        /// known depth-18 node) updated block by block is the brick the cell-by-cell update
        /// makes: same nodes, summary and counts; its byte count true, every block reachable
        /// or released, none both.
        #[test]
        fn an_existing_brick_updated_block_by_block_is_the_cell_by_cell_brick(
            history in prop::collection::vec(masks(), 0..4),
            (free, occupied) in masks(),
            model in 0..3usize,
            parent in prop::option::of(0..3usize),
        ) {
            let (hit, miss) = model_updates(model);
            let threshold = 0.1;
            let fill = match parent {
                None => Node::EMPTY,
                Some(0) => Node { value: miss.apply(None), children: NONE },
                Some(1) => Node { value: hit.apply(None), children: NONE },
                Some(_) => Node { value: miss.min, children: NONE },
            };
            let mut before = Brick::default();
            let mut first = Some(fill);
            for (f, o) in &history {
                let block = UpdateBlock { code: 5, free: *f, occupied: *o };
                let change = ScanChange { block: &block, hit: &hit, miss: &miss };
                update_cells(&mut before, &change, first.take(), threshold);
            }
            let block = UpdateBlock { code: 5, free, occupied };
            let change = ScanChange { block: &block, hit: &hit, miss: &miss };
            let (mut by_blocks, mut by_kernel, mut by_cells) =
                (before.clone(), before.clone(), before);
            let capacity = by_blocks.capacity_bytes() as isize;
            let BrickUpdate { summary: s1, delta: d1, .. } =
                update_blocks(&mut by_blocks, &change, first, threshold);
            let (s2, d2) = update_cells(&mut by_cells, &change, first, threshold);
            // The CPU's compilation (x86-64-v3 where it has the features) is the portable
            // one, unit for unit (but where a new brick below an unknown node is built).
            if first.is_none_or(|f| f.known().is_some()) {
                let BrickUpdate { summary: s3, delta: d3, .. } =
                    apply_brick(&mut by_kernel, &change, first, threshold);
                prop_assert_eq!(summary_bits(s1), summary_bits(s3));
                prop_assert_eq!((d1.known, d1.at_least, d1.bytes), (d3.known, d3.at_least, d3.bytes));
                prop_assert_eq!((&by_blocks.units, by_blocks.free), (&by_kernel.units, by_kernel.free));
            }
            prop_assert_eq!(summary_bits(s1), summary_bits(s2));
            prop_assert_eq!((d1.known, d1.at_least), (d2.known, d2.at_least));
            prop_assert_eq!(shape(&by_blocks), shape(&by_cells));
            prop_assert_eq!(d1.bytes, by_blocks.capacity_bytes() as isize - capacity);
            assert_units_accounted(&by_blocks)?;
        }

        /// A new brick built bottom-up is the brick the cell-by-cell update makes from the
        /// same unknown cells: same nodes, summary and counts, for OctoMap's model, one
        /// whose miss clamps to the hit's value (the general build), and a model where a
        /// miss outweighs a hit.
        #[test]
        fn a_fresh_brick_is_the_cell_by_cell_brick(
            (free, occupied) in masks(),
            model in 0..3usize,
        ) {
            let (hit, miss) = model_updates(model);
            let block = UpdateBlock { code: 5, free, occupied };
            let change = ScanChange { block: &block, hit: &hit, miss: &miss };
            let threshold = 0.1;
            let (mut built, mut by_cells) = (Brick::default(), Brick::default());
            let BrickUpdate { summary: s1, delta: d1, .. } =
                apply_brick(&mut built, &change, Some(Node::EMPTY), threshold);
            let (s2, d2) = update_cells(&mut by_cells, &change, Some(Node::EMPTY), threshold);
            prop_assert_eq!(summary_bits(s1), summary_bits(s2));
            prop_assert_eq!((d1.known, d1.at_least), (d2.known, d2.at_least));
            prop_assert_eq!(d1.known as usize, (free | occupied).count());
            if !matches!(s2, Summary::Pruned(_)) {
                prop_assert_eq!(shape(&built), shape(&by_cells));
                prop_assert_eq!(d1.bytes as usize, built.capacity_bytes());
                assert_units_accounted(&built)?;
            }
        }
    }
}
