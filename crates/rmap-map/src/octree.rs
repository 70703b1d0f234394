//! The `octree` backend: a pointer-free octree over the whole key extent.
//!
//! Nodes are 8 bytes (a log-odds and the index of a block of 8 consecutive children) and
//! live in arenas. Leaves are at depth 21, the finest level; an inner node holds the
//! maximum log-odds of its known children (OctoMap's `updateInnerOccupancy`), and 8 known
//! childless children with one value are pruned into their parent (OctoMap's `pruneNode`),
//! which expands again when one of its cells changes.
//!
//! The tree is stored in two tiers, so that one scan's update runs on all cores:
//! depths 0–18 in one arena, and below each depth-18 node (an 8³ block, the unit of a
//! [`ScanUpdate`]) a *brick*: the node's three lower levels in an arena of their own.
//! A scan is applied in three passes:
//!
//! 1. in Morton order, the path to every touched depth-18 node is created (or a pruned
//!    node expanded) and its brick found or given a slot;
//! 2. the bricks are filled and updated in parallel, each by one task ([`crate::par`]),
//!    each returning its new depth-18 value;
//! 3. in Morton order again, those values are written and every ancestor is recomputed
//!    (and pruned) once, when the walk leaves it.
//!
//! The result is the same tree whatever the number of threads.

use rayon::prelude::*;
use rmap_geom::{CellKey, KEY_BITS};

use crate::hashing::U64Map;
use crate::model::Update;
use crate::par::for_each_disjoint;
use crate::scan::{
    BLOCK_CELLS, BLOCK_LEVEL, BlockMask, ScanUpdate, UpdateBlock, local, local_bit, packed_block,
};
use crate::store::{CellBlock, CoarseKey, OccupancyStore};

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

/// Nodes in blocks of 8 siblings, with released blocks reused before the arena grows.
#[derive(Debug, Clone, Default)]
struct Arena {
    nodes: Vec<Node>,
    free_blocks: Vec<u32>,
}

impl Arena {
    fn alloc_block(&mut self, fill: Node) -> u32 {
        if let Some(b) = self.free_blocks.pop() {
            self.nodes[b as usize..b as usize + 8].fill(fill);
            b
        } else {
            let b = self.nodes.len() as u32;
            self.nodes.extend_from_slice(&[fill; 8]);
            b
        }
    }

    /// Give node `i` children, unless it has them: 8 unknown ones below an unknown node,
    /// 8 copies of a pruned node's value — the latter only if `would_change(value)`.
    /// Returns the children's first index, or `None` for a pruned node left as is.
    #[inline]
    fn children_for_update(&mut self, i: usize, would_change: impl Fn(f32) -> bool) -> Option<u32> {
        let n = self.nodes[i];
        if n.children != NONE {
            return Some(n.children);
        }
        let fill = match n.known() {
            Some(v) if !would_change(v) => return None,
            Some(v) => Node { value: v, children: NONE },
            None => Node::EMPTY,
        };
        let b = self.alloc_block(fill);
        self.nodes[i].children = b;
        Some(b)
    }

    /// Recompute inner node `i` from its children: prune 8 equal known leaves, else take
    /// the maximum of the known children. A childless node is left alone.
    #[inline]
    fn recompute(&mut self, i: usize) {
        let c = self.nodes[i].children as usize;
        if c == NONE as usize {
            return;
        }
        match summarize(&self.nodes[c..c + 8]) {
            Summary::Pruned(v) => {
                self.nodes[i] = Node { value: v, children: NONE };
                self.free_blocks.push(c as u32);
            }
            Summary::Max(v) => self.nodes[i].value = v,
        }
    }

    fn capacity_bytes(&self) -> usize {
        self.nodes.capacity() * std::mem::size_of::<Node>()
            + self.free_blocks.capacity() * std::mem::size_of::<u32>()
    }
}

/// What 8 siblings make of their parent.
#[derive(Debug, Clone, Copy)]
enum Summary {
    /// All known, childless and equal: the parent becomes a leaf of this value.
    Pruned(f32),
    /// Otherwise the parent holds the maximum known value (NaN if none is known).
    Max(f32),
}

