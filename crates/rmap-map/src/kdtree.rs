//! The `kdtree` backend: a k-d tree of grid cells, one cell per node, log-odds updated in place.
//!
//! Why not kiddo: its mutable tree keeps up to 32 points per leaf bucket and splits a full
//! bucket on the level's axis; grid cells share coordinates by the thousand (every cell of a
//! wall has the same x), so the 33rd cell with one x cannot be split off and `add` fails with
//! `UnsplittableBucket` (measured with kiddo 6.3: a 100×100 plane stops after 32 cells). Its
//! immutable tree copes with ties but cannot grow, and neither offers an exact-match lookup
//! with in-place update of the stored value.
//!
//! So this is a classic point k-d tree (Bentley 1975), the structure the thesis used: every
//! node holds one cell (key and log-odds) and splits space on axis `depth mod 3`. Ties are
//! broken by the other two coordinates (a "superkey" `(k[a], k[a+1], k[a+2])`), which makes
//! the order total, so an exact lookup follows one path no matter how many cells share a
//! coordinate. Balance is kept the scapegoat way (as ikd-Tree does): when an insertion lands
//! deeper than `log_{1/α} n`, the highest ancestor whose child outweighs `α` of its subtree is
//! rebuilt perfectly balanced by median splits. A scan that brings many new cells at once
//! (the first scan: all of them) rebuilds the whole tree instead, in place: the node array is
//! arranged so that each range's median is its root (both halves built in parallel).
//!
//! Nodes live in one `Vec` (24 bytes each: key, log-odds, two `u32` child indices).

use std::cmp::Ordering;

use rmap_geom::CellKey;

use crate::model::Update;
use crate::scan::{BLOCK_LEVEL, ScanUpdate};
use crate::store::{
    CellBlock, InPlaceOrBatch, OccupancyStore, apply_scan_in_place, set_cells_in_place,
};

const NIL: u32 = u32::MAX;

/// Weight balance: a child subtree may hold at most this share of its parent's.
const ALPHA: f64 = 0.75;

/// A scan whose new cells number at least `1/REBUILD_SHARE` of the tree rebuilds it whole.
const REBUILD_SHARE: usize = 4;

#[derive(Debug, Clone, Copy)]
struct Node {
    key: CellKey,
    value: f32,
    left: u32,
    right: u32,
}

impl Node {
    fn leaf(key: CellKey, value: f32) -> Self {
        Node { key, value, left: NIL, right: NIL }
    }
}

#[inline]
fn next_axis(axis: usize) -> usize {
    if axis == 2 { 0 } else { axis + 1 }
}

/// The superkey of `k` on `axis`: `(k[a], k[a+1], k[a+2])` packed into one `u64` (21 bits
/// each, offset to unsigned), so the order is one integer comparison.
#[inline]
fn superkey(axis: usize, k: CellKey) -> u64 {
    debug_assert!(k.is_valid(), "{k:?} outside the key range");
    let [x, y, z] = k.unsigned().map(u64::from);
    match axis {
        0 => x << 42 | y << 21 | z,
        1 => y << 42 | z << 21 | x,
        _ => z << 42 | x << 21 | y,
    }
}

/// The superkey order on `axis`: `(k[a], k[a+1], k[a+2])` lexicographically.
#[inline]
fn cmp_on(axis: usize, a: CellKey, b: CellKey) -> Ordering {
    superkey(axis, a).cmp(&superkey(axis, b))
}

/// Deepest a node may sit in a tree of `n` nodes before a rebuild: `log_{1/α} n`.
fn depth_limit(n: usize) -> usize {
    ((n.max(1) as f64).ln() / (1.0 / ALPHA).ln()).floor() as usize
}

/// A k-d tree of cells with in-place log-odds updates (see the module docs).
#[derive(Clone, Default)]
pub struct KdTreeStore {
    nodes: Vec<Node>,
    root: u32,
    // Scratch buffers kept between calls (counted by `memory_bytes`).
    path: Vec<u32>,
    ids: Vec<u32>,
}

impl std::fmt::Debug for KdTreeStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KdTreeStore").field("cells", &self.nodes.len()).finish_non_exhaustive()
    }
}

