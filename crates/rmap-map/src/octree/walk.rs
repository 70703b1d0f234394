//! The walks: counts, lookups by node, and the visits of cells, blocks, leaves, boxes and
//! coarse levels.

use rayon::prelude::*;

use super::{BRICK_DEPTH, Brick, CellKey, CoarseKey, DEPTH, NONE, Node, Octree};

/// Counts of a brick's known finest cells, `(≥ threshold, below)`.
pub(super) fn count_brick(brick: &Brick, threshold: f32) -> (usize, usize) {
    pub(super) fn rec(
        nodes: &[Node],
        i: usize,
        cells: usize,
        threshold: f32,
        out: &mut (usize, usize),
    ) {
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

/// A node of either tier: `brick` is `None` for the top arena.
#[derive(Debug, Clone, Copy)]
pub(super) struct NodeRef {
    pub(super) brick: Option<u32>,
    pub(super) index: u32,
}

pub(super) const ROOT: NodeRef = NodeRef { brick: None, index: 0 };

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
            Some(b) => self.bricks[b as usize].nodes[r.index as usize],
        }
    }

    /// Child `c` of node `n` (at `depth`, referred to by `r`); `n` has children.
    #[inline]
    pub(super) fn child(r: NodeRef, n: Node, depth: usize, c: u32) -> NodeRef {
        if depth == BRICK_DEPTH {
            NodeRef { brick: Some(n.children - 1), index: c }
        } else {
            NodeRef { brick: r.brick, index: n.children + c }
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

    /// Every known finest cell below node `i` of `nodes` (the top arena or a brick) at
    /// `depth`, Morton prefix `p`; below depth 18 the walk goes on in the brick's slice.
    pub(super) fn cells_rec(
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
