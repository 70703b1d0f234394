//! The `rtree` backend: the RMAP occupancy grid of the thesis (section 3.1), an R-tree of
//! cell cuboids with their log-odds.
//!
//! A cuboid that overlaps a stored one updates it instead of being added. Where a cuboid
//! sits is the [`RTreeAnchor`]: by default it snaps to the grid (cell `k` spans
//! `[k·size, (k+1)·size]`), so the R-tree holds exactly the cells the octree, hash table and
//! k-d tree hold; with [`RTreeAnchor::Point`] each occupied cuboid is centred on its scan
//! point, as in the thesis, and free cuboids stay on the grid cells the rays cross.
//!
//! How new cuboids go in is the [`RTreeBuild`]:
//! * [`RTreeBuild::Bulk`] (grid anchor): a packed R-tree of our own. Its leaves are the
//!   cells in Morton order, sixteen to a leaf node, and every level above packs sixteen nodes
//!   of the level below into one with their bounding box (space-filling-curve packing,
//!   Kamel and Faloutsos 1993, with the Z curve). A scan's cells arrive in Morton order
//!   too, so integrating a scan is one merge of two sorted lists (known cells updated, new
//!   ones slotted in) and a repacking of the boxes, level by level in parallel: linear time,
//!   no per-cell descent, no sequential partitioning. rstar cannot do this: its bulk load
//!   (OMT) is sequential, and it offers no way to build a tree from nodes built elsewhere
//!   (`ParentNode::new_parent` is crate-private in 0.14), so subtrees built on other threads
//!   cannot be joined under one root. The boxes are in cell-key units (the cuboid of a leaf
//!   is its cell), so the tree answers point and box queries by descending boxes as any
//!   R-tree does.
//! * [`RTreeBuild::Incremental`]: rstar's R*-tree, one cuboid at a time with its R*
//!   insertion heuristics (choose-subtree, forced reinsertion, split), the tree the thesis
//!   measured and blames for Fig. 3.3's growth. Point-anchored cuboids always go in this way:
//!   whether a new cuboid overlaps a stored one depends on the cuboids added before it in
//!   the same scan.
//!
//! With grid anchoring the stored cuboids never overlap, so the cuboid of a cell is the one
//! containing the cell's centre: a point query.
//!
//! The files by job: `packed.rs` the packed tree (its boxes, lookups, box queries),
//! `merge.rs` changing it (scans and map files merged in Morton order, single changes, the
//! leaves streamed as blocks), `incremental.rs` rstar's tree and how a cell's cuboid is found
//! in it; this file the store over both.

use std::collections::HashSet;

use rayon::prelude::*;
use rmap_geom::{CellKey, Grid, Point3};
use rstar::{AABB, ParentNode, RTree, RTreeNode};

use crate::model::Update;
use crate::scan::{BLOCK_LEVEL, BlockMask, ScanUpdate};
use crate::store::{
    CellBlock, OccupancyStore, apply_scan_in_place, block_cells, set_cells_in_place,
};

mod incremental;
mod merge;
mod packed;

use crate::store::for_each_block_sorted;
use incremental::{CellTree, Cuboid, RStarCells, arr, rstar_cell};
use merge::{Change, scan_codes};
#[cfg(test)]
use packed::{FANOUT, KeyBox};
use packed::{Leaf, PackedTree};

/// Where the R-tree places a cell's cuboid (`rmap insert --rtree-anchor grid|point`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum RTreeAnchor {
    /// Snapped to the grid: the same cells as every other structure.
    #[default]
    Grid,
    /// Centred on the scan point (the thesis's RMAP grid); free cells stay on the grid.
    Point,
}

flag_names!(RTreeAnchor, "R-tree anchor", { Grid => "grid", Point => "point" });

/// How the R-tree takes in new cuboids (`rmap insert --rtree-build bulk|incremental`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum RTreeBuild {
    /// Packed: every scan merged into a Morton-ordered, bulk-packed tree (see the module docs).
    #[default]
    Bulk,
    /// One cuboid at a time with rstar's R* insertion (the thesis's R-tree).
    Incremental,
}

