//! The `octree` backend: a pointer-free octree over the whole key extent.
//!
//! Inner nodes are 8 bytes (a log-odds and the index of a block of 8 consecutive children),
//! leaves at the finest level 4 (a log-odds alone). Leaves are at depth 21, the finest level; an inner node holds the
//! maximum log-odds of its known children (OctoMap's `updateInnerOccupancy`), and 8 known
//! childless children with one value are pruned into their parent (OctoMap's `pruneNode`),
//! which expands again when one of its cells changes.
//!
//! The tree is stored in two tiers, so that one scan's update runs on all cores:
//! depths 0–18 in one arena, and below each depth-18 node (an 8³ block, the unit of a
//! [`ScanUpdate`]) a *brick*: the node's three lower levels in a buffer of their own
//! (`brick.rs`: blocks of 8 siblings as 32-byte units, one for 8 leaves, two for 8 inner
//! nodes).
//! A scan is applied in three passes:
//!
//! 1. in Morton order, the path to every touched depth-18 node is created (or a pruned
//!    node expanded) and its brick found or given a slot;
//! 2. the bricks are filled and updated in parallel, each by one task ([`crate::par`]),
//!    each returning its new depth-18 value (a new brick below an unknown node, all of
//!    whose cells were unknown, is built bottom-up from the change, as `build.rs` builds
//!    a map file's; a brick that exists is updated 8 cells at a time, each depth-20 and
//!    depth-19 node summarized once, and grows only by the blocks its nodes keep);
//! 3. in Morton order again, those values are written and every ancestor is recomputed
//!    (and pruned) once, when the walk leaves it.
//!
//! The result is the same tree whatever the number of threads.
//!
//! A map file's blocks load into an empty tree bottom-up instead (`build.rs`): every brick
//! on its own, in parallel, then the top arena in one Morton-order pass that creates each
//! inner node once, already summarized and pruned: the tree the passes above would build.

mod arena;
mod brick;
mod build;
mod change;
mod kernel;
mod prune;
mod runs;
mod update;
mod walk;

use rayon::prelude::*;
use rmap_geom::{CellKey, KEY_BITS};

use crate::hashing::U64Map;
use crate::model::Update;
use crate::par::for_each_disjoint;
use crate::scan::{
    BLOCK_CELLS, BLOCK_LEVEL, BlockMask, ScanUpdate, UpdateBlock, local, local_bit, packed_block,
};
use crate::store::{BlockRuns, CellBlock, CoarseKey, OccupancyStore};

use arena::Arena;
use brick::Brick;
use change::{ScanChange, SetChange};
use walk::ROOT;

/// Depth of the leaves.
const DEPTH: usize = KEY_BITS as usize;
/// Depth of the nodes whose subtrees are bricks: one 8³ block each.
const BRICK_DEPTH: usize = DEPTH - BLOCK_LEVEL as usize;
/// `children` of a node without children. In the top arena index 0 is the root, never a
/// child; in a brick, 0..8 is the brick's own top block, never another node's children;
/// a depth-18 node holds 1 + its brick's index.
const NONE: u32 = 0;
/// The log-odds of an unknown node.
const UNKNOWN: f32 = f32::NAN;

#[derive(Debug, Clone, Copy)]
struct Node {
    /// Log-odds (max of the children for an inner node); NaN when unknown.
    value: f32,
    /// Index of the first of 8 children, or `NONE`.
    children: u32,
}

impl Node {
    const EMPTY: Node = Node { value: UNKNOWN, children: NONE };

    #[inline]
    fn known(&self) -> Option<f32> {
        if self.value.is_nan() { None } else { Some(self.value) }
    }
}

/// The child index (0..8) of the cell with Morton code `m` below a node at `depth`.
#[inline]
fn digit(m: u64, depth: usize) -> u32 {
    ((m >> (3 * (DEPTH - 1 - depth))) & 7) as u32
}

/// `count_split` at one threshold, kept up to date cell by cell (see
/// [`OccupancyStore::track_threshold`]).
#[derive(Debug, Clone, Copy)]
struct Tracked {
    threshold: f32,
    at_least: usize,
}

/// A pointer-free octree of log-odds, 21 levels deep.
///
/// Its cell counts and bytes are running totals, so the per-scan metrics row costs no walk
/// of the tree.
#[derive(Debug)]
pub struct Octree {
    /// Depths 0–18; `top.nodes[0]` is the root.
    top: Arena,
    bricks: Vec<Brick>,
    /// Released bricks, reused before `bricks` grows.
    free_bricks: Vec<u32>,
    /// Known finest cells.
    len: usize,
    tracked: Option<Tracked>,
    /// The bricks' `capacity_bytes`, summed.
    brick_bytes: usize,
}

