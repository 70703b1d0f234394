//! The `rtree` backend: the RMAP occupancy grid of the thesis (section 3.1), an rstar
//! R*-tree of cell cuboids with their log-odds.
//!
//! A cuboid that overlaps a stored one updates it instead of being added. Where a cuboid
//! sits is the [`RTreeAnchor`]: by default it snaps to the grid (cell `k` spans
//! `[k·size, (k+1)·size]`), so the R-tree holds exactly the cells the octree, hash table and
//! k-d tree hold; with [`RTreeAnchor::Point`] each occupied cuboid is centred on its scan
//! point, as in the thesis, and free cuboids stay on the grid cells the rays cross.
//!
//! With grid anchoring, the stored cuboids never overlap, so the cuboid of a cell is the one
//! containing the cell's centre: a point query. A scan that brings many new cells at once
//! (the first scan: all of them) rebuilds the tree with rstar's bulk loading (OMT) rather
//! than inserting them one by one; later insertions use the R* heuristics.

use std::collections::HashSet;

use rmap_geom::{Aabb3, CellKey, Grid, Point3};
use rstar::{
    AABB, Envelope, ParentNode, PointDistance, RStarInsertionStrategy, RTree, RTreeNode,
    RTreeObject, RTreeParams,
};

use crate::model::Update;
use crate::scan::ScanUpdate;
use crate::store::OccupancyStore;

/// A scan whose new cells number at least `1/REBUILD_SHARE` of the tree bulk-loads it anew.
const REBUILD_SHARE: usize = 4;

/// Node fan-out. rstar's default (at most 6 children) makes millions of tiny nodes for a
/// LiDAR frame; 16 bulk-loads a 4.4 M-cell frame about 1.7× faster in less memory.
#[derive(Debug, Clone, Copy)]
struct CellParams;

impl RTreeParams for CellParams {
    const MIN_SIZE: usize = 6;
    const MAX_SIZE: usize = 16;
    const REINSERTION_COUNT: usize = 4;
    type DefaultInsertionStrategy = RStarInsertionStrategy;
}

type CellTree = RTree<Cuboid, CellParams>;

/// Where the R-tree places a cell's cuboid (`rmap insert --rtree-anchor grid|point`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum RTreeAnchor {
    /// Snapped to the grid: the same cells as every other structure.
    #[default]
    Grid,
    /// Centred on the scan point (the thesis's RMAP grid); free cells stay on the grid.
    Point,
}

impl RTreeAnchor {
    /// `grid` or `point`.
    pub fn as_str(self) -> &'static str {
        match self {
            RTreeAnchor::Grid => "grid",
            RTreeAnchor::Point => "point",
        }
    }
}

impl std::str::FromStr for RTreeAnchor {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        match s {
            "grid" => Ok(RTreeAnchor::Grid),
            "point" => Ok(RTreeAnchor::Point),
            other => Err(format!("unknown R-tree anchor '{other}' (expected grid or point)")),
        }
    }
}

impl std::fmt::Display for RTreeAnchor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One stored cuboid: its box in metres, the grid cell holding its centre, its log-odds.
///
/// The box is kept as rstar's envelope: `AABB::from_corners` orders its corners, and bulk
/// loading asks for envelopes in every comparison of its partitioning (profiled: building
/// them there was over half of loading a KITTI frame).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Cuboid {
    env: AABB<[f64; 3]>,
    key: CellKey,
    value: f32,
}

impl Cuboid {
    fn new(b: &Aabb3, key: CellKey, value: f32) -> Self {
        Self::from_corners([b.min.x, b.min.y, b.min.z], [b.max.x, b.max.y, b.max.z], key, value)
    }

    fn from_corners(min: [f64; 3], max: [f64; 3], key: CellKey, value: f32) -> Self {
        Cuboid { env: AABB::from_corners(min, max), key, value }
    }

    fn min(&self) -> [f64; 3] {
        self.env.lower()
    }

    fn max(&self) -> [f64; 3] {
        self.env.upper()
    }