flag_names!(RTreeBuild, "R-tree build", { Bulk => "bulk", Incremental => "incremental" });

/// Where the cuboids live: the packed tree or rstar's R*-tree.
enum Cells {
    Packed(PackedTree),
    RStar(CellTree),
}

/// An R-tree of cell cuboids with their log-odds (see the module docs).
pub struct RTreeStore {
    cells: Cells,
    grid: Grid,
    anchor: RTreeAnchor,
    build: RTreeBuild,
    /// Cuboids (by key) already updated in the current point-anchored scan.
    touched: HashSet<CellKey>,
}

impl std::fmt::Debug for RTreeStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RTreeStore")
            .field("cells", &self.len())
            .field("grid", &self.grid)
            .field("anchor", &self.anchor)
            .field("build", &self.build)
            .finish_non_exhaustive()
    }
}

impl RTreeStore {
    /// An empty R-tree over `grid`'s cells, placing cuboids as `anchor` says, bulk-built.
    pub fn new(grid: Grid, anchor: RTreeAnchor) -> Self {
        Self::with_build(grid, anchor, RTreeBuild::Bulk)
    }

    /// An empty R-tree that takes in new cuboids as `build` says. Point-anchored cuboids
    /// always go in one at a time (see the module docs): `build` is then
    /// [`RTreeBuild::Incremental`] whatever was asked.
    pub fn with_build(grid: Grid, anchor: RTreeAnchor, build: RTreeBuild) -> Self {
        let build = if anchor == RTreeAnchor::Point { RTreeBuild::Incremental } else { build };
        let cells = match build {
            RTreeBuild::Bulk => Cells::Packed(PackedTree::default()),
            RTreeBuild::Incremental => Cells::RStar(RTree::new_with_params()),
        };
        RTreeStore { cells, grid, anchor, build, touched: HashSet::new() }
    }

    /// The anchoring in use.
    pub fn anchor(&self) -> RTreeAnchor {
        self.anchor
    }

    /// How new cuboids go in.
    pub fn build(&self) -> RTreeBuild {
        self.build
    }

    /// The grid the cuboids are sized (and, by default, placed) by.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// Height of the R-tree: levels from the root to the cuboids (0 when empty).
    pub fn height(&self) -> usize {
        fn depth(n: &ParentNode<Cuboid>) -> usize {
            1 + n
                .children()
                .iter()
                .map(|c| match c {
                    RTreeNode::Leaf(_) => 0,
                    RTreeNode::Parent(p) => depth(p),
                })
                .max()
                .unwrap_or(0)
        }
        match &self.cells {
            Cells::Packed(p) => p.levels.len(),
            Cells::RStar(t) => {
                if t.size() == 0 {
                    0
                } else {
                    depth(t.root())
                }
            }
        }
    }

    /// The stored cuboids as (min corner, max corner, log-odds), sorted by cell key.
    pub fn cuboids(&self) -> Vec<(Point3, Point3, f32)> {
        match &self.cells {
            Cells::Packed(p) => {
                let mut all: Vec<(CellKey, f32)> =
                    p.cells.iter().map(|c| (CellKey::from_morton(c.code), c.value)).collect();
                all.sort_unstable_by_key(|c| c.0);
                all.iter()
                    .map(|&(k, v)| {
                        let b = self.grid.cell_box(k);
                        (b.min, b.max, v)
                    })
                    .collect()
            }
            Cells::RStar(t) => {
                let mut all: Vec<&Cuboid> = t.iter().collect();
                all.sort_unstable_by_key(|c| c.key);
                all.iter()
                    .map(|c| (Point3::from(c.min()), Point3::from(c.max()), c.value))
                    .collect()
            }
        }
    }

    fn node_bytes(node: &ParentNode<Cuboid>) -> usize {
        // rstar does not expose its node vectors' capacity, so each node is counted at its
        // length: nodes made by insertion may hold up to MAX_SIZE + 1 slots. A lower bound;
        // the benches show the live heap beside it.
        let own = std::mem::size_of_val(node.children());
        own + node
            .children()
            .iter()
            .map(|c| match c {
                RTreeNode::Leaf(_) => 0,
                RTreeNode::Parent(p) => Self::node_bytes(p),
            })
            .sum::<usize>()
    }