impl KdTreeStore {
    /// An empty tree.
    pub fn new() -> Self {
        KdTreeStore { nodes: Vec::new(), root: NIL, path: Vec::new(), ids: Vec::new() }
    }

    /// Height of the tree: nodes on the longest root-to-leaf path (0 when empty).
    pub fn height(&self) -> usize {
        let mut best = 0;
        let mut stack = Vec::new();
        if self.root != NIL {
            stack.push((self.root, 1usize));
        }
        while let Some((i, d)) = stack.pop() {
            best = best.max(d);
            let n = self.nodes[i as usize];
            for c in [n.left, n.right] {
                if c != NIL {
                    stack.push((c, d + 1));
                }
            }
        }
        best
    }

    fn find(&self, key: CellKey) -> Option<usize> {
        let query = [superkey(0, key), superkey(1, key), superkey(2, key)];
        let mut i = self.root;
        let mut axis = 0;
        while i != NIL {
            let n = &self.nodes[i as usize];
            i = match query[axis].cmp(&superkey(axis, n.key)) {
                Ordering::Equal => return Some(i as usize),
                Ordering::Less => n.left,
                Ordering::Greater => n.right,
            };
            axis = next_axis(axis);
        }
        None
    }

    /// Inserts a cell known to be absent, rebalancing when it lands too deep.
    fn insert_absent(&mut self, key: CellKey, value: f32) {
        let new = u32::try_from(self.nodes.len()).expect("k-d tree holds at most 2^32 - 1 cells");
        self.nodes.push(Node::leaf(key, value));
        if self.root == NIL {
            self.root = new;
            return;
        }
        let mut path = std::mem::take(&mut self.path);
        path.clear();
        let mut i = self.root;
        let mut axis = 0;
        loop {
            path.push(i);
            let n = &mut self.nodes[i as usize];
            let child =
                if cmp_on(axis, key, n.key) == Ordering::Less { &mut n.left } else { &mut n.right };
            if *child == NIL {
                *child = new;
                break;
            }
            i = *child;
            axis = next_axis(axis);
        }
        // The new node sits at depth path.len() (the root is at depth 0).
        if path.len() > depth_limit(self.nodes.len()) {
            self.rebalance_after_insert(&path, new);
        }
        self.path = path;
    }

    /// Finds the scapegoat on `path` (root first) above `new` and rebuilds its subtree.
    fn rebalance_after_insert(&mut self, path: &[u32], new: u32) {
        let mut child = new;
        let mut child_size = 1usize;
        for depth in (0..path.len()).rev() {
            let parent = path[depth];
            let p = self.nodes[parent as usize];
            let sibling = if p.left == child { p.right } else { p.left };
            let parent_size = 1 + child_size + self.subtree_size(sibling);
            if child_size as f64 > ALPHA * parent_size as f64 {
                let rebuilt = self.rebuild_subtree(parent, depth);
                match depth.checked_sub(1).map(|d| path[d]) {
                    None => self.root = rebuilt,
                    Some(grand) => {
                        let g = &mut self.nodes[grand as usize];
                        if g.left == parent {
                            g.left = rebuilt;
                        } else {
                            g.right = rebuilt;
                        }
                    }
                }
                return;
            }
            child = parent;
            child_size = parent_size;
        }
    }

    fn subtree_size(&mut self, root: u32) -> usize {
        let mut ids = std::mem::take(&mut self.ids);
        ids.clear();
        self.collect(root, &mut ids);
        let n = ids.len();
        self.ids = ids;
        n
    }

    /// Appends the node indices of the subtree at `root` to `out`.
    fn collect(&self, root: u32, out: &mut Vec<u32>) {
        if root == NIL {
            return;
        }
        let start = out.len();
        out.push(root);
        let mut next = start;
        while next < out.len() {
            let n = self.nodes[out[next] as usize];
            next += 1;
            for c in [n.left, n.right] {
                if c != NIL {
                    out.push(c);
                }
            }
        }
    }

    /// Rebuilds the subtree at `root` (at `depth`) balanced, in its own slots; returns the
    /// new subtree root.
    fn rebuild_subtree(&mut self, root: u32, depth: usize) -> u32 {
        let mut ids = std::mem::take(&mut self.ids);
        ids.clear();
        self.collect(root, &mut ids);
        let new_root = self.build(&mut ids, depth % 3);
        self.ids = ids;
        new_root
    }

