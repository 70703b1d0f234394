//! The `octree` backend: a pointer-free octree over the whole key extent.
//!
//! Nodes live in one arena (`Vec<Node>`, 8 bytes each); an inner node holds the index of
//! its block of 8 consecutive children. Leaves are at depth 21, the finest level; an
//! inner node holds the maximum log-odds of its known children (OctoMap's
//! `updateInnerOccupancy`), and 8 known childless children with one value are pruned
//! into their parent (OctoMap's `pruneNode`), which expands again when one of its cells
//! changes. A scan's cells arrive in Morton order, i.e. depth-first: the walk keeps the
//! path to the last cell, descends only below the depth it shares with the next one, and
//! recomputes (and prunes) each inner node once, when the walk leaves it.

use rmap_geom::{CellKey, KEY_BITS};

use crate::model::Update;
use crate::scan::ScanUpdate;
use crate::store::{CoarseKey, OccupancyStore};

/// Depth of the leaves.
const DEPTH: usize = KEY_BITS as usize;
/// `children` of a node without children (index 0 is the root, never a child).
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

/// A pointer-free octree of log-odds, 21 levels deep.
#[derive(Debug, Clone)]
pub struct Octree {
    nodes: Vec<Node>,
    /// Released child blocks (their first index), reused before the arena grows.
    free_blocks: Vec<u32>,
}

impl Default for Octree {
    fn default() -> Self {
        Self::new()
    }
}

impl Octree {
    /// An empty tree (just an unknown root).
    pub fn new() -> Self {
        Octree { nodes: vec![Node::EMPTY], free_blocks: Vec::new() }
    }

    /// Nodes in use (inner and leaf, pruned included), not counting released blocks.
    pub fn node_count(&self) -> usize {
        let mut n = 0;
        self.visit_nodes(0, 0, &mut |_, _| n += 1);
        n
    }

