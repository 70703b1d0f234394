//! The walks: counts, lookups by node, and the visits of cells, blocks, leaves, boxes and
//! coarse levels.

use rayon::prelude::*;

use super::runs::brick_block;
use super::{BLOCK_CELLS, BRICK_DEPTH, Brick, CellKey, CoarseKey, DEPTH, NONE, Node, Octree};

/// Counts of a brick's known finest cells, `(≥ threshold, below)`: over its cells as a map
/// file's save gathers them ([`brick_block`]).
pub(super) fn count_brick(brick: &Brick, threshold: f32) -> (usize, usize) {
    let mut values = [0f32; BLOCK_CELLS];
    let (_, n) = brick_block(brick, &mut values);
    let at_least: usize = values[..n].iter().map(|&v| (v >= threshold) as usize).sum();
    (at_least, n - at_least)
}

/// A node of either tier: `brick` is `None` for the top arena. In a brick, `index` is
/// 8 × the first unit of the node's block + its place in the block, and `leaf` says the
/// block is one of leaves.
#[derive(Debug, Clone, Copy)]
pub(super) struct NodeRef {
    pub(super) brick: Option<u32>,
    pub(super) index: u32,
    pub(super) leaf: bool,
}

pub(super) const ROOT: NodeRef = NodeRef { brick: None, index: 0, leaf: false };

impl Octree {
    /// `count_split` by a walk: the top arena down to depth 18, then every brick on its own
    /// (released bricks are empty), in parallel.
    pub(super) fn count_walked(&self, threshold: f32) -> (usize, usize) {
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
    pub(super) fn node(&self, r: NodeRef) -> Node {
        match r.brick {
            None => self.top.nodes[r.index as usize],
            Some(b) => {
                let units = &self.bricks[b as usize].units;
                let (u, k) = ((r.index / 8) as usize, (r.index % 8) as usize);
                let value = f32::from_bits(units[u].0[k]);
                Node { value, children: if r.leaf { NONE } else { units[u + 1].0[k] } }
            }
        }
    }

    /// Child `c` of node `n` (at `depth`, referred to by `r`); `n` has children.
    #[inline]
    pub(super) fn child(r: NodeRef, n: Node, depth: usize, c: u32) -> NodeRef {
        match r.brick {
            _ if depth == BRICK_DEPTH => {
                NodeRef { brick: Some(n.children - 1), index: c, leaf: false }
            }
            None => NodeRef { brick: None, index: n.children + c, leaf: false },
            Some(_) => NodeRef { index: 8 * n.children + c, leaf: depth + 1 == DEPTH, ..r },
        }
    }

    /// Every known childless node below `r` (at `depth`, Morton prefix `p`), in Morton order.
    pub(super) fn visit_leaves(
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

    pub(super) fn visit_nodes(&self, r: NodeRef, depth: usize, f: &mut dyn FnMut(&Node, usize)) {
        let n = self.node(r);
        f(&n, depth);
        if n.children != NONE {
            for c in 0..8 {
                self.visit_nodes(Self::child(r, n, depth, c), depth + 1, f);
            }
        }
    }

    /// Emit every finest cell below a known childless node at `depth` with Morton prefix `p`.
    pub(super) fn emit_block(depth: usize, p: u64, v: f32, visit: &mut dyn FnMut(CellKey, f32)) {
        let shift = 3 * (DEPTH - depth);
        let base = p << shift;
        for off in 0..(1u64 << shift) {
            visit(CellKey::from_morton(base | off), v);
        }
    }

    /// Every known finest cell below node `r` at `depth`, Morton prefix `p`.
    pub(super) fn cells_rec(
        &self,
        r: NodeRef,
        depth: usize,
        p: u64,
        visit: &mut dyn FnMut(CellKey, f32),
    ) {
        let n = self.node(r);
        if n.children == NONE {
            if let Some(v) = n.known() {
                Self::emit_block(depth, p, v, visit);
            }
            return;
        }
        for c in 0..8 {
            self.cells_rec(Self::child(r, n, depth, c), depth + 1, p << 3 | c as u64, visit);
        }
    }

    /// Counts of the known leaves of the top arena (pruned nodes down to depth 18).
    pub(super) fn count_top(
        &self,
        i: usize,
        depth: usize,
        threshold: f32,
        out: &mut (usize, usize),
    ) {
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
    pub(super) fn box_rec(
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

    pub(super) fn coarse_rec(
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