    /// With [`RTreeAnchor::Point`] and the scan's hit points: every hit point updates the
    /// stored cuboid it overlaps most, or adds a cuboid centred on it; then every free cell
    /// updates the stored cuboid it overlaps most, or adds its grid cuboid. Each stored
    /// cuboid changes at most once per scan and hits go first, so occupied wins.
    fn apply_point_anchored(
        &mut self,
        scan: &ScanUpdate,
        hits: &[Point3],
        hit: &Update,
        miss: &Update,
    ) {
        let mut touched = std::mem::take(&mut self.touched);
        touched.clear();
        let half = self.grid.cell_size().map(|s| s / 2.0);
        let grid = self.grid;
        let Cells::RStar(tree) = &mut self.cells else { return };
        let mut t = RStarCells { tree, grid: &self.grid, anchor: self.anchor };
        for p in hits {
            let lo = [p.x - half[0], p.y - half[1], p.z - half[2]];
            let hi = [p.x + half[0], p.y + half[1], p.z + half[2]];
            if let Some(c) = t.best_overlapping(lo, hi) {
                if touched.insert(c.key) {
                    c.value = hit.apply(Some(c.value));
                }
                continue;
            }
            // The driver passes points inside the extent; one outside is skipped rather
            // than given a wrapped key.
            let Ok(key) = grid.key(p) else { continue };
            t.tree.insert(Cuboid::from_corners(lo, hi, key, hit.apply(None)));
            touched.insert(key);
        }
        for key in scan.free_keys() {
            match t.cell_mut(key) {
                Some(c) => {
                    if touched.insert(c.key) {
                        c.value = miss.apply(Some(c.value));
                    }
                }
                None => {
                    t.tree.insert(Cuboid::new(&grid.cell_box(key), key, miss.apply(None)));
                    touched.insert(key);
                }
            }
        }
        self.touched = touched;
    }
}

impl OccupancyStore for RTreeStore {
    fn tree_height(&self) -> Option<usize> {
        Some(self.height())
    }