    /// Links the nodes `ids` into a balanced k-d tree whose root splits on `axis`.
    fn build(&mut self, ids: &mut [u32], axis: usize) -> u32 {
        if ids.is_empty() {
            return NIL;
        }
        let mid = ids.len() / 2;
        let nodes = &self.nodes;
        ids.select_nth_unstable_by_key(mid, |&i| superkey(axis, nodes[i as usize].key));
        let root = ids[mid];
        let (left, rest) = ids.split_at_mut(mid);
        let l = self.build(left, next_axis(axis));
        let r = self.build(&mut rest[1..], next_axis(axis));
        let n = &mut self.nodes[root as usize];
        n.left = l;
        n.right = r;
        root
    }

    /// Rebuilds the whole tree balanced, in place: each range's median node is its root,
    /// so the array itself is the tree (no index indirection while building).
    fn rebuild_all(&mut self) {
        assert!(
            u32::try_from(self.nodes.len()).is_ok_and(|n| n < NIL),
            "k-d tree holds at most 2^32 - 2 cells"
        );
        self.root = build_in_place(&mut self.nodes, 0, 0);
    }
}

/// Below this many nodes a range is built on the current thread.
const PARALLEL_BUILD: usize = 1 << 16;

/// Arranges `nodes` (which sit at `base..` in the whole array) into a balanced k-d tree whose
/// root splits on `axis`; returns the root's index. The shape depends only on the cells, not
/// on their order or the thread count: each range's median (by the superkey, unique per cell)
/// is its root, the smaller cells before it, the greater after.
///
/// While a range is arranged, its nodes' child slots (not yet linked) hold their superkey on
/// the range's axis, so the selection compares one stored integer instead of building two
/// superkeys per comparison; linking the children overwrites them.
fn build_in_place(nodes: &mut [Node], base: u32, axis: usize) -> u32 {
    if nodes.is_empty() {
        return NIL;
    }
    for n in nodes.iter_mut() {
        let s = superkey(axis, n.key);
        (n.left, n.right) = ((s >> 32) as u32, s as u32);
    }
    let mid = nodes.len() / 2;
    nodes.select_nth_unstable_by_key(mid, |n| u64::from(n.left) << 32 | u64::from(n.right));
    let (left, rest) = nodes.split_at_mut(mid);
    let (root, right) = rest.split_at_mut(1);
    let next = next_axis(axis);
    let right_base = base + mid as u32 + 1;
    let (l, r) = if left.len() + right.len() > PARALLEL_BUILD {
        rayon::join(|| build_in_place(left, base, next), || build_in_place(right, right_base, next))
    } else {
        (build_in_place(left, base, next), build_in_place(right, right_base, next))
    };
    root[0].left = l;
    root[0].right = r;
    base + mid as u32
}

impl InPlaceOrBatch for KdTreeStore {
    fn value_mut(&mut self, key: CellKey) -> Option<&mut f32> {
        self.find(key).map(|i| &mut self.nodes[i].value)
    }

    /// One by one, or, when they are many against the tree, by rebuilding the whole tree
    /// balanced with them.
    fn add_new(&mut self, fresh: Vec<(CellKey, f32)>) {
        if fresh.len() * REBUILD_SHARE >= self.nodes.len() {
            self.nodes.reserve_exact(fresh.len());
            self.nodes.extend(fresh.into_iter().map(|(k, v)| Node::leaf(k, v)));
            self.rebuild_all();
        } else {
            for (k, v) in fresh {
                self.insert_absent(k, v);
            }
        }
    }
}

impl OccupancyStore for KdTreeStore {
    fn tree_height(&self) -> Option<usize> {
        Some(self.height())
    }