    /// Volume shared with `[lo, hi]`, 0 when they only touch (within a relative epsilon).
    fn overlap(&self, lo: &[f64; 3], hi: &[f64; 3]) -> f64 {
        let (min, max) = (self.min(), self.max());
        let mut v = 1.0;
        for a in 0..3 {
            let d = max[a].min(hi[a]) - min[a].max(lo[a]);
            if d <= 1e-9 * (hi[a] - lo[a]) {
                return 0.0;
            }
            v *= d;
        }
        v
    }
}

impl RTreeObject for Cuboid {
    type Envelope = AABB<[f64; 3]>;

    fn envelope(&self) -> Self::Envelope {
        self.env
    }
}

impl PointDistance for Cuboid {
    fn distance_2(&self, p: &[f64; 3]) -> f64 {
        self.envelope().distance_2(p)
    }

    fn contains_point(&self, p: &[f64; 3]) -> bool {
        self.envelope().contains_point(p)
    }
}

fn arr(p: &Point3) -> [f64; 3] {
    [p.x, p.y, p.z]
}

/// An R*-tree of cell cuboids with their log-odds (see the module docs).
pub struct RTreeStore {
    tree: CellTree,
    grid: Grid,
    anchor: RTreeAnchor,
    /// Cuboids (by key) already updated in the current point-anchored scan.
    touched: HashSet<CellKey>,
}

impl std::fmt::Debug for RTreeStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RTreeStore")
            .field("cells", &self.tree.size())
            .field("grid", &self.grid)
            .field("anchor", &self.anchor)
            .finish_non_exhaustive()
    }
}

impl RTreeStore {
    /// An empty R-tree over `grid`'s cells, placing cuboids as `anchor` says.
    pub fn new(grid: Grid, anchor: RTreeAnchor) -> Self {
        RTreeStore { tree: RTree::new_with_params(), grid, anchor, touched: HashSet::new() }
    }

    /// The anchoring in use.
    pub fn anchor(&self) -> RTreeAnchor {
        self.anchor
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
        if self.tree.size() == 0 { 0 } else { depth(self.tree.root()) }
    }

    /// The stored cuboids as (min corner, max corner, log-odds), sorted by cell key.
    pub fn cuboids(&self) -> Vec<(Point3, Point3, f32)> {
        let mut all: Vec<&Cuboid> = self.tree.iter().collect();
        all.sort_unstable_by_key(|c| c.key);
        all.iter().map(|c| (Point3::from(c.min()), Point3::from(c.max()), c.value)).collect()
    }

    /// The stored cuboid overlapping `[lo, hi]` the most (ties: the smallest key).
    fn best_overlapping(&mut self, lo: [f64; 3], hi: [f64; 3]) -> Option<&mut Cuboid> {
        let env = AABB::from_corners(lo, hi);
        let mut best: Option<(&mut Cuboid, f64)> = None;
        for c in self.tree.locate_in_envelope_intersecting_mut(env) {
            let v = c.overlap(&lo, &hi);
            if v <= 0.0 {
                continue;
            }
            let better = match &best {
                None => true,
                Some((b, bv)) => v > *bv || (v == *bv && c.key < b.key),
            };
            if better {
                best = Some((c, v));
            }
        }
        best.map(|(c, _)| c)
    }

    /// The stored cuboid standing for grid cell `key`.
    fn cell_mut(&mut self, key: CellKey) -> Option<&mut Cuboid> {
        match self.anchor {
            // Grid cuboids never overlap: the one containing the centre is the cell.
            RTreeAnchor::Grid => self.tree.locate_at_point_mut(arr(&self.grid.center(key))),
            RTreeAnchor::Point => {
                let b = self.grid.cell_box(key);
                self.best_overlapping(arr(&b.min), arr(&b.max))
            }
        }
    }

    fn cell(&self, key: CellKey) -> Option<&Cuboid> {
        match self.anchor {
            RTreeAnchor::Grid => self.tree.locate_at_point(arr(&self.grid.center(key))),
            RTreeAnchor::Point => {
                let b = self.grid.cell_box(key);
                let (lo, hi) = (arr(&b.min), arr(&b.max));
                self.tree
                    .locate_in_envelope_intersecting(AABB::from_corners(lo, hi))
                    .filter(|c| c.overlap(&lo, &hi) > 0.0)
                    .max_by(|a, b| {
                        a.overlap(&lo, &hi)
                            .total_cmp(&b.overlap(&lo, &hi))
                            .then_with(|| b.key.cmp(&a.key))
                    })
            }
        }
    }

