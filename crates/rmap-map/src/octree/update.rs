//! The two-tier, three-pass update (see the module documentation).

use rmap_geom::block::BLOCK_WORDS;

use super::arena::this_heap;
use super::change::{BlockChange, CellChange};
use super::prune::{Summary, summarize};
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
    /// The brick's nodes before it grew, freed in the sequential pass
    /// ([`Brick::grow`]).
    pub(super) released: Vec<Node>,
}

/// Apply `change` to one brick (`threshold` is the tracked one, NaN for none). Only
/// finest-level leaves change value: expanding or pruning a node keeps the cells it stands
/// for.
pub(super) fn apply_brick(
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
/// so that [`summarize`] sees an inner node.
const PENDING: u32 = u32::MAX;

/// The blocks of 8 that one update appends to a brick, held until the end so that the brick
/// grows once ([`Brick::grow`]).
struct Appended {
    /// The brick's length before the update: the first appended block's index.
    base: usize,
    /// At most a block of children for each of a brick's 8 depth-19 nodes and each of their
    /// 8 children.
    nodes: [Node; 8 * 9 * BLOCK_WORDS],
    len: usize,
}

impl Appended {
    fn new(base: usize) -> Self {
        Appended { base, nodes: [Node::EMPTY; 8 * 9 * BLOCK_WORDS], len: 0 }
    }

    /// A block holding `nodes`: a released one of `brick`, else the next appended one (the
    /// order [`Arena::alloc_block`] gives).
    #[inline]
    fn alloc(&mut self, brick: &mut Brick, nodes: &[Node; 8]) -> u32 {
        if let Some(b) = brick.free_blocks.pop() {
            brick.nodes[b as usize..b as usize + 8].copy_from_slice(nodes);
            return b;
        }
        let b = self.base + self.len;
        self.nodes[self.len..self.len + 8].copy_from_slice(nodes);
        self.len += 8;
        b as u32
    }
}

/// [`apply_brick`] block by block: the touched cells below each depth-20 node updated
/// together ([`BlockChange::apply8`]), each depth-20 and depth-19 node summarized once as
/// [`Arena::recompute`] would, and only the blocks of nodes that keep children allocated:
/// the tree the cell-by-cell update makes, node for node.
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
        brick.nodes = Vec::with_capacity(8);
        brick.nodes.extend_from_slice(&[f; 8]);
        brick.heap = this_heap();
    }
    let mut appended = Appended::new(brick.nodes.len());
    for (w, &t) in touched.words().iter().enumerate() {
        if t == 0 {
            continue;
        }
        let old19 = brick.nodes[w];
        let c19 = old19.children as usize;
        let mut n20 = if old19.children != NONE {
            std::array::from_fn(|j| brick.nodes[c19 + j])
        } else {
            [Node { value: old19.value, children: NONE }; 8]
        };
        // The leaves of depth-20 nodes that get children, placed once the blocks this node
        // releases are known (they are reused first).
        let mut pending = [[Node::EMPTY; 8]; 8];
        for j in 0..8 {
            let byte = (t >> (8 * j)) & 0xff;
            if byte == 0 {
                continue;
            }
            let old20 = n20[j];
            let c20 = old20.children as usize;
            // The leaves are updated where they are (a scan touches one or two cells of a byte
            // on average), or in `fresh` for a node without children.
            let mut fresh = [Node { value: old20.value, children: NONE }; 8];
            let leaves: &mut [Node; 8] = if old20.children != NONE {
                (&mut brick.nodes[c20..c20 + 8]).try_into().expect("8 leaves")
            } else {
                &mut fresh
            };
            let counts = change.apply8(w, j, byte, leaves, threshold);
            delta.known += counts.known;
            delta.at_least += counts.at_least;
            match summarize(leaves) {
                Summary::Pruned(v) => {
                    if old20.children != NONE {
                        brick.free_blocks.push(old20.children);
                    }
                    n20[j] = Node { value: v, children: NONE };
                }
                Summary::Max(v) if old20.children != NONE => n20[j].value = v,
                Summary::Max(v) => {
                    pending[j] = fresh;
                    n20[j] = Node { value: v, children: PENDING };
                }
            }
        }
        let n19 = match summarize(&n20) {
            Summary::Pruned(v) => {
                if old19.children != NONE {
                    brick.free_blocks.push(old19.children);
                }
                Node { value: v, children: NONE }
            }
            Summary::Max(v) if old19.children != NONE => Node { value: v, ..old19 },
            Summary::Max(v) => Node { value: v, children: PENDING },
        };
        for j in 0..8 {
            if n20[j].children == PENDING {
                n20[j].children = appended.alloc(brick, &pending[j]);
            }
        }
        brick.nodes[w] = match n19.children {
            PENDING => Node { children: appended.alloc(brick, &n20), ..n19 },
            NONE => n19,
            c => {
                brick.nodes[c as usize..c as usize + 8].copy_from_slice(&n20);
                n19
            }
        };
    }
    let released = brick.grow(&appended.nodes[..appended.len]);
    delta.bytes = brick.capacity_bytes() as isize - bytes_before as isize;
    BrickUpdate { summary: summarize(&brick.nodes[0..8]), delta, released }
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

    /// The blocks of 8 that `touched` adds to a brick (released blocks count as room): for an
    /// empty brick, one per touched depth-19 node and one per touched depth-20 node.
    fn blocks_missing(brick: &Brick, touched: &BlockMask) -> usize {
        let mut n = 0;
        for (w, &t) in touched.words().iter().enumerate() {
            if t == 0 {
                continue;
            }
            let bytes = (0..8).filter(|j| (t >> (8 * j)) & 0xff != 0);
            match brick.nodes.get(w) {
                Some(node) if node.children != NONE => {
                    let c = node.children as usize;
                    n += bytes
                        .filter(|&j| brick.nodes.get(c + j).is_some_and(|k| k.children == NONE))
                        .count();
                }
                _ => n += 1 + bytes.count(),
            }
        }
        n.saturating_sub(brick.free_blocks.len())
    }

    /// Whether `v` (a cell's value, `None` when unknown) counts at or above `threshold`.
    #[inline]
    fn at_least(v: Option<f32>, threshold: f32) -> isize {
        v.is_some_and(|v| v >= threshold) as isize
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
            // A new brick: every block it may need, in one allocation.
            brick.nodes = Vec::with_capacity(8 * (1 + blocks_missing(brick, &touched)));
            brick.nodes.extend_from_slice(&[fill; 8]);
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
            let Some(c19) = brick.children_for_update(w, |v| change.changes(&word_mask(t), v))
            else {
                continue;
            };
            for j in 0..8usize {
                let byte = (t >> (8 * j)) & 0xff;
                if byte == 0 {
                    continue;
                }
                let n20 = c19 as usize + j;
                let bits = byte << (8 * j);
                let Some(c20) =
                    brick.children_for_update(n20, |v| change.changes(&word_mask(bits), v))
                else {
                    continue;
                };
                let mut b = byte;
                while b != 0 {
                    let k = b.trailing_zeros() as usize;
                    b &= b - 1;
                    let leaf = &mut brick.nodes[c20 as usize + k];
                    let old = leaf.known();
                    leaf.value = change.value(w * 64 + j * 8 + k, old);
                    let new = leaf.known();
                    delta.known += new.is_some() as isize - old.is_some() as isize;
                    delta.at_least += at_least(new, threshold) - at_least(old, threshold);
                }
                brick.recompute(n20);
            }
            brick.recompute(w);
        }
        delta.bytes = brick.capacity_bytes() as isize - bytes_before as isize;
        (summarize(&brick.nodes[0..8]), delta)
    }

    /// A brick's nodes depth first from its 8 top nodes: depth, value bits (`None` when
    /// unknown), whether it has children. Equal shapes are equal bricks but for indices.
    fn shape(brick: &Brick) -> Vec<(usize, Option<u32>, bool)> {
        fn rec(b: &Brick, first: usize, depth: usize, out: &mut Vec<(usize, Option<u32>, bool)>) {
            for n in &b.nodes[first..first + 8] {
                out.push((depth, n.known().map(f32::to_bits), n.children != NONE));
                if n.children != NONE {
                    rec(b, n.children as usize, depth + 1, out);
                }
            }
        }
        let mut out = Vec::new();
        if !brick.nodes.is_empty() {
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

    /// The blocks of 8 reachable from a brick's top nodes.
    fn reachable_blocks(brick: &Brick) -> Vec<u32> {
        let mut out = Vec::new();
        let mut stack: Vec<usize> = (0..8).collect();
        while let Some(i) = stack.pop() {
            let c = brick.nodes[i].children;
            if c != NONE {
                out.push(c);
                stack.extend(c as usize..c as usize + 8);
            }
        }
        out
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
            let (mut by_blocks, mut by_cells) = (before.clone(), before);
            let capacity = by_blocks.capacity_bytes() as isize;
            let BrickUpdate { summary: s1, delta: d1, .. } =
                update_blocks(&mut by_blocks, &change, first, threshold);
            let (s2, d2) = update_cells(&mut by_cells, &change, first, threshold);
            prop_assert_eq!(summary_bits(s1), summary_bits(s2));
            prop_assert_eq!((d1.known, d1.at_least), (d2.known, d2.at_least));
            prop_assert_eq!(shape(&by_blocks), shape(&by_cells));
            prop_assert_eq!(d1.bytes, by_blocks.capacity_bytes() as isize - capacity);
            let mut used = reachable_blocks(&by_blocks);
            used.extend(&by_blocks.free_blocks);
            used.sort_unstable();
            used.dedup();
            let blocks = 1 + reachable_blocks(&by_blocks).len() + by_blocks.free_blocks.len();
            prop_assert_eq!(used.len() + 1, blocks, "a block both used and released");
            prop_assert_eq!(8 * blocks, by_blocks.nodes.len(), "a block lost");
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
            }
        }
    }
}
