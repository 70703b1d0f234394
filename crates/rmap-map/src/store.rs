//! The storage trait every backend implements.

use rayon::prelude::*;
use rmap_geom::{CellKey, KEY_MIN};

use crate::model::Update;
use crate::scan::{BLOCK_CELLS, BLOCK_LEVEL, BlockMask, ScanUpdate};

/// A block of `2^level` cells per axis aligned to the octree's subdivision: a node
/// `level` levels above the leaves. `level 0` is a single cell; `level 21` the whole extent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct CoarseKey {
    /// The block's lowest (minimum-corner) finest-level cell.
    pub min: CellKey,
    /// Levels above the finest: the block holds `2^level` cells per axis.
    pub level: u32,
}

impl CoarseKey {
    /// The block at `level` that holds `key`.
    #[inline]
    pub fn containing(key: CellKey, level: u32) -> Self {
        // Align in the unsigned (offset) form so that blocks match octree nodes.
        let align = |v: i32| {
            let u = v as i64 - KEY_MIN as i64;
            ((u >> level) << level) as i32 + KEY_MIN
        };
        CoarseKey { min: CellKey::new(align(key.x), align(key.y), align(key.z)), level }
    }
}

/// The known cells of one 8³ block (a [`ScanUpdate`]'s unit): the map file's unit, so that a
/// structure kept in blocks writes and loads its own blocks.
#[derive(Debug, Clone, PartialEq)]
pub struct CellBlock {
    /// The block's code: its cells' Morton codes shifted right by `3 · BLOCK_LEVEL`.
    pub code: u64,
    /// Which of its cells are known (bit = local Morton index).
    pub known: BlockMask,
    /// The known cells' log-odds, in bit order.
    pub values: Vec<f32>,
}

/// A store's blocks in runs (see [`OccupancyStore::block_runs`]): run after run, each
/// visited in order, they are the blocks of [`OccupancyStore::for_each_block`].
pub trait BlockRuns: Sync {
    /// How many runs.
    fn len(&self) -> usize;

    /// Whether there are none.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Visit run `run`'s blocks as [`OccupancyStore::for_each_block`] does.
    fn visit(&self, run: usize, visit: &mut dyn FnMut(u64, &BlockMask, &[f32]));
}

/// Storage of log-odds per finest-level cell: what each structure (octree, hash table,
/// k-d tree, R-tree) implements. Scan integration, the sensor model, files and queries
/// are shared code on top of it.
///
/// Log-odds are `f32` (as in OctoMap); a cell that was never updated is unknown (`None`).
pub trait OccupancyStore: Send + Sync + std::fmt::Debug {
    /// The structure's name: `octree`, `hash`, `kdtree` or `rtree`.
    fn name(&self) -> &'static str;

    /// The log-odds of a finest-level cell, `None` when unknown.
    fn get(&self, key: CellKey) -> Option<f32>;

    /// Set a cell's log-odds, creating it when unknown (loading a map file).
    fn set(&mut self, key: CellKey, value: f32);

    /// Set many cells at once (loading a map file); `cells` are sorted by key `(z, y, x)`,
    /// each key once. The default calls [`OccupancyStore::set`] per cell.
    fn set_cells(&mut self, cells: &[(CellKey, f32)]) {
        for &(k, v) in cells {
            self.set(k, v);
        }
    }

    /// Set many cells at once, block by block (loading a map file): `blocks` in increasing
    /// code order, each code once. The default hands every cell to
    /// [`OccupancyStore::set_cells`].
    fn set_blocks(&mut self, blocks: Vec<CellBlock>) {
        self.set_cells(&block_cells(blocks));
    }

    /// Visit the known cells block by block (see [`CellBlock`]): blocks in increasing code
    /// order, each block's known cells as a mask and their values in bit order; no block is
    /// empty. The default collects [`OccupancyStore::for_each_cell`] and sorts it.
    fn for_each_block(&self, visit: &mut dyn FnMut(u64, &BlockMask, &[f32])) {
        let mut cells: Vec<(u64, f32)> = Vec::with_capacity(self.len());
        self.for_each_cell(&mut |k, v| cells.push((k.morton(), v)));
        cells.par_sort_unstable_by_key(|c| c.0);
        for_each_block_sorted(cells.into_iter(), visit);
    }