    /// Known leaves (childless known nodes, pruned ones counted once) — OctoMap's leaf count.
    pub fn leaf_count(&self) -> usize {
        let mut n = 0;
        self.visit_nodes(0, 0, &mut |node, _| {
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
        let mut i = 0usize;
        for d in 0..(depth as usize).min(DEPTH) {
            let n = self.nodes[i];
            if n.children == NONE {
                return n.known();
            }
            i = (n.children + digit(m, d)) as usize;
        }
        self.nodes[i].known()
    }

    fn visit_nodes(&self, i: usize, depth: usize, f: &mut dyn FnMut(&Node, usize)) {
        let n = &self.nodes[i];
        f(n, depth);
        if n.children != NONE {
            for c in 0..8 {
                self.visit_nodes(n.children as usize + c, depth + 1, f);
            }
        }
    }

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

    /// Recompute an inner node from its children: prune 8 equal known leaves, else take
    /// the maximum of the known children. A childless node is left alone.
    #[inline]
    fn recompute(&mut self, i: usize) {
        let c = self.nodes[i].children as usize;
        if c == NONE as usize {
            return;
        }
        let kids = &self.nodes[c..c + 8];
        let first = kids[0];
        let prunable = first.known().is_some()
            && kids.iter().all(|k| k.children == NONE && k.value == first.value);
        if prunable {
            self.nodes[i] = Node { value: first.value, children: NONE };
            self.free_blocks.push(c as u32);
            return;
        }
        let mut max = UNKNOWN;
        for k in kids {
            // NaN (unknown) never wins a comparison and is replaced by any known value.
            if k.value > max || max.is_nan() {
                max = if k.value.is_nan() { max } else { k.value };
            }
        }
        self.nodes[i].value = max;
    }

    /// Descend from `path[from]` to the leaf of `m`, creating and expanding nodes as
    /// needed; returns the leaf's depth reached: `DEPTH`, or less when a pruned node would
    /// not change (`would_change` false), in which case the walk stops there.
    #[inline]
    fn descend(
        &mut self,
        path: &mut [usize; DEPTH + 1],
        from: usize,
        m: u64,
        would_change: impl Fn(f32) -> bool,
    ) -> usize {
        let mut i = path[from];
        for d in from..DEPTH {
            let n = self.nodes[i];
            let children = if n.children != NONE {
                n.children
            } else if let Some(v) = n.known() {
                if !would_change(v) {
                    return d;
                }
                // Expand a pruned node: its 8 children inherit its value.
                let b = self.alloc_block(Node { value: v, children: NONE });
                self.nodes[i].children = b;
                b
            } else {
                let b = self.alloc_block(Node::EMPTY);
                self.nodes[i].children = b;
                b
            };
            i = (children + digit(m, d)) as usize;
            path[d + 1] = i;
        }
        DEPTH
    }

    /// Change one cell and fix its ancestors.
    fn modify(&mut self, key: CellKey, f: impl Fn(Option<f32>) -> f32) -> f32 {
        let m = key.morton();
        let mut path = [0usize; DEPTH + 1];
        let reached = self.descend(&mut path, 0, m, |v| f(Some(v)) != v);
        if reached < DEPTH {
            return self.nodes[path[reached]].value;
        }
        let leaf = path[DEPTH];
        let v = f(self.nodes[leaf].known());
        self.nodes[leaf].value = v;
        for d in (0..DEPTH).rev() {
            self.recompute(path[d]);
        }
        v
    }

    /// Emit every finest cell below a known childless node at `depth` with Morton prefix `p`.
    fn emit_block(depth: usize, p: u64, v: f32, visit: &mut dyn FnMut(CellKey, f32)) {
        let shift = 3 * (DEPTH - depth);
        let base = p << shift;
        for off in 0..(1u64 << shift) {
            visit(CellKey::from_morton(base | off), v);
        }
    }

    fn cells_rec(&self, i: usize, depth: usize, p: u64, visit: &mut dyn FnMut(CellKey, f32)) {
        let n = self.nodes[i];
        if n.children == NONE {
            if let Some(v) = n.known() {
                Self::emit_block(depth, p, v, visit);
            }
            return;
        }
        for c in 0..8u64 {
            self.cells_rec(n.children as usize + c as usize, depth + 1, p << 3 | c, visit);
        }
    }

    fn len_rec(&self, i: usize, depth: usize) -> usize {
        let n = self.nodes[i];
        if n.children == NONE {
            return if n.known().is_some() { 1usize << (3 * (DEPTH - depth)) } else { 0 };
        }
        (0..8).map(|c| self.len_rec(n.children as usize + c, depth + 1)).sum()
    }

    #[allow(clippy::too_many_arguments)]
    fn box_rec(
        &self,
        i: usize,
        depth: usize,
        p: u64,
        lo: [u32; 3],
        hi: [u32; 3],
        visit: &mut dyn FnMut(CellKey, f32),
    ) {
        let n = self.nodes[i];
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
        for c in 0..8u64 {
            self.box_rec(n.children as usize + c as usize, depth + 1, p << 3 | c, lo, hi, visit);
        }
    }

    fn coarse_rec(
        &self,
        i: usize,
        depth: usize,
        p: u64,
        target: usize,
        visit: &mut dyn FnMut(CoarseKey, f32),
    ) {
        let n = self.nodes[i];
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
        for c in 0..8u64 {
            self.coarse_rec(n.children as usize + c as usize, depth + 1, p << 3 | c, target, visit);
        }
    }
}

/// Changes to many cells in Morton order: keeps the path to the last cell, descends
/// only below the depth shared with the next one, and recomputes each inner node once,
/// when the walk leaves it.
struct BatchWalk {
    path: [usize; DEPTH + 1],
    /// Depth down to which `path` is the path of the previous cell.
    valid: usize,
    prev: Option<u64>,
}

impl BatchWalk {
    fn new() -> Self {
        BatchWalk { path: [0; DEPTH + 1], valid: 0, prev: None }
    }

    #[inline]
    fn step(&mut self, tree: &mut Octree, m: u64, f: impl Fn(Option<f32>) -> f32) {
        let shared = match self.prev {
            // The depth of the deepest node both cells lie below.
            Some(p) if p != m => DEPTH - 1 - ((63 - (p ^ m).leading_zeros()) / 3) as usize,
            Some(_) => DEPTH,
            None => 0,
        };
        let start = shared.min(self.valid);
        // Nodes below `start` on the old path are finished: recompute them deepest first.
        for d in (start + 1..=self.valid.min(DEPTH - 1)).rev() {
            tree.recompute(self.path[d]);
        }
        self.valid = tree.descend(&mut self.path, start, m, |v| f(Some(v)) != v);
        if self.valid == DEPTH {
            let leaf = &mut tree.nodes[self.path[DEPTH]];
            leaf.value = f(leaf.known());
        }
        self.prev = Some(m);
    }

    fn finish(self, tree: &mut Octree) {
        for d in (0..=self.valid.min(DEPTH - 1)).rev() {
            tree.recompute(self.path[d]);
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
        let mut walk = BatchWalk::new();
        scan.for_each(|key, occupied| {
            let u = if occupied { hit } else { miss };
            walk.step(self, key.morton(), |old| u.apply(old));
        });
        walk.finish(self);
    }

    fn set_cells(&mut self, cells: &[(CellKey, f32)]) {
        let mut sorted: Vec<(u64, f32)> = cells.iter().map(|(k, v)| (k.morton(), *v)).collect();
        sorted.sort_unstable_by_key(|c| c.0);
        let mut walk = BatchWalk::new();
        for (m, v) in sorted {
            walk.step(self, m, |_| v);
        }
        walk.finish(self);
    }

    fn for_each_cell(&self, visit: &mut dyn FnMut(CellKey, f32)) {
        self.cells_rec(0, 0, 0, visit);
    }

    fn len(&self) -> usize {
        self.len_rec(0, 0)
    }

    fn memory_bytes(&self) -> usize {
        std::mem::size_of::<Self>()
            + self.nodes.capacity() * std::mem::size_of::<Node>()
            + self.free_blocks.capacity() * std::mem::size_of::<u32>()
    }

    fn for_each_in_box(&self, lo: CellKey, hi: CellKey, visit: &mut dyn FnMut(CellKey, f32)) {
        if lo.x > hi.x || lo.y > hi.y || lo.z > hi.z {
            return;
        }
        self.box_rec(0, 0, 0, lo.unsigned(), hi.unsigned(), visit);
    }

    fn for_each_coarse(&self, level: u32, visit: &mut dyn FnMut(CoarseKey, f32)) {
        let target = DEPTH.saturating_sub(level as usize);
        self.coarse_rec(0, 0, 0, target, visit);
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
        let cap = t.nodes.len();
        t.update(CellKey::new(0, 0, 0), &m.hit());
        assert_eq!(t.nodes.len(), cap, "a released block is reused");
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