impl Clone for Octree {
    fn clone(&self) -> Self {
        let bricks = self.bricks.clone();
        // A cloned `Vec` has its own capacity.
        let brick_bytes = bricks.iter().map(Brick::capacity_bytes).sum();
        Octree {
            top: self.top.clone(),
            bricks,
            free_bricks: self.free_bricks.clone(),
            len: self.len,
            tracked: self.tracked,
            brick_bytes,
        }
    }
}

impl Default for Octree {
    fn default() -> Self {
        Self::new()
    }
}

impl Octree {
    /// An empty tree (just an unknown root).
    pub fn new() -> Self {
        Octree {
            top: Arena { nodes: vec![Node::EMPTY], free_blocks: Vec::new() },
            bricks: Vec::new(),
            free_bricks: Vec::new(),
            len: 0,
            tracked: None,
            brick_bytes: 0,
        }
    }

    fn threshold(&self) -> f32 {
        self.tracked.map_or(f32::NAN, |t| t.threshold)
    }

    /// Nodes in use (inner and leaf, pruned included), not counting released blocks.
    pub fn node_count(&self) -> usize {
        let mut n = 0;
        self.visit_nodes(ROOT, 0, &mut |_, _| n += 1);
        n
    }

    /// Known leaves (childless known nodes, pruned ones counted once) — OctoMap's leaf count.
    pub fn leaf_count(&self) -> usize {
        let mut n = 0;
        self.visit_nodes(ROOT, 0, &mut |node, _| {
            if node.children == NONE && node.known().is_some() {
                n += 1
            }
        });
        n
    }

    /// The log-odds at `depth` (0 = root, 21 = finest) of the node holding `key`: an inner
    /// node's is the maximum of its known cells; a pruned node answers for all depths below.
    pub fn search(&self, key: CellKey, depth: u32) -> Option<f32> {
        let m = key.morton();
        let mut r = ROOT;
        for d in 0..(depth as usize).min(DEPTH) {
            let n = self.node(r);
            if n.children == NONE {
                return n.known();
            }
            r = Self::child(r, n, d, digit(m, d));
        }
        self.node(r).known()
    }
}