    fn name(&self) -> &'static str {
        "rtree"
    }

    fn get(&self, key: CellKey) -> Option<f32> {
        match &self.cells {
            Cells::Packed(p) => p.find(key).map(|i| p.cells[i].value),
            Cells::RStar(t) => rstar_cell(t, &self.grid, self.anchor, key).map(|c| c.value),
        }
    }

    fn set(&mut self, key: CellKey, value: f32) {
        self.change_one(key, Change::Set(value));
    }

    fn update(&mut self, key: CellKey, update: &Update) -> f32 {
        self.change_one(key, Change::Update(update))
    }

    /// Packed: one merge (see the module docs). rstar: known cuboids updated in place, new
    /// ones inserted one by one; point-anchored with the scan's hit points, see
    /// [`ScanUpdate::hit_points`] (without them hits go on the grid cells).
    fn apply_scan(&mut self, scan: &ScanUpdate, hit: &Update, miss: &Update) {
        if self.anchor == RTreeAnchor::Point
            && let Some(hits) = scan.hit_points()
        {
            self.apply_point_anchored(scan, hits, hit, miss);
            return;
        }
        match &mut self.cells {
            Cells::Packed(p) => {
                let new = scan.free_len() + scan.occupied_len();
                p.merge(scan_codes(scan, hit, miss), new);
            }
            Cells::RStar(tree) => {
                let mut t = RStarCells { tree, grid: &self.grid, anchor: self.anchor };
                apply_scan_in_place(&mut t, scan, hit, miss);
            }
        }
    }

    fn set_cells(&mut self, cells: &[(CellKey, f32)]) {
        match &mut self.cells {
            Cells::Packed(p) => {
                let mut coded: Vec<(u64, f32)> =
                    cells.iter().map(|&(k, v)| (k.morton(), v)).collect();
                coded.par_sort_unstable_by_key(|c| c.0);
                let n = coded.len();
                p.merge(coded.into_iter().map(|(c, v)| (c, Change::Set(v))), n);
            }
            Cells::RStar(tree) => {
                let mut t = RStarCells { tree, grid: &self.grid, anchor: self.anchor };
                set_cells_in_place(&mut t, cells);
            }
        }
    }

    /// Packed: the blocks' cells are already in Morton order, the leaves' order, so an empty
    /// tree takes them as its leaves and packs the boxes once, and a tree that holds cells
    /// merges them in one pass; no sort. rstar: cell by cell, as [`OccupancyStore::set_cells`].
    fn set_blocks(&mut self, blocks: Vec<CellBlock>) {
        match &mut self.cells {
            Cells::Packed(p) if p.cells.is_empty() => {
                let n: usize = blocks.iter().map(|b| b.values.len()).sum();
                // One pass into the exact allocation: rayon's unindexed collect would
                // gather per-thread lists and copy them into place, twice the memory.
                let mut cells = Vec::with_capacity(n);
                for b in &blocks {
                    let base = b.code << (3 * BLOCK_LEVEL);
                    for (bit, &value) in b.known.iter().zip(&b.values) {
                        cells.push(Leaf { code: base | bit as u64, value });
                    }
                }
                drop(blocks);
                p.cells = cells;
                p.repack();
            }
            Cells::Packed(p) => {
                let n: usize = blocks.iter().map(|b| b.values.len()).sum();
                let mut incoming = Vec::with_capacity(n);
                for b in &blocks {
                    let base = b.code << (3 * BLOCK_LEVEL);
                    for (bit, &v) in b.known.iter().zip(&b.values) {
                        incoming.push((base | bit as u64, Change::Set(v)));
                    }
                }
                drop(blocks);
                p.merge(incoming.into_iter(), n);
            }
            Cells::RStar(_) => self.set_cells(&block_cells(blocks)),
        }
    }

    /// Packed: the leaves are in Morton order, so they are the blocks as they come (writing
    /// a map file streams them, with no list of the cells and no sort). rstar: the default.
    fn for_each_block(&self, visit: &mut dyn FnMut(u64, &BlockMask, &[f32])) {
        let Cells::Packed(p) = &self.cells else {
            let mut cells: Vec<(u64, f32)> = Vec::with_capacity(self.len());
            self.for_each_cell(&mut |k, v| cells.push((k.morton(), v)));
            cells.par_sort_unstable_by_key(|c| c.0);
            return for_each_block_sorted(cells.iter().copied(), visit);
        };
        for_each_block_sorted(p.cells.iter().map(|c| (c.code, c.value)), visit);
    }

    fn for_each_cell(&self, visit: &mut dyn FnMut(CellKey, f32)) {
        match &self.cells {
            Cells::Packed(p) => {
                for c in &p.cells {
                    visit(CellKey::from_morton(c.code), c.value);
                }
            }
            Cells::RStar(t) => {
                for c in t.iter() {
                    visit(c.key, c.value);
                }
            }
        }
    }

    fn len(&self) -> usize {
        match &self.cells {
            Cells::Packed(p) => p.cells.len(),
            Cells::RStar(t) => t.size(),
        }
    }

    fn memory_bytes(&self) -> usize {
        let cells = match &self.cells {
            Cells::Packed(p) => p.memory_bytes(),
            // The root lives inside the RTree value; every other node inside its parent's slots.
            Cells::RStar(t) => Self::node_bytes(t.root()),
        };
        std::mem::size_of::<Self>()
            + cells
            + self.touched.capacity() * (std::mem::size_of::<CellKey>() + 1)
    }

    fn for_each_in_box(&self, lo: CellKey, hi: CellKey, visit: &mut dyn FnMut(CellKey, f32)) {
        let t = match &self.cells {
            Cells::Packed(p) => return p.for_each_in_box(lo, hi, visit),
            Cells::RStar(t) => t,
        };
        let b_lo = self.grid.cell_box(lo);
        let b_hi = self.grid.cell_box(hi);
        let env = AABB::from_corners(arr(&b_lo.min), arr(&b_hi.max));
        for c in t.locate_in_envelope_intersecting(env) {
            let k = c.key;
            if (lo.x..=hi.x).contains(&k.x)
                && (lo.y..=hi.y).contains(&k.y)
                && (lo.z..=hi.z).contains(&k.z)
            {
                visit(k, c.value);
            }
        }
    }
}