    /// The blocks of [`OccupancyStore::for_each_block`] cut into runs of consecutive blocks
    /// that can be visited apart, in parallel (a map file's save); `None` (the default) for a
    /// structure that visits them in one pass only.
    fn block_runs(&self) -> Option<Box<dyn BlockRuns + '_>> {
        None
    }

    /// Update one cell: its new value is `update.apply(old)`; returns it.
    fn update(&mut self, key: CellKey, update: &Update) -> f32;

    /// Integrate one scan's updates: each free cell gets `miss`, each occupied cell `hit`,
    /// every cell at most once. The default calls [`OccupancyStore::update`] per cell in
    /// Morton order; backends override it to batch. A store that places cells by point
    /// rather than by grid cell (the point-anchored R-tree) reads the scan's
    /// [`ScanUpdate::hit_points`].
    fn apply_scan(&mut self, scan: &ScanUpdate, hit: &Update, miss: &Update) {
        scan.for_each(|key, occupied| {
            self.update(key, if occupied { hit } else { miss });
        });
    }

    /// Visit every known finest-level cell once, in any order. A cell that a structure
    /// stores aggregated (a pruned octree node) is visited as every cell it stands for.
    fn for_each_cell(&self, visit: &mut dyn FnMut(CellKey, f32));

    /// The number of known finest-level cells.
    fn len(&self) -> usize;

    /// The known finest-level cells with log-odds `≥ threshold` and those below it,
    /// `(at_least, below)` — occupied and free for the occupancy threshold. The default
    /// walks [`OccupancyStore::for_each_cell`]; the octree counts a pruned node at once.
    fn count_split(&self, threshold: f32) -> (usize, usize) {
        let (mut at_least, mut below) = (0, 0);
        self.for_each_cell(&mut |_, l| {
            if l >= threshold { at_least += 1 } else { below += 1 }
        });
        (at_least, below)
    }

    /// Keep [`OccupancyStore::count_split`] at `threshold` up to date as cells change, so
    /// that it answers without a walk (the map's occupancy threshold: `--metrics-per-scan`
    /// asks after every scan). Other thresholds are still counted by a walk. The default
    /// tracks nothing.
    fn track_threshold(&mut self, _threshold: f32) {}

    /// True when no cell is known.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Bytes the structure holds: its own size plus the capacity of its allocations.
    fn memory_bytes(&self) -> usize;

    /// Levels from the root to the deepest cell, measured on the tree as built (k-d tree:
    /// nodes on the longest path; R-tree: nodes above the cuboids); `None` for the others.
    /// The octree's depth follows from its leaves ([`OccupancyStore::for_each_leaf`]):
    /// 21 levels less the lowest leaf's `level`.
    fn tree_height(&self) -> Option<usize> {
        None
    }

    /// Visit the known cells with `lo ≤ key ≤ hi` on every axis, in any order.
    /// The default filters [`OccupancyStore::for_each_cell`]; spatial structures override it.
    fn for_each_in_box(&self, lo: CellKey, hi: CellKey, visit: &mut dyn FnMut(CellKey, f32)) {
        self.for_each_cell(&mut |k, v| {
            if (lo.x..=hi.x).contains(&k.x)
                && (lo.y..=hi.y).contains(&k.y)
                && (lo.z..=hi.z).contains(&k.z)
            {
                visit(k, v);
            }
        });
    }

    /// Every known leaf: a block of `2^level` cells per axis of one value (a pruned octree
    /// node), or a single cell (`level` 0) for the structures that keep cells.
    fn for_each_leaf(&self, visit: &mut dyn FnMut(CoarseKey, f32)) {
        self.for_each_cell(&mut |k, v| visit(CoarseKey { min: k, level: 0 }, v));
    }

    /// Visit the known blocks at `level` (see [`CoarseKey`]) with the maximum log-odds of
    /// their known cells — the octree's inner-node value. Any order. The default aggregates
    /// [`OccupancyStore::for_each_cell`]; the octree answers from its inner nodes.
    fn for_each_coarse(&self, level: u32, visit: &mut dyn FnMut(CoarseKey, f32)) {
        let mut blocks: std::collections::HashMap<CoarseKey, f32> = Default::default();
        self.for_each_cell(&mut |k, v| {
            let e = blocks.entry(CoarseKey::containing(k, level)).or_insert(v);
            if v > *e {
                *e = v;
            }
        });
        for (k, v) in blocks {
            visit(k, v);
        }
    }
}