#[inline]
fn summarize(kids: &[Node]) -> Summary {
    let first = kids[0];
    if first.known().is_some() && kids.iter().all(|k| k.children == NONE && k.value == first.value)
    {
        return Summary::Pruned(first.value);
    }
    let mut max = UNKNOWN;
    for k in kids {
        // NaN (unknown) never wins a comparison and is replaced by any known value.
        if k.value > max || max.is_nan() {
            max = if k.value.is_nan() { max } else { k.value };
        }
    }
    Summary::Max(max)
}

/// The three lowest levels below one depth-18 node. `nodes[0..8]` are its children at
/// depth 19; their descendants' blocks follow.
type Brick = Arena;

/// What one batch does to the cells of one 8³ block.
trait BlockChange: Sync {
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
}

/// A scan's update of one block: `hit` for occupied cells, `miss` for free ones.
struct ScanChange<'a> {
    block: &'a UpdateBlock,
    hit: &'a Update,
    miss: &'a Update,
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
}

/// Cells of one block set to given values (`values` in local Morton order).
struct SetChange<'a> {
    code: u64,
    touched: BlockMask,
    values: &'a [f32],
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
struct CellChange<F> {
    code: u64,
    bit: usize,
    f: F,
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

/// Counts of a brick's known finest cells, `(≥ threshold, below)`.
fn count_brick(brick: &Brick, threshold: f32) -> (usize, usize) {
    fn rec(nodes: &[Node], i: usize, cells: usize, threshold: f32, out: &mut (usize, usize)) {
        let Some(n) = nodes.get(i) else { return };
        if n.children == NONE {
            if let Some(v) = n.known() {
                if v >= threshold { out.0 += cells } else { out.1 += cells }
            }
            return;
        }
        for c in 0..8 {
            rec(nodes, n.children as usize + c, cells / 8, threshold, out);
        }
    }
    let mut out = (0, 0);
    for i in 0..brick.nodes.len().min(8) {
        rec(&brick.nodes, i, 64, threshold, &mut out);
    }
    out
}

/// What applying a change did to a brick, for the tree's running totals.
#[derive(Debug, Clone, Copy, Default)]
struct BrickDelta {
    /// Change in the known finest cells.
    known: isize,
    /// Change in the known finest cells at or above the tracked threshold.
    at_least: isize,
    /// Change in the brick's capacity in bytes.
    bytes: isize,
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

/// Apply `change` to one brick; returns what its 8 top nodes make of the depth-18 node, and
/// what changed in the brick's cells (`threshold` is the tracked one, NaN for none) and
/// bytes. Only finest-level leaves change value: expanding or pruning a node keeps the
/// cells it stands for.
fn apply_brick(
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
        let Some(c19) = brick.children_for_update(w, |v| change.changes(&word_mask(t), v)) else {
            continue;
        };
        for j in 0..8usize {
            let byte = (t >> (8 * j)) & 0xff;
            if byte == 0 {
                continue;
            }
            let n20 = c19 as usize + j;
            let bits = byte << (8 * j);
            let Some(c20) = brick.children_for_update(n20, |v| change.changes(&word_mask(bits), v))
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
        let brick_bytes = bricks.iter().map(Arena::capacity_bytes).sum();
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

/// Pass 2's work on one brick.
#[derive(Debug, Clone, Copy)]
struct BrickJob {
    /// Index of the change applied.
    change: usize,
    /// The brick's depth-18 node in the top arena.
    node: usize,
    /// For a new brick, what its 8 top nodes start as.
    fill: Option<Node>,
}

/// A node of either tier: `brick` is `None` for the top arena.
#[derive(Debug, Clone, Copy)]
struct NodeRef {
    brick: Option<u32>,
    index: u32,
}

const ROOT: NodeRef = NodeRef { brick: None, index: 0 };

/// The path from the root to the last depth-18 node visited, in the top arena.
struct Path {
    nodes: [usize; BRICK_DEPTH + 1],
    /// Depth down to which `nodes` is the path of the previous block.
    valid: usize,
    prev: Option<u64>,
}

impl Path {
    fn new() -> Self {
        Path { nodes: [0; BRICK_DEPTH + 1], valid: 0, prev: None }
    }

    /// The depth shared with the previous block `code` walked, capped at `valid`.
    #[inline]
    fn shared(&self, code: u64) -> usize {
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

    /// Fold a brick's delta into the running totals.
    fn account(&mut self, d: BrickDelta) {
        self.len = self.len.saturating_add_signed(d.known);
        self.brick_bytes = self.brick_bytes.saturating_add_signed(d.bytes);
        if let Some(t) = &mut self.tracked {
            t.at_least = t.at_least.saturating_add_signed(d.at_least);
        }
    }

    /// `count_split` by a walk: the top arena down to depth 18, then every brick on its own
    /// (released bricks are empty), in parallel.
    fn count_walked(&self, threshold: f32) -> (usize, usize) {
        let mut out = (0, 0);
        self.count_top(0, 0, threshold, &mut out);
        let bricks = self
            .bricks
            .par_iter()
            .map(|b| count_brick(b, threshold))
            .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
        (out.0 + bricks.0, out.1 + bricks.1)
    }

    #[inline]
    fn node(&self, r: NodeRef) -> Node {
        match r.brick {
            None => self.top.nodes[r.index as usize],
            Some(b) => self.bricks[b as usize].nodes[r.index as usize],
        }
    }

    /// Child `c` of node `n` (at `depth`, referred to by `r`); `n` has children.
    #[inline]
    fn child(r: NodeRef, n: Node, depth: usize, c: u32) -> NodeRef {
        if depth == BRICK_DEPTH {
            NodeRef { brick: Some(n.children - 1), index: c }
        } else {
            NodeRef { brick: r.brick, index: n.children + c }
        }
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

    /// Every known childless node below `r` (at `depth`, Morton prefix `p`), in Morton order.
    fn visit_leaves(
        &self,
        r: NodeRef,
        depth: usize,
        p: u64,
        visit: &mut dyn FnMut(CoarseKey, f32),
    ) {
        let n = self.node(r);
        if n.children == NONE {
            if let Some(v) = n.known() {
                let level = (DEPTH - depth) as u32;
                visit(CoarseKey { min: CellKey::from_morton(p << (3 * level)), level }, v);
            }
            return;
        }
        for c in 0..8u32 {
            self.visit_leaves(Self::child(r, n, depth, c), depth + 1, p << 3 | c as u64, visit);
        }
    }

    fn visit_nodes(&self, r: NodeRef, depth: usize, f: &mut dyn FnMut(&Node, usize)) {
        let n = self.node(r);
        f(&n, depth);
        if n.children != NONE {
            for c in 0..8 {
                self.visit_nodes(Self::child(r, n, depth, c), depth + 1, f);
            }
        }
    }

    /// A slot for a new brick, still empty: pass 2 fills it (allocating there, in
    /// parallel).
    fn new_brick(&mut self) -> u32 {
        match self.free_bricks.pop() {
            Some(b) => b,
            None => {
                self.bricks.push(Brick::default());
                (self.bricks.len() - 1) as u32
            }
        }
    }

    /// Apply `changes` (sorted by block code, each block once): the three passes described
    /// in the module documentation.
    fn apply_changes<C: BlockChange>(&mut self, changes: &[C]) {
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
                let b = n.children - 1;
                // Room for the blocks this change adds, made here: growing in the parallel
                // pass reallocated across the threads' allocator arenas and stopped scaling.
                let brick = &mut self.bricks[b as usize];
                let need = 8 * blocks_missing(brick, &touched);
                if need > brick.nodes.capacity() - brick.nodes.len() {
                    let before = brick.capacity_bytes();
                    brick.nodes.reserve_exact(need);
                    self.brick_bytes += brick.capacity_bytes() - before;
                }
                (b, None)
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
        for (summary, delta) in results {
            self.account(delta);
            summaries.push(summary);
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
    fn modify(&mut self, key: CellKey, f: impl Fn(Option<f32>) -> f32 + Sync) -> f32 {
        let m = key.morton();
        let change = CellChange { code: m >> (3 * BLOCK_LEVEL), bit: (m as usize) & 511, f };
        self.apply_changes(std::slice::from_ref(&change));
        self.search(key, DEPTH as u32).unwrap_or(UNKNOWN)
    }

    /// Emit every finest cell below a known childless node at `depth` with Morton prefix `p`.
    fn emit_block(depth: usize, p: u64, v: f32, visit: &mut dyn FnMut(CellKey, f32)) {
        let shift = 3 * (DEPTH - depth);
        let base = p << shift;
        for off in 0..(1u64 << shift) {
            visit(CellKey::from_morton(base | off), v);
        }
    }

    /// Every known finest cell below node `i` of `nodes` (the top arena or a brick) at
    /// `depth`, Morton prefix `p`; below depth 18 the walk goes on in the brick's slice.
    fn cells_rec(
        &self,
        nodes: &[Node],
        i: usize,
        depth: usize,
        p: u64,
        visit: &mut dyn FnMut(CellKey, f32),
    ) {
        let Some(&n) = nodes.get(i) else { return };
        if n.children == NONE {
            if let Some(v) = n.known() {
                Self::emit_block(depth, p, v, visit);
            }
            return;
        }
        let (below, first) = if depth == BRICK_DEPTH {
            (self.bricks[(n.children - 1) as usize].nodes.as_slice(), 0)
        } else {
            (nodes, n.children as usize)
        };
        for c in 0..8 {
            self.cells_rec(below, first + c, depth + 1, p << 3 | c as u64, visit);
        }
    }

    /// Every 8³ block below node `i` of the top arena at `depth`, Morton prefix `p`, in code
    /// order (see [`OccupancyStore::for_each_block`]); `values` is scratch space.
    fn blocks_rec(
        &self,
        i: usize,
        depth: usize,
        p: u64,
        values: &mut Vec<f32>,
        visit: &mut dyn FnMut(u64, &BlockMask, &[f32]),
    ) {
        let n = self.top.nodes[i];
        if n.children == NONE {
            if let Some(v) = n.known() {
                // A pruned node: every block below it full of its value.
                values.clear();
                values.resize(BLOCK_CELLS, v);
                let k = 3 * (BRICK_DEPTH - depth);
                for off in 0..(1u64 << k) {
                    visit(p << k | off, &BlockMask::FULL, values);
                }
            }
            return;
        }
        if depth < BRICK_DEPTH {
            for c in 0..8 {
                self.blocks_rec(
                    (n.children + c) as usize,
                    depth + 1,
                    p << 3 | c as u64,
                    values,
                    visit,
                );
            }
            return;
        }
        let brick = &self.bricks[(n.children - 1) as usize].nodes;
        let mut known = BlockMask::EMPTY;
        let words = known.words_mut();
        values.clear();
        for w in 0..8.min(brick.len()) {
            let n19 = brick[w];
            if n19.children == NONE {
                if let Some(v) = n19.known() {
                    words[w] = u64::MAX;
                    values.extend_from_slice(&[v; 64]);
                }
                continue;
            }
            for j in 0..8 {
                let Some(&n20) = brick.get(n19.children as usize + j) else { continue };
                if n20.children == NONE {
                    if let Some(v) = n20.known() {
                        words[w] |= 0xff << (8 * j);
                        values.extend_from_slice(&[v; 8]);
                    }
                    continue;
                }
                for k in 0..8 {
                    if let Some(v) = brick.get(n20.children as usize + k).and_then(Node::known) {
                        words[w] |= 1 << (8 * j + k);
                        values.push(v);
                    }
                }
            }
        }
        if !values.is_empty() {
            visit(p, &known, values);
        }
    }

    /// Counts of the known leaves of the top arena (pruned nodes down to depth 18).
    fn count_top(&self, i: usize, depth: usize, threshold: f32, out: &mut (usize, usize)) {
        let n = self.top.nodes[i];
        if n.children == NONE {
            if let Some(v) = n.known() {
                let cells = 1usize << (3 * (DEPTH - depth));
                if v >= threshold { out.0 += cells } else { out.1 += cells }
            }
            return;
        }
        if depth < BRICK_DEPTH {
            for c in 0..8 {
                self.count_top((n.children + c) as usize, depth + 1, threshold, out);
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn box_rec(
        &self,
        r: NodeRef,
        depth: usize,
        p: u64,
        lo: [u32; 3],
        hi: [u32; 3],
        visit: &mut dyn FnMut(CellKey, f32),
    ) {
        let n = self.node(r);
        let level = (DEPTH - depth) as u32;
        // The node's cell range per axis.
        let min = CellKey::from_morton(p << (3 * level)).unsigned();
        let size = 1u64 << level;
        for a in 0..3 {
            if (min[a] as u64 + size - 1) < lo[a] as u64 || min[a] > hi[a] {
                return;
            }
        }
        if n.children == NONE {
            let Some(v) = n.known() else { return };
            let from = |a: usize| min[a].max(lo[a]);
            let to = |a: usize| ((min[a] as u64 + size - 1).min(hi[a] as u64)) as u32;
            for z in from(2)..=to(2) {
                for y in from(1)..=to(1) {
                    for x in from(0)..=to(0) {
                        visit(CellKey::from_unsigned([x, y, z]), v);
                    }
                }
            }
            return;
        }
        for c in 0..8u32 {
            let child = Self::child(r, n, depth, c);
            self.box_rec(child, depth + 1, p << 3 | c as u64, lo, hi, visit);
        }
    }

    fn coarse_rec(
        &self,
        r: NodeRef,
        depth: usize,
        p: u64,
        target: usize,
        visit: &mut dyn FnMut(CoarseKey, f32),
    ) {
        let n = self.node(r);
        let level = (DEPTH - target) as u32;
        if depth == target {
            if let Some(v) = n.known() {
                visit(CoarseKey { min: CellKey::from_morton(p << (3 * level)), level }, v);
            }
            return;
        }
        if n.children == NONE {
            if let Some(v) = n.known() {
                // A pruned node above the target depth: every block below it, same value.
                let k = 3 * (target - depth);
                for off in 0..(1u64 << k) {
                    let q = (p << k) | off;
                    visit(CoarseKey { min: CellKey::from_morton(q << (3 * level)), level }, v);
                }
            }
            return;
        }
        for c in 0..8u32 {
            let child = Self::child(r, n, depth, c);
            self.coarse_rec(child, depth + 1, p << 3 | c as u64, target, visit);
        }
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
        let changes: Vec<SetChange> = blocks
            .iter()
            .map(|b| SetChange { code: b.code, touched: b.known, values: &b.values })
            .collect();
        self.apply_changes(&changes);
    }

    fn for_each_block(&self, visit: &mut dyn FnMut(u64, &BlockMask, &[f32])) {
        let mut values = Vec::with_capacity(BLOCK_CELLS);
        self.blocks_rec(0, 0, 0, &mut values, visit);
    }

    fn for_each_cell(&self, visit: &mut dyn FnMut(CellKey, f32)) {
        self.cells_rec(&self.top.nodes, 0, 0, 0, visit);
    }

    fn for_each_leaf(&self, visit: &mut dyn FnMut(CoarseKey, f32)) {
        self.visit_leaves(ROOT, 0, 0, visit);
    }

    fn len(&self) -> usize {
        self.len
    }

    fn track_threshold(&mut self, threshold: f32) {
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
            let bytes: usize = t.bricks.iter().map(Arena::capacity_bytes).sum();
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
            |t: &Octree| t.top.nodes.len() + t.bricks.iter().map(|b| b.nodes.len()).sum::<usize>();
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