impl OccupancyStore for Octree {
    fn name(&self) -> &'static str {
        "octree"
    }

    fn get(&self, key: CellKey) -> Option<f32> {
        self.search(key, DEPTH as u32)
    }

    fn set(&mut self, key: CellKey, value: f32) {
        self.modify(key, |_| value);
    }

    fn update(&mut self, key: CellKey, update: &Update) -> f32 {
        self.modify(key, |old| update.apply(old))
    }

    fn apply_scan(&mut self, scan: &ScanUpdate, hit: &Update, miss: &Update) {
        let changes: Vec<ScanChange> =
            scan.blocks().iter().map(|block| ScanChange { block, hit, miss }).collect();
        self.apply_changes(&changes);
    }

    fn set_cells(&mut self, cells: &[(CellKey, f32)]) {
        // Group the cells by block without sorting them all: index the blocks (a map file
        // lists cells along x, so consecutive cells mostly share one), count, scatter, then
        // order each block's few cells by their bit. A key given twice keeps its last value.
        let mut index: U64Map<u32> = U64Map::default();
        let mut codes: Vec<u64> = Vec::new();
        let mut counts: Vec<u32> = Vec::new();
        let mut block_of: Vec<u32> = Vec::with_capacity(cells.len());
        let mut last = (u64::MAX, 0u32);
        for (k, _) in cells {
            let packed = packed_block(*k);
            if packed != last.0 {
                let next = codes.len() as u32;
                let b = *index.entry(packed).or_insert(next);
                if b == next {
                    codes.push(k.morton() >> (3 * BLOCK_LEVEL));
                    counts.push(0);
                }
                last = (packed, b);
            }
            counts[last.1 as usize] += 1;
            block_of.push(last.1);
        }
        let mut starts: Vec<usize> = Vec::with_capacity(codes.len() + 1);
        let mut total = 0;
        for &c in &counts {
            starts.push(total);
            total += c as usize;
        }
        starts.push(total);
        let mut fill = starts.clone();
        let mut slots: Vec<(u16, u32, f32)> = vec![(0, 0, 0.0); cells.len()];
        for (i, ((k, v), &b)) in cells.iter().zip(&block_of).enumerate() {
            let at = &mut fill[b as usize];
            slots[*at] = (local_bit(local(*k)) as u16, i as u32, *v);
            *at += 1;
        }
        // Each block's cells by bit, then input position (for last-wins), in parallel.
        let mut parts: Vec<&mut [(u16, u32, f32)]> = Vec::with_capacity(codes.len());
        let mut rest = slots.as_mut_slice();
        for w in starts.windows(2) {
            let (part, tail) = rest.split_at_mut(w[1] - w[0]);
            parts.push(part);
            rest = tail;
        }
        let blocks: Vec<(BlockMask, Vec<f32>)> = parts
            .into_par_iter()
            .map(|part| {
                part.sort_unstable_by_key(|s| (s.0, s.1));
                let mut touched = BlockMask::EMPTY;
                let mut values = Vec::with_capacity(part.len());
                for (j, s) in part.iter().enumerate() {
                    if part.get(j + 1).is_some_and(|n| n.0 == s.0) {
                        continue;
                    }
                    touched.set(s.0 as usize);
                    values.push(s.2);
                }
                (touched, values)
            })
            .collect();
        let mut order: Vec<usize> = (0..codes.len()).collect();
        order.sort_unstable_by_key(|&b| codes[b]);
        let changes: Vec<SetChange> = order
            .iter()
            .map(|&b| SetChange { code: codes[b], touched: blocks[b].0, values: &blocks[b].1 })
            .collect();
        self.apply_changes(&changes);
    }

    fn set_blocks(&mut self, blocks: Vec<CellBlock>) {
        // A map file into an empty tree: built bottom-up, not change by change.
        let sorted = blocks.windows(2).all(|w| w[0].code < w[1].code);
        let in_range = blocks.last().is_none_or(|b| b.code < 1 << (3 * BRICK_DEPTH));
        if self.is_bare() && sorted && in_range {
            return self.build_from_blocks(blocks);
        }
        let changes: Vec<SetChange> = blocks
            .iter()
            .map(|b| SetChange { code: b.code, touched: b.known, values: &b.values })
            .collect();
        self.apply_changes(&changes);
    }

    fn for_each_block(&self, visit: &mut dyn FnMut(u64, &BlockMask, &[f32])) {
        let runs = self.runs();
        for r in 0..runs.len() {
            runs.visit(r, visit);
        }
    }

    fn block_runs(&self) -> Option<Box<dyn BlockRuns + '_>> {
        Some(Box::new(self.runs()))
    }

    fn for_each_cell(&self, visit: &mut dyn FnMut(CellKey, f32)) {
        self.cells_rec(ROOT, 0, 0, visit);
    }

    fn for_each_leaf(&self, visit: &mut dyn FnMut(CoarseKey, f32)) {
        self.visit_leaves(ROOT, 0, 0, visit);
    }

    fn len(&self) -> usize {
        self.len
    }

    fn track_threshold(&mut self, threshold: f32) {
        if self.tracked.is_some_and(|t| t.threshold == threshold) {
            return; // kept up to date all along
        }
        let at_least = self.count_walked(threshold).0;
        self.tracked = Some(Tracked { threshold, at_least });
    }

    fn count_split(&self, threshold: f32) -> (usize, usize) {
        match self.tracked {
            Some(t) if t.threshold == threshold => (t.at_least, self.len - t.at_least),
            _ => self.count_walked(threshold),
        }
    }

    fn memory_bytes(&self) -> usize {
        std::mem::size_of::<Self>()
            + self.top.capacity_bytes()
            + self.bricks.capacity() * std::mem::size_of::<Brick>()
            + self.brick_bytes
            + self.free_bricks.capacity() * std::mem::size_of::<u32>()
    }

    fn for_each_in_box(&self, lo: CellKey, hi: CellKey, visit: &mut dyn FnMut(CellKey, f32)) {
        if lo.x > hi.x || lo.y > hi.y || lo.z > hi.z {
            return;
        }
        self.box_rec(ROOT, 0, 0, lo.unsigned(), hi.unsigned(), visit);
    }

    fn for_each_coarse(&self, level: u32, visit: &mut dyn FnMut(CoarseKey, f32)) {
        let target = DEPTH.saturating_sub(level as usize);
        self.coarse_rec(ROOT, 0, 0, target, visit);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::SensorModel;

    #[test]
    fn octree_conforms() {
        crate::testkit::conformance(Octree::new);
    }

    #[test]
    fn octree_tracking_a_threshold_conforms() {
        crate::testkit::conformance_tracking(Octree::new);
    }

    #[test]
    fn running_totals_match_a_walk() {
        let m = SensorModel::default();
        let mut rng = crate::testkit::Rng::new(7);
        let mut t = Octree::new();
        t.set(CellKey::new(1, 2, 3), 0.7);
        t.track_threshold(m.threshold_log());
        let full: Vec<CellKey> =
            (0..512).map(|i| CellKey::new(i & 7, i >> 3 & 7, 104 + (i >> 6))).collect();
        let mut released = false;
        for round in 0..30 {
            let centre = CellKey::new(round % 5 * 9, 0, round % 3);
            let scan = crate::testkit::random_scan(&mut rng, centre, 30);
            t.apply_scan(&scan, &m.hit(), &m.miss());
            t.set(CellKey::new(rng.range(-40, 40), rng.range(-40, 40), 1), rng.range(-2, 3) as f32);
            // A whole 8³ block, saturated until its brick is pruned, then one cell changed.
            t.apply_scan(&ScanUpdate::from_keys(&full, &[]), &m.hit(), &m.miss());
            if round % 7 == 6 {
                t.update(full[round as usize], &m.hit());
            }
            assert_eq!(t.len(), t.count_walked(f32::MIN).0, "round {round}");
            let walked = t.count_walked(m.threshold_log());
            assert_eq!(t.count_split(m.threshold_log()), walked, "round {round}");
            let bytes: usize = t.bricks.iter().map(Brick::capacity_bytes).sum();
            assert_eq!(t.brick_bytes, bytes, "round {round}");
            released |= !t.free_bricks.is_empty();
        }
        let (occupied, free) = t.count_split(m.threshold_log());
        assert!(occupied > 0 && free > 10 * occupied, "{occupied} {free}");
        assert!(released, "a brick was pruned and released");
    }

    #[test]
    fn prunes_equal_children_and_expands_again() {
        let m = SensorModel::default();
        let mut t = Octree::new();
        let keys: Vec<CellKey> =
            (0..8).map(|i| CellKey::new(i & 1, i >> 1 & 1, i >> 2 & 1)).collect();
        let scan = ScanUpdate::from_keys(&keys, &[]);
        t.apply_scan(&scan, &m.hit(), &m.miss());
        // 8 equal leaves collapse into one node at depth 20.
        assert_eq!(t.leaf_count(), 1);
        assert_eq!(t.len(), 8);
        let nodes = t.node_count();
        assert_eq!(t.search(CellKey::new(0, 0, 0), 20), Some(m.miss_log()));
        // Changing one cell expands the node again; the parent holds the max.
        t.update(CellKey::new(1, 1, 1), &m.hit());
        assert_eq!(t.leaf_count(), 8);
        assert_eq!(t.node_count(), nodes + 8);
        assert_eq!(t.get(CellKey::new(1, 1, 1)), Some(m.miss_log() + m.hit_log()));
        assert_eq!(t.get(CellKey::new(0, 1, 1)), Some(m.miss_log()));
        assert_eq!(t.search(CellKey::new(0, 0, 0), 20), Some(m.miss_log() + m.hit_log()));
        assert_eq!(t.search(CellKey::new(0, 0, 0), 0), Some(m.miss_log() + m.hit_log()));
        // Undo: equal again, pruned again; the released block is reused.
        t.update(CellKey::new(1, 1, 1), &Update { delta: -m.hit_log(), min: -10.0, max: 10.0 });
        assert_eq!(t.leaf_count(), 1);
        let slots =
            |t: &Octree| t.top.nodes.len() + t.bricks.iter().map(|b| b.units.len()).sum::<usize>();
        let cap = slots(&t);
        t.update(CellKey::new(0, 0, 0), &m.hit());
        assert_eq!(slots(&t), cap, "a released block is reused");
    }

    #[test]
    fn a_saturated_pruned_node_is_not_expanded() {
        let m = SensorModel::default();
        let mut t = Octree::new();
        let keys: Vec<CellKey> =
            (0..8).map(|i| CellKey::new(i & 1, i >> 1 & 1, i >> 2 & 1)).collect();
        let scan = ScanUpdate::from_keys(&keys, &[]);
        for _ in 0..10 {
            t.apply_scan(&scan, &m.hit(), &m.miss());
        }
        let n = t.node_count();
        t.update(CellKey::new(1, 0, 1), &m.miss());
        assert_eq!(t.node_count(), n);
        assert_eq!(t.get(CellKey::new(1, 0, 1)), Some(m.min_log()));
    }
}