    fn grid_cuboid(&self, key: CellKey, value: f32) -> Cuboid {
        Cuboid::new(&self.grid.cell_box(key), key, value)
    }

    /// Adds grid cuboids known to be absent: one by one with the R* heuristics, or, when
    /// they are many against the tree, by bulk-loading the tree anew with them.
    fn add_fresh(&mut self, mut fresh: Vec<Cuboid>) {
        if fresh.len() * REBUILD_SHARE >= self.tree.size() {
            let old = std::mem::take(&mut self.tree);
            let mut all: Vec<Cuboid> = Vec::with_capacity(old.size() + fresh.len());
            all.extend(old.iter().copied());
            drop(old);
            all.append(&mut fresh);
            self.tree = RTree::bulk_load_with_params(all);
        } else {
            for c in fresh {
                self.tree.insert(c);
            }
        }
    }

    fn node_bytes(node: &ParentNode<Cuboid>) -> usize {
        // rstar does not expose its node vectors' capacity, so each node is counted at its
        // length: bulk-loaded nodes are allocated to fit, nodes made by insertion may hold up
        // to MAX_SIZE + 1 slots. A lower bound; the benches show the live heap beside it.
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
}

impl OccupancyStore for RTreeStore {
    fn tree_height(&self) -> Option<usize> {
        Some(self.height())
    }

    fn name(&self) -> &'static str {
        "rtree"
    }

    fn get(&self, key: CellKey) -> Option<f32> {
        self.cell(key).map(|c| c.value)
    }

    fn set(&mut self, key: CellKey, value: f32) {
        match self.cell_mut(key) {
            Some(c) => c.value = value,
            None => {
                let c = self.grid_cuboid(key, value);
                self.tree.insert(c);
            }
        }
    }

    fn update(&mut self, key: CellKey, update: &Update) -> f32 {
        match self.cell_mut(key) {
            Some(c) => {
                c.value = update.apply(Some(c.value));
                c.value
            }
            None => {
                let v = update.apply(None);
                let c = self.grid_cuboid(key, v);
                self.tree.insert(c);
                v
            }
        }
    }

    fn apply_scan(&mut self, scan: &ScanUpdate, hit: &Update, miss: &Update) {
        if self.anchor == RTreeAnchor::Point {
            // Without the points, a point-anchored tree places hits on the grid cells.
            scan.for_each(|key, occupied| {
                self.update(key, if occupied { hit } else { miss });
            });
            return;
        }
        let mut fresh: Vec<Cuboid> = Vec::new();
        scan.for_each(|key, occupied| {
            let u = if occupied { hit } else { miss };
            match self.cell_mut(key) {
                Some(c) => c.value = u.apply(Some(c.value)),
                None => fresh.push(self.grid_cuboid(key, u.apply(None))),
            }
        });
        self.add_fresh(fresh);
    }

    fn set_cells(&mut self, cells: &[(CellKey, f32)]) {
        if self.anchor == RTreeAnchor::Point {
            for &(key, value) in cells {
                self.set(key, value);
            }
            return;
        }
        let mut fresh: Vec<Cuboid> = Vec::new();
        for &(key, value) in cells {
            match self.cell_mut(key) {
                Some(c) => c.value = value,
                None => fresh.push(self.grid_cuboid(key, value)),
            }
        }
        self.add_fresh(fresh);
    }