    fn name(&self) -> &'static str {
        "kdtree"
    }

    fn get(&self, key: CellKey) -> Option<f32> {
        self.find(key).map(|i| self.nodes[i].value)
    }

    fn set(&mut self, key: CellKey, value: f32) {
        match self.find(key) {
            Some(i) => self.nodes[i].value = value,
            None => self.insert_absent(key, value),
        }
    }

    fn update(&mut self, key: CellKey, update: &Update) -> f32 {
        match self.find(key) {
            Some(i) => {
                let v = update.apply(Some(self.nodes[i].value));
                self.nodes[i].value = v;
                v
            }
            None => {
                let v = update.apply(None);
                self.insert_absent(key, v);
                v
            }
        }
    }

    fn apply_scan(&mut self, scan: &ScanUpdate, hit: &Update, miss: &Update) {
        apply_scan_in_place(self, scan, hit, miss);
    }

    fn set_cells(&mut self, cells: &[(CellKey, f32)]) {
        set_cells_in_place(self, cells);
    }

    /// Into an empty tree (loading a map file) the blocks' cells become the nodes as they
    /// come, in Morton order, and the tree is built once: no sort by key first, no lookup
    /// per cell. The balanced tree depends only on the set of cells (each range's median is
    /// its root), so it is the tree the insertion built. Into a tree that holds cells, known
    /// cells are overwritten in place and new ones added as a scan adds them.
    fn set_blocks(&mut self, blocks: Vec<CellBlock>) {
        if !self.nodes.is_empty() {
            let mut fresh = Vec::new();
            for b in &blocks {
                for (bit, &value) in b.known.iter().zip(&b.values) {
                    let key = CellKey::from_morton(b.code << (3 * BLOCK_LEVEL) | bit as u64);
                    match self.value_mut(key) {
                        Some(v) => *v = value,
                        None => fresh.push((key, value)),
                    }
                }
            }
            self.add_new(fresh);
            return;
        }
        let n: usize = blocks.iter().map(|b| b.values.len()).sum();
        // One pass into the exact allocation: rayon's unindexed collect would gather
        // per-thread lists and copy them into place, twice the memory.
        let mut nodes = Vec::with_capacity(n);
        for b in &blocks {
            let base = b.code << (3 * BLOCK_LEVEL);
            for (bit, &v) in b.known.iter().zip(&b.values) {
                nodes.push(Node::leaf(CellKey::from_morton(base | bit as u64), v));
            }
        }
        drop(blocks);
        self.nodes = nodes;
        self.rebuild_all();
    }

    fn for_each_cell(&self, visit: &mut dyn FnMut(CellKey, f32)) {
        for n in &self.nodes {
            visit(n.key, n.value);
        }
    }

    fn len(&self) -> usize {
        self.nodes.len()
    }

    fn memory_bytes(&self) -> usize {
        std::mem::size_of::<Self>()
            + self.nodes.capacity() * std::mem::size_of::<Node>()
            + (self.path.capacity() + self.ids.capacity()) * std::mem::size_of::<u32>()
    }

    fn for_each_in_box(&self, lo: CellKey, hi: CellKey, visit: &mut dyn FnMut(CellKey, f32)) {
        // Left subtrees hold keys with k[a] ≤ node's k[a], right ones k[a] ≥ it.
        let mut stack = Vec::new();
        if self.root != NIL {
            stack.push((self.root, 0usize));
        }
        while let Some((i, axis)) = stack.pop() {
            let n = self.nodes[i as usize];
            let k = n.key;
            if (lo.x..=hi.x).contains(&k.x)
                && (lo.y..=hi.y).contains(&k.y)
                && (lo.z..=hi.z).contains(&k.z)
            {
                visit(k, n.value);
            }
            let split = k.axis(axis);
            if n.left != NIL && lo.axis(axis) <= split {
                stack.push((n.left, next_axis(axis)));
            }
            if n.right != NIL && hi.axis(axis) >= split {
                stack.push((n.right, next_axis(axis)));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scan::BlockMask;

    fn model() -> (Update, Update) {
        let hit = Update { delta: 0.847_298, min: -2.0, max: 3.5 };
        let miss = Update { delta: -0.405_465, min: -2.0, max: 3.5 };
        (hit, miss)
    }

    /// Every node's subtree respects the superkey split of its axis.
    fn check_invariant(t: &KdTreeStore) {
        fn walk(t: &KdTreeStore, i: u32, axis: usize, count: &mut usize) {
            if i == NIL {
                return;
            }
            *count += 1;
            let n = t.nodes[i as usize];
            let mut ids = Vec::new();
            t.collect(n.left, &mut ids);
            for &c in &ids {
                assert_eq!(cmp_on(axis, t.nodes[c as usize].key, n.key), Ordering::Less);
            }
            ids.clear();
            t.collect(n.right, &mut ids);
            for &c in &ids {
                assert_eq!(cmp_on(axis, t.nodes[c as usize].key, n.key), Ordering::Greater);
            }
            walk(t, n.left, next_axis(axis), count);
            walk(t, n.right, next_axis(axis), count);
        }
        let mut count = 0;
        walk(t, t.root, 0, &mut count);
        assert_eq!(count, t.len(), "every node reachable exactly once");
    }

    #[test]
    fn a_plane_of_cells_sharing_coordinates_stays_balanced() {
        // The case kiddo's bucketed tree fails on: thousands of cells with one z, and rows
        // sharing x, inserted in ray-like sequential order.
        let mut t = KdTreeStore::new();
        let (hit, _) = model();
        for x in 0..100 {
            for y in 0..100 {
                t.update(CellKey::new(x, y, 7), &hit);
            }
        }
        assert_eq!(t.len(), 10_000);
        check_invariant(&t);
        let limit = depth_limit(t.len()) + 1;
        assert!(t.height() <= limit, "height {} > {limit}", t.height());
        for x in 0..100 {
            for y in 0..100 {
                assert_eq!(t.get(CellKey::new(x, y, 7)), Some(hit.delta));
            }
        }
        assert_eq!(t.get(CellKey::new(0, 0, 8)), None);
    }

    #[test]
    fn updates_accumulate_in_place_and_clamp() {
        let mut t = KdTreeStore::new();
        let (hit, miss) = model();
        let k = CellKey::new(-5, 3, 1_000_000);
        for _ in 0..10 {
            t.update(k, &hit);
        }
        assert_eq!(t.get(k), Some(3.5));
        assert_eq!(t.len(), 1);
        t.update(k, &miss);
        assert_eq!(t.get(k), Some(3.5 + miss.delta));
        t.set(k, -1.0);
        assert_eq!(t.get(k), Some(-1.0));
    }

    #[test]
    fn box_query_matches_a_filter() {
        let mut t = KdTreeStore::new();
        let (hit, _) = model();
        for i in 0..2000i32 {
            // A scrambled but deterministic cloud with many shared coordinates.
            let k = CellKey::new((i * 7919) % 37 - 18, (i * 104_729) % 23 - 11, i % 5);
            t.update(k, &hit);
        }
        check_invariant(&t);
        let (lo, hi) = (CellKey::new(-4, -3, 1), CellKey::new(6, 2, 3));
        let mut got = Vec::new();
        t.for_each_in_box(lo, hi, &mut |k, _| got.push(k));
        let mut want = Vec::new();
        t.for_each_cell(&mut |k, _| {
            if (lo.x..=hi.x).contains(&k.x)
                && (lo.y..=hi.y).contains(&k.y)
                && (lo.z..=hi.z).contains(&k.z)
            {
                want.push(k);
            }
        });
        got.sort();
        want.sort();
        assert!(!want.is_empty());
        assert_eq!(got, want);
    }

    #[test]
    fn passes_the_conformance_suite() {
        crate::testkit::conformance(KdTreeStore::new);
    }

    #[test]
    fn set_cells_loads_in_bulk_and_overwrites() {
        crate::testkit::set_cells_bulk_then_small(KdTreeStore::new());
    }

    /// The store's cells as a map file holds them: blocks in code order.
    fn blocks_of(s: &dyn OccupancyStore) -> Vec<CellBlock> {
        let mut blocks = Vec::new();
        s.for_each_block(&mut |code, known, values| {
            blocks.push(CellBlock { code, known: *known, values: values.to_vec() });
        });
        blocks
    }

    /// `(key, value, left, right)` of every node, in array order, and the root.
    fn layout(t: &KdTreeStore) -> (Vec<(CellKey, f32, u32, u32)>, u32) {
        (t.nodes.iter().map(|n| (n.key, n.value, n.left, n.right)).collect(), t.root)
    }

    /// A balanced tree built the plain way: sort each range by the superkey of its axis,
    /// its middle cell is its root.
    fn reference_build(nodes: &mut [Node], base: u32, axis: usize) -> u32 {
        if nodes.is_empty() {
            return NIL;
        }
        nodes.sort_by_key(|n| superkey(axis, n.key));
        let mid = nodes.len() / 2;
        let (left, rest) = nodes.split_at_mut(mid);
        let (root, right) = rest.split_at_mut(1);
        root[0].left = reference_build(left, base, next_axis(axis));
        root[0].right = reference_build(right, base + mid as u32 + 1, next_axis(axis));
        base + mid as u32
    }

    /// A scan of `n` cells or so: a slab of free cells and an occupied wall.
    fn slab_scan(n: i32) -> ScanUpdate {
        let side = (n as f64 / 8.0).sqrt() as i32;
        let mut free = Vec::new();
        for x in -side / 2..side / 2 {
            for y in -side / 3..side - side / 3 {
                for z in -3..5 {
                    // Holes, so that blocks are partly known.
                    if (x * 31 + y * 17 + z * 7).rem_euclid(11) != 0 {
                        free.push(CellKey::new(x, y, z));
                    }
                }
            }
        }
        let wall: Vec<CellKey> = (-side..side).map(|y| CellKey::new(side, y, 1)).collect();
        ScanUpdate::from_keys(&free, &wall)
    }

    #[test]
    fn the_balanced_tree_depends_only_on_the_cells() {
        // More cells than PARALLEL_BUILD, so both halves of the top ranges build in parallel.
        let (hit, miss) = model();
        let mut t = KdTreeStore::new();
        t.apply_scan(&slab_scan(200_000), &hit, &miss);
        assert!(t.len() > 2 * PARALLEL_BUILD, "{} cells", t.len());
        check_invariant(&t);
        // The same cells in another order (reversed, then rotated), built again, and built
        // by sorting every range.
        let mut other = t.clone();
        other.nodes.reverse();
        other.nodes.rotate_left(12_345);
        other.rebuild_all();
        assert_eq!(layout(&other), layout(&t));
        let mut plain = t.nodes.clone();
        let root = reference_build(&mut plain, 0, 0);
        let plain = KdTreeStore { nodes: plain, root, ..KdTreeStore::new() };
        assert_eq!(layout(&plain), layout(&t));
    }

    #[test]
    fn set_blocks_builds_the_tree_the_insertion_built_and_overwrites() {
        let (hit, miss) = model();
        let mut t = KdTreeStore::new();
        t.apply_scan(&slab_scan(100_000), &hit, &miss);
        let blocks = blocks_of(&t);
        assert!(blocks.iter().any(|b| b.values.len() < 512) && blocks.len() > 100);
        let mut loaded = KdTreeStore::new();
        loaded.set_blocks(blocks.clone());
        assert_eq!(layout(&loaded), layout(&t));
        // Over known cells: every fourth block again with other values, and a new block.
        let mut more: Vec<CellBlock> = blocks
            .iter()
            .step_by(4)
            .map(|b| CellBlock { values: b.values.iter().map(|v| v + 0.5).collect(), ..b.clone() })
            .collect();
        let far = CellKey::new(5000, -5000, 40);
        let known = BlockMask::single(0);
        more.push(CellBlock { code: far.morton() >> (3 * BLOCK_LEVEL), known, values: vec![1.25] });
        let mut want = std::collections::BTreeMap::new();
        for b in blocks.iter().chain(&more) {
            for (bit, &v) in b.known.iter().zip(&b.values) {
                want.insert(CellKey::from_morton(b.code << (3 * BLOCK_LEVEL) | bit as u64), v);
            }
        }
        assert_eq!(CellKey::from_morton(more.last().unwrap().code << (3 * BLOCK_LEVEL)), far);
        more.sort_by_key(|b| b.code);
        assert!(more.windows(2).all(|w| w[0].code < w[1].code), "a block of its own");
        loaded.set_blocks(more);
        check_invariant(&loaded);
        let mut got = std::collections::BTreeMap::new();
        loaded.for_each_cell(&mut |k, v| {
            got.insert(k, v);
        });
        assert_eq!(got, want);
        assert_eq!(loaded.get(far), Some(1.25));
    }
}