impl RTreeStore {
    fn change_one(&mut self, key: CellKey, change: Change<'_>) -> f32 {
        match &mut self.cells {
            Cells::Packed(p) => p.change_one(key, change),
            Cells::RStar(tree) => {
                let grid = &self.grid;
                let mut t = RStarCells { tree, grid, anchor: self.anchor };
                match t.cell_mut(key) {
                    Some(c) => {
                        c.value = change.apply(Some(c.value));
                        c.value
                    }
                    None => {
                        let v = change.apply(None);
                        t.tree.insert(Cuboid::new(&grid.cell_box(key), key, v));
                        v
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn updates() -> (Update, Update) {
        let hit = Update { delta: 0.847_298, min: -2.0, max: 3.5 };
        let miss = Update { delta: -0.405_465, min: -2.0, max: 3.5 };
        (hit, miss)
    }

    #[test]
    fn anchor_parses_and_prints() {
        assert_eq!("grid".parse::<RTreeAnchor>(), Ok(RTreeAnchor::Grid));
        assert_eq!("point".parse::<RTreeAnchor>(), Ok(RTreeAnchor::Point));
        assert!("centre".parse::<RTreeAnchor>().is_err());
        assert_eq!(RTreeAnchor::default().to_string(), "grid");
    }

    #[test]
    fn grid_cuboids_update_instead_of_duplicating() {
        let grid = Grid::cubic(0.1).unwrap();
        let mut t = RTreeStore::new(grid, RTreeAnchor::Grid);
        let (hit, miss) = updates();
        // Neighbours touch but do not overlap: each is its own cuboid.
        for x in -3..3 {
            t.update(CellKey::new(x, 0, 0), &hit);
        }
        t.update(CellKey::new(0, 0, 0), &miss);
        assert_eq!(t.len(), 6);
        assert_eq!(t.get(CellKey::new(0, 0, 0)), Some(hit.delta + miss.delta));
        assert_eq!(t.get(CellKey::new(-3, 0, 0)), Some(hit.delta));
        assert_eq!(t.get(CellKey::new(3, 0, 0)), None);
        let cuboids = t.cuboids();
        assert!((cuboids[0].0.x - -0.3).abs() < 1e-12 && (cuboids[0].1.x - -0.2).abs() < 1e-12);
    }

    #[test]
    fn point_anchored_cuboids_centre_on_their_points_and_absorb_overlaps() {
        let grid = Grid::cubic(0.1).unwrap();
        let mut t = RTreeStore::new(grid, RTreeAnchor::Point);
        let (hit, miss) = updates();
        let scan = |hits: &[Point3]| ScanUpdate::from_keys(&[], &[]).with_hit_points(hits.to_vec());
        // Two points 0.04 m apart: the second overlaps the first's cuboid, in the same scan
        // it is not updated twice.
        let p = [Point3::new(0.123, 0.0, 0.0), Point3::new(0.163, 0.0, 0.0)];
        t.apply_scan(&scan(&p), &hit, &miss);
        assert_eq!(t.len(), 1);
        let (lo, hi, v) = t.cuboids()[0];
        assert!((lo.x - 0.073).abs() < 1e-12 && (hi.x - 0.173).abs() < 1e-12);
        assert_eq!(v, hit.delta);
        // Next scan: the overlapping point updates it.
        t.apply_scan(&scan(&p[1..]), &hit, &miss);
        assert_eq!(t.len(), 1);
        assert_eq!(t.cuboids()[0].2, hit.apply(Some(hit.delta)));
        // A free grid cell overlapping it is absorbed too; one that does not is added.
        let free = ScanUpdate::from_keys(&[CellKey::new(0, 0, 0), CellKey::new(5, 0, 0)], &[])
            .with_hit_points(Vec::new());
        t.apply_scan(&free, &hit, &miss);
        assert_eq!(t.len(), 2);
        assert_eq!(t.get(CellKey::new(5, 0, 0)), Some(miss.delta));
    }

    #[test]
    fn passes_the_conformance_suite_with_either_anchor_and_build() {
        let grid = Grid::cubic(0.1).unwrap();
        for build in [RTreeBuild::Bulk, RTreeBuild::Incremental] {
            crate::testkit::conformance(|| RTreeStore::with_build(grid, RTreeAnchor::Grid, build));
        }
        // Through the key-based trait calls every cuboid is a grid cell, whatever the anchor.
        crate::testkit::conformance(|| RTreeStore::new(grid, RTreeAnchor::Point));
    }

    #[test]
    fn set_cells_loads_in_bulk_and_overwrites() {
        for build in [RTreeBuild::Bulk, RTreeBuild::Incremental] {
            let grid = Grid::cubic(0.1).unwrap();
            crate::testkit::set_cells_bulk_then_small(RTreeStore::with_build(
                grid,
                RTreeAnchor::Grid,
                build,
            ));
        }
    }

    #[test]
    fn build_parses_and_point_anchor_goes_in_one_at_a_time() {
        assert_eq!("bulk".parse::<RTreeBuild>(), Ok(RTreeBuild::Bulk));
        assert_eq!("incremental".parse::<RTreeBuild>(), Ok(RTreeBuild::Incremental));
        assert!("str".parse::<RTreeBuild>().is_err());
        assert_eq!(RTreeBuild::default().to_string(), "bulk");
        let grid = Grid::cubic(0.1).unwrap();
        let t = RTreeStore::with_build(grid, RTreeAnchor::Point, RTreeBuild::Bulk);
        assert_eq!(t.build(), RTreeBuild::Incremental);
    }

    /// Every packed box is the tight bound of what it packs, and every level packs sixteen
    /// of the one below, up to one root.
    fn check_packed(p: &PackedTree) {
        let mut below: Vec<KeyBox> = p
            .cells
            .iter()
            .map(|c| {
                let k = CellKey::from_morton(c.code);
                KeyBox { lo: [k.x, k.y, k.z], hi: [k.x, k.y, k.z] }
            })
            .collect();
        assert!(p.cells.windows(2).all(|w| w[0].code < w[1].code), "cells in Morton order");
        for level in &p.levels {
            assert_eq!(level.len(), below.len().div_ceil(FANOUT));
            for (i, b) in level.iter().enumerate() {
                let mut want = KeyBox::EMPTY;
                below[i * FANOUT..((i + 1) * FANOUT).min(below.len())]
                    .iter()
                    .for_each(|c| want.add_box(c));
                assert_eq!(*b, want, "box {i}");
            }
            below = level.clone();
        }
        assert_eq!(p.levels.last().map(Vec::len), (!p.cells.is_empty()).then_some(1));
    }

    #[test]
    fn the_packed_tree_stays_tight_through_scans_and_single_updates() {
        let grid = Grid::cubic(0.1).unwrap();
        let mut t = RTreeStore::new(grid, RTreeAnchor::Grid);
        let (hit, miss) = updates();
        let packed = |t: &RTreeStore| match &t.cells {
            Cells::Packed(p) => p.clone(),
            Cells::RStar(_) => panic!("bulk build holds a packed tree"),
        };
        assert_eq!(t.height(), 0);
        // A slab of 40 × 30 × 5 free cells and a wall of occupied ones: ~6000 cells, three
        // levels of boxes.
        let mut free = Vec::new();
        for x in -20..20 {
            for y in -15..15 {
                for z in 0..5 {
                    free.push(CellKey::new(x, y, z));
                }
            }
        }
        let wall: Vec<CellKey> = (-15..15).map(|y| CellKey::new(20, y, 2)).collect();
        t.apply_scan(&ScanUpdate::from_keys(&free, &wall), &hit, &miss);
        check_packed(&packed(&t));
        assert_eq!(t.len(), free.len() + wall.len());
        assert_eq!(t.height(), 4);
        // A second scan over known and new cells, then a single new cell.
        let more: Vec<CellKey> = (0..50).map(|x| CellKey::new(x, 40, -3)).collect();
        t.apply_scan(&ScanUpdate::from_keys(&more, &free[..100]), &hit, &miss);
        check_packed(&packed(&t));
        assert_eq!(t.get(free[0]), Some(hit.apply(Some(miss.delta))));
        assert_eq!(t.get(CellKey::new(49, 40, -3)), Some(miss.delta));
        t.update(CellKey::new(-1000, 0, 0), &hit);
        check_packed(&packed(&t));
        assert_eq!(t.get(CellKey::new(-1000, 0, 0)), Some(hit.delta));
        assert_eq!(t.get(CellKey::new(-999, 0, 0)), None);
    }

    /// The store's cells as a map file holds them: blocks in code order.
    fn blocks_of(s: &dyn OccupancyStore) -> Vec<CellBlock> {
        let mut blocks = Vec::new();
        s.for_each_block(&mut |code, known, values| {
            blocks.push(CellBlock { code, known: *known, values: values.to_vec() });
        });
        blocks
    }

    #[test]
    fn blocks_stream_from_the_packed_leaves_and_load_back_into_the_same_tree() {
        let grid = Grid::cubic(0.1).unwrap();
        let (hit, miss) = updates();
        let mut free = Vec::new();
        for x in -40..40i32 {
            for y in -30..30 {
                for z in -2..6 {
                    // Holes, so that blocks are partly known.
                    if (x * 31 + y * 17 + z * 7).rem_euclid(11) != 0 {
                        free.push(CellKey::new(x, y, z));
                    }
                }
            }
        }
        let wall: Vec<CellKey> = (-30..30).map(|y| CellKey::new(40, y, 2)).collect();
        let scan = ScanUpdate::from_keys(&free, &wall);
        let mut hash = crate::BlockHash::new();
        hash.apply_scan(&scan, &hit, &miss);
        let want = blocks_of(&hash);
        assert!(want.iter().any(|b| b.values.len() < 512) && want.len() > 100);
        let packed = |t: &RTreeStore| match &t.cells {
            Cells::Packed(p) => p.clone(),
            Cells::RStar(_) => panic!("bulk build holds a packed tree"),
        };
        for build in [RTreeBuild::Bulk, RTreeBuild::Incremental] {
            let mut t = RTreeStore::with_build(grid, RTreeAnchor::Grid, build);
            t.apply_scan(&scan, &hit, &miss);
            assert_eq!(blocks_of(&t), want, "{build}: blocks as the hash table's");
            let mut loaded = RTreeStore::with_build(grid, RTreeAnchor::Grid, build);
            loaded.set_blocks(want.clone());
            assert_eq!(blocks_of(&loaded), want, "{build}: loaded");
            if build == RTreeBuild::Bulk {
                let (a, b) = (packed(&t), packed(&loaded));
                assert_eq!((a.cells, a.levels), (b.cells, b.levels));
                check_packed(&packed(&loaded));
            }
            // Over known cells: every third block with other values, and a new cell.
            let mut more: Vec<CellBlock> = want
                .iter()
                .step_by(3)
                .map(|b| CellBlock {
                    values: b.values.iter().map(|v| v + 0.5).collect(),
                    ..b.clone()
                })
                .collect();
            let far = CellKey::new(-800, 8, 16);
            let known = BlockMask::single(0);
            more.push(CellBlock { code: far.morton() >> 9, known, values: vec![1.25] });
            more.sort_by_key(|b| b.code);
            assert!(more.windows(2).all(|w| w[0].code < w[1].code), "a block of its own");
            let mut cells = std::collections::BTreeMap::new();
            for b in want.iter().chain(&more) {
                for (bit, &v) in b.known.iter().zip(&b.values) {
                    cells.insert(CellKey::from_morton(b.code << 9 | bit as u64), v);
                }
            }
            loaded.set_blocks(more);
            let mut got = std::collections::BTreeMap::new();
            loaded.for_each_cell(&mut |k, v| {
                got.insert(k, v);
            });
            assert_eq!(got, cells, "{build}: over known cells");
            assert_eq!(loaded.get(far), Some(1.25));
            if build == RTreeBuild::Bulk {
                check_packed(&packed(&loaded));
            }
        }
    }
}