    /// With [`RTreeAnchor::Point`]: every endpoint in `hits` (the scan's points that add a
    /// hit, inside the grid's extent) updates the stored cuboid it overlaps most, or adds a
    /// cuboid centred on it; then every free cell of `scan` updates the stored cuboid it
    /// overlaps most, or adds its grid cuboid. Each stored cuboid changes at most once per
    /// scan and hits go first, so occupied wins. With [`RTreeAnchor::Grid`] this is
    /// [`OccupancyStore::apply_scan`] (the scan's occupied cells stand for the hits).
    fn apply_scan_hits(&mut self, scan: &ScanUpdate, hits: &[Point3], hit: &Update, miss: &Update) {
        if self.anchor == RTreeAnchor::Grid {
            self.apply_scan(scan, hit, miss);
            return;
        }
        let mut touched = std::mem::take(&mut self.touched);
        touched.clear();
        let half = self.grid.cell_size().map(|s| s / 2.0);
        for p in hits {
            let lo = [p.x - half[0], p.y - half[1], p.z - half[2]];
            let hi = [p.x + half[0], p.y + half[1], p.z + half[2]];
            if let Some(c) = self.best_overlapping(lo, hi) {
                if touched.insert(c.key) {
                    c.value = hit.apply(Some(c.value));
                }
                continue;
            }
            // The caller guarantees the point is inside the extent; one outside is skipped
            // rather than given a wrapped key.
            let Ok(key) = self.grid.key(p) else { continue };
            self.tree.insert(Cuboid::from_corners(lo, hi, key, hit.apply(None)));
            touched.insert(key);
        }
        for key in scan.free_keys() {
            match self.cell_mut(key) {
                Some(c) => {
                    if touched.insert(c.key) {
                        c.value = miss.apply(Some(c.value));
                    }
                }
                None => {
                    let c = self.grid_cuboid(key, miss.apply(None));
                    self.tree.insert(c);
                    touched.insert(key);
                }
            }
        }
        self.touched = touched;
    }

    fn wants_hit_points(&self) -> bool {
        self.anchor == RTreeAnchor::Point
    }

    fn for_each_cell(&self, visit: &mut dyn FnMut(CellKey, f32)) {
        for c in self.tree.iter() {
            visit(c.key, c.value);
        }
    }

    fn len(&self) -> usize {
        self.tree.size()
    }

    fn memory_bytes(&self) -> usize {
        // The root lives inside the RTree value; every other node inside its parent's slots.
        std::mem::size_of::<Self>()
            + Self::node_bytes(self.tree.root())
            + self.touched.capacity() * (std::mem::size_of::<CellKey>() + 1)
    }

    fn for_each_in_box(&self, lo: CellKey, hi: CellKey, visit: &mut dyn FnMut(CellKey, f32)) {
        let b_lo = self.grid.cell_box(lo);
        let b_hi = self.grid.cell_box(hi);
        let env = AABB::from_corners(arr(&b_lo.min), arr(&b_hi.max));
        for c in self.tree.locate_in_envelope_intersecting(env) {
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
        let scan = ScanUpdate::from_keys(&[], &[]);
        // Two points 0.04 m apart: the second overlaps the first's cuboid, in the same scan
        // it is not updated twice.
        let p = [Point3::new(0.123, 0.0, 0.0), Point3::new(0.163, 0.0, 0.0)];
        t.apply_scan_hits(&scan, &p, &hit, &miss);
        assert_eq!(t.len(), 1);
        let (lo, hi, v) = t.cuboids()[0];
        assert!((lo.x - 0.073).abs() < 1e-12 && (hi.x - 0.173).abs() < 1e-12);
        assert_eq!(v, hit.delta);
        // Next scan: the overlapping point updates it.
        t.apply_scan_hits(&scan, &p[1..], &hit, &miss);
        assert_eq!(t.len(), 1);
        assert_eq!(t.cuboids()[0].2, hit.apply(Some(hit.delta)));
        // A free grid cell overlapping it is absorbed too; one that does not is added.
        let free = ScanUpdate::from_keys(&[CellKey::new(0, 0, 0), CellKey::new(5, 0, 0)], &[]);
        t.apply_scan_hits(&free, &[], &hit, &miss);
        assert_eq!(t.len(), 2);
        assert_eq!(t.get(CellKey::new(5, 0, 0)), Some(miss.delta));
    }

    #[test]
    fn passes_the_conformance_suite_with_either_anchor() {
        let grid = Grid::cubic(0.1).unwrap();
        crate::testkit::conformance(|| RTreeStore::new(grid, RTreeAnchor::Grid));
        // Through the key-based trait calls every cuboid is a grid cell, whatever the anchor.
        crate::testkit::conformance(|| RTreeStore::new(grid, RTreeAnchor::Point));
    }

    #[test]
    fn set_cells_loads_in_bulk_and_overwrites() {
        crate::testkit::set_cells_bulk_then_small(RTreeStore::new(
            Grid::cubic(0.1).unwrap(),
            RTreeAnchor::Grid,
        ));
    }
}