/// The stores that update a known cell in place and take a scan's new cells as one batch
/// (the k-d tree, and the R-tree inserting one cuboid at a time): one shared path for scans
/// ([`apply_scan_in_place`]) and map files ([`set_cells_in_place`]).
pub(crate) trait InPlaceOrBatch {
    /// The log-odds of a known cell, to update in place; `None` when unknown.
    fn value_mut(&mut self, key: CellKey) -> Option<&mut f32>;

    /// Add cells known to be absent (distinct keys, in the order they were met): one by
    /// one, or by rebuilding, as the store sees fit.
    fn add_new(&mut self, fresh: Vec<(CellKey, f32)>);
}

/// Visit the cells `cells` (strictly increasing Morton codes) block by block, as
/// [`OccupancyStore::for_each_block`] does.
pub(crate) fn for_each_block_sorted(
    cells: impl Iterator<Item = (u64, f32)>,
    visit: &mut dyn FnMut(u64, &BlockMask, &[f32]),
) {
    let mut values: Vec<f32> = Vec::with_capacity(BLOCK_CELLS);
    let mut known = BlockMask::EMPTY;
    let mut code = None;
    for (m, v) in cells {
        let c = m >> (3 * BLOCK_LEVEL);
        if code != Some(c) {
            if let Some(prev) = code {
                visit(prev, &known, &values);
            }
            code = Some(c);
            known = BlockMask::EMPTY;
            values.clear();
        }
        known.set((m as usize) & (BLOCK_CELLS - 1));
        values.push(v);
    }
    if let Some(prev) = code {
        visit(prev, &known, &values);
    }
}

/// A scan through an [`InPlaceOrBatch`] store: known cells updated in place, new ones
/// collected (in Morton order) and handed over at the end.
pub(crate) fn apply_scan_in_place(
    store: &mut impl InPlaceOrBatch,
    scan: &ScanUpdate,
    hit: &Update,
    miss: &Update,
) {
    let mut fresh = Vec::new();
    scan.for_each(|key, occupied| {
        let u = if occupied { hit } else { miss };
        match store.value_mut(key) {
            Some(v) => *v = u.apply(Some(*v)),
            None => fresh.push((key, u.apply(None))),
        }
    });
    store.add_new(fresh);
}

/// Map-file cells through an [`InPlaceOrBatch`] store, as [`apply_scan_in_place`] does.
pub(crate) fn set_cells_in_place(store: &mut impl InPlaceOrBatch, cells: &[(CellKey, f32)]) {
    let mut fresh = Vec::new();
    for &(key, value) in cells {
        match store.value_mut(key) {
            Some(v) => *v = value,
            None => fresh.push((key, value)),
        }
    }
    store.add_new(fresh);
}

/// The cells of `blocks`, sorted by key `(z, y, x)`.
pub(crate) fn block_cells(blocks: Vec<CellBlock>) -> Vec<(CellKey, f32)> {
    let n = blocks.iter().map(|b| b.values.len()).sum();
    let mut cells = Vec::with_capacity(n);
    for b in &blocks {
        for (bit, &v) in b.known.iter().zip(&b.values) {
            cells.push((CellKey::from_morton(b.code << (3 * BLOCK_LEVEL) | bit as u64), v));
        }
    }
    drop(blocks);
    cells.par_sort_unstable_by_key(|c| c.0);
    cells
}
