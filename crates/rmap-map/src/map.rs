//! [`OccupancyMap`]: a store with its parameters, scan integration and queries.

use rayon::prelude::*;
use rmap_geom::{Aabb3, CellKey, GridError, Point3, RayArith, Vector3, try_for_each_ray_cell};

use crate::hashing::U64Map;
use crate::model::CellState;
use crate::scan::{
    BLOCK_CELLS, BLOCK_LEVEL, BlockMask, InsertOptions, ScanUpdate, compute_scan_update_and_ends,
};
use crate::store::{CoarseKey, OccupancyStore};
use crate::structure::{FreeSpace, MapParams, RTreeAnchor, RTreeBuild, Structure};
use crate::tile::Tile;
use crate::{Error, Result};

/// What one scan did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ScanStats {
    /// Points in the scan.
    pub points: usize,
    /// Cells updated as free.
    pub free: usize,
    /// Cells updated as occupied.
    pub occupied: usize,
}

/// Finest-level cells by state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CellCounts {
    /// Occupied cells.
    pub occupied: usize,
    /// Free cells.
    pub free: usize,
}

impl CellCounts {
    /// Occupied plus free.
    pub fn total(&self) -> usize {
        self.occupied + self.free
    }
}

/// The outcome of casting a ray (OctoMap's `castRay`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RayCast {
    /// The first occupied cell along the ray, and the distance from the origin to its centre.
    Occupied(CellKey, f64),
    /// The ray reached an unknown cell first (only when unknown cells stop rays).
    Unknown(CellKey, f64),
    /// Nothing occupied within the range (or the extent).
    Nothing,
}

/// Integrate one scan into `store` as a map with `params` does: rays from `origin` through
/// `points` (both in the grid's frame), free space as [`MapParams::free_space`] says, hit
/// points carried in the update for the point-anchored R-tree, only `tile`'s cells when one is
/// given. The one scan-integration path:
/// [`OccupancyMap::insert_scan`] and compare's structures under test both run it.
fn integrate_scan(
    store: &mut dyn OccupancyStore,
    params: &MapParams,
    tile: Option<&Tile>,
    origin: &Point3,
    points: &[Point3],
    opts: &InsertOptions,
) -> Result<ScanStats> {
    let (mut update, ends) = compute_scan_update_and_ends(&params.grid, origin, points, opts)?;
    if let Some(tile) = tile {
        // A cell's value depends on its own updates only: the tile's cells of the whole
        // update are what the whole map holds there.
        update.retain_blocks(|code| tile.contains_block(code));
    }
    if params.free_space == FreeSpace::Dynamic {
        let known = known_masks(store, &update);
        update.retain_known_free(|code| known.get(&code).copied().unwrap_or_default());
    }
    if params.structure == Structure::RTree && params.rtree_anchor == RTreeAnchor::Point {
        // The R-tree anchors cuboids at the points the rays went to (discretized: the
        // cells' centres).
        let hits: Vec<Point3> = ends
            .iter()
            .filter(|p| opts.max_range.is_none_or(|r| (*p - origin).norm() <= r))
            .copied()
            .collect();
        update = update.with_hit_points(hits);
    }
    store.apply_scan(&update, &params.model.hit(), &params.model.miss());
    Ok(ScanStats { points: points.len(), free: update.free_len(), occupied: update.occupied_len() })
}

/// Per block of `update` that has free cells, which of its cells `store` holds now.
/// A dynamic map is small (only cells points fell into), so listing it is usually
/// cheaper than looking up every free cell; the cheaper of the two is taken.
fn known_masks(store: &dyn OccupancyStore, update: &ScanUpdate) -> U64Map<BlockMask> {
    let mut known: U64Map<BlockMask> = U64Map::default();
    let mut mark = |k: CellKey| {
        let m = k.morton();
        let mask = known.entry(m >> (3 * BLOCK_LEVEL)).or_default();
        mask.set((m & (BLOCK_CELLS as u64 - 1)) as usize);
    };
    if store.len() <= update.free_len() {
        store.for_each_cell(&mut |k, _| mark(k));
    } else {
        for b in update.blocks() {
            for bit in b.free.iter() {
                let k = b.key(bit as u32);
                if store.get(k).is_some() {
                    mark(k);
                }
            }
        }
    }
    known
}

/// A probabilistic occupancy map: parameters, a store, and what was integrated.
#[derive(Debug)]
pub struct OccupancyMap {
    params: MapParams,
    store: Box<dyn OccupancyStore>,
    scans: u64,
    points: u64,
    /// World coordinates minus this are the grid's (map-frame) coordinates.
    offset: Vector3,
    /// Only the cells of this tile are built (`rmap insert --tile`).
    tile: Option<Tile>,
}

impl OccupancyMap {
    /// An empty map (fails on an invalid sensor model or an unavailable structure).
    pub fn new(params: MapParams) -> Result<Self> {
        params.model.validate()?;
        let mut store = params.structure.create(&params)?;
        store.track_threshold(params.model.threshold_log());
        Ok(OccupancyMap {
            params,
            store,
            scans: 0,
            points: 0,
            offset: Vector3::zeros(),
            tile: None,
        })
    }

    /// A map from its parts (the file loader).
    pub(crate) fn from_parts(
        params: MapParams,
        store: Box<dyn OccupancyStore>,
        scans: u64,
        points: u64,
        offset: Vector3,
    ) -> Self {
        let mut store = store;
        store.track_threshold(params.model.threshold_log());
        OccupancyMap { params, store, scans, points, offset, tile: None }
    }

    /// The world offset: a world point `w` is stored in the grid at `w − offset`
    /// (georeferenced clouds, whose coordinates exceed the 21-bit key range). Zero by default.
    pub fn offset(&self) -> Vector3 {
        self.offset
    }

    /// Set the world offset. Only an empty map can take one: its cells would move otherwise.
    pub fn set_offset(&mut self, offset: Vector3) -> Result<()> {
        if !offset.iter().all(|c| c.is_finite()) {
            return Err(Error::InvalidParameter {
                name: "offset",
                reason: "must be three finite numbers".into(),
            });
        }
        if offset != self.offset && (self.scans > 0 || !self.store.is_empty()) {
            return Err(Error::InvalidParameter {
                name: "offset",
                reason: "a map that holds cells keeps its offset".into(),
            });
        }
        self.offset = offset;
        Ok(())
    }

    /// A world point in the grid's frame (`w − offset`, in f64: exact for the whole-metre
    /// offsets `--offset auto` picks, as long as `w` has no more than 52 bits above its ulp).
    #[inline]
    pub fn to_local(&self, w: &Point3) -> Point3 {
        w - self.offset
    }

    /// A grid-frame point in the world frame.
    #[inline]
    pub fn to_world(&self, p: &Point3) -> Point3 {
        p + self.offset
    }

    /// The centre of a cell in world coordinates, as the shortest decimal that stays
    /// within a few ulps of the exact centre and keys back to the same cell (`-51.05`,
    /// not `-51.050000000000004`): what dumps and query answers print.
    pub fn world_center(&self, k: CellKey) -> Point3 {
        let g = &self.params.grid;
        let c = g.center(k);
        let mut out = Point3::origin();
        for a in 0..3 {
            let o = self.offset[a];
            let start = first_digits(g.cell_size()[a]);
            out[a] =
                short_decimal(c[a], o, start, |v| g.coord_to_index(a, v - o) == Some(k.axis(a)));
        }
        out
    }

    /// The centre of a block of `2^level` cells per axis whose lowest cell is `min`, in
    /// world coordinates, as [`OccupancyMap::world_center`] prints cell centres.
    pub fn world_block_center(&self, min: CellKey, level: u32) -> Point3 {
        let g = &self.params.grid;
        let size = g.cell_size();
        let n = (1u64 << level) as f64;
        let mut out = Point3::origin();
        for a in 0..3 {
            let o = self.offset[a];
            let local = (min.axis(a) as f64 + n / 2.0) * size[a];
            let lo = min.axis(a) as i64;
            let hi = lo + (1i64 << level);
            out[a] = short_decimal(local, o, first_digits(size[a]), |v| {
                g.coord_to_index(a, v - o).is_some_and(|i| (lo..hi).contains(&(i as i64)))
            });
        }
        out
    }

    /// The tile this map builds (`None`: the whole key space).
    pub fn tile(&self) -> Option<Tile> {
        self.tile
    }

    /// Build only the cells of `tile` from now on. Only an empty map takes one (its cells
    /// outside the tile would stay otherwise), and the R-tree's point anchors, which let
    /// a hit update a cuboid of another cell, cannot be split.
    pub fn set_tile(&mut self, tile: Option<Tile>) -> Result<()> {
        if tile == self.tile {
            return Ok(());
        }
        if self.scans > 0 || !self.store.is_empty() {
            return Err(Error::InvalidParameter {
                name: "tile",
                reason: "a map that holds cells keeps its tile".into(),
            });
        }
        if tile.is_some()
            && self.params.structure == crate::Structure::RTree
            && self.params.rtree_anchor == crate::RTreeAnchor::Point
        {
            return Err(Error::InvalidParameter {
                name: "tile",
                reason: "an R-tree with point anchors cannot be built in tiles (a hit may \
                         update a cuboid of a neighbouring tile's cell); use --rtree-anchor grid"
                    .into(),
            });
        }
        self.tile = tile;
        Ok(())
    }

    /// The tile a loaded map file records (no checks: the loader checked its cells).
    pub(crate) fn set_loaded_tile(&mut self, tile: Option<Tile>) {
        self.tile = tile;
    }

    /// The parameters.
    pub fn params(&self) -> &MapParams {
        &self.params
    }

    /// Take in new R-tree cuboids as `build` says from now on (`--append --rtree-build`: map
    /// files do not store it). An R-tree map is rebuilt that way with the same cells.
    pub fn set_rtree_build(&mut self, build: RTreeBuild) -> Result<()> {
        if build == self.params.rtree_build {
            return Ok(());
        }
        self.params.rtree_build = build;
        if self.params.structure == Structure::RTree {
            let mut store = self.params.structure.create(&self.params)?;
            store.track_threshold(self.params.model.threshold_log());
            store.set_cells(&self.cells_sorted());
            self.store = store;
        }
        Ok(())
    }

    /// The store.
    pub fn store(&self) -> &dyn OccupancyStore {
        self.store.as_ref()
    }

    /// The store, mutably.
    pub fn store_mut(&mut self) -> &mut dyn OccupancyStore {
        self.store.as_mut()
    }

    /// Scans integrated so far.
    pub fn scans(&self) -> u64 {
        self.scans
    }

    /// Points integrated so far.
    pub fn points(&self) -> u64 {
        self.points
    }

    /// Integrate one scan: `points` in the world frame, rays from `origin` (world frame);
    /// the offset is subtracted first (in a copy when it is not zero).
    pub fn insert_scan(
        &mut self,
        origin: &Point3,
        points: &[Point3],
        opts: &InsertOptions,
    ) -> Result<ScanStats> {
        if self.offset == Vector3::zeros() {
            return self.insert_scan_local(origin, points, opts);
        }
        let local: Vec<Point3> = points.iter().map(|p| self.to_local(p)).collect();
        self.insert_scan_local(&self.to_local(origin), &local, opts)
    }

    /// Integrate one scan whose points and origin are already in the grid's frame
    /// (world minus [`OccupancyMap::offset`]; see [`OccupancyMap::to_local`]).
    pub fn insert_scan_local(
        &mut self,
        origin: &Point3,
        points: &[Point3],
        opts: &InsertOptions,
    ) -> Result<ScanStats> {
        let stats = integrate_scan(
            self.store.as_mut(),
            &self.params,
            self.tile.as_ref(),
            origin,
            points,
            opts,
        )?;
        self.scans += 1;
        self.points += points.len() as u64;
        Ok(stats)
    }

    /// The key of the cell holding the world point `p`.
    pub fn key(&self, p: &Point3) -> Result<CellKey> {
        self.params.grid.key(&self.to_local(p)).map_err(|_| Error::from(self.out_of_extent(p)))
    }

    /// The error for a world point outside the map's extent: the point and the extent in
    /// world coordinates (the grid's extent moved by the offset).
    pub fn out_of_extent(&self, p: &Point3) -> GridError {
        let e = self.params.grid.extent();
        let o = self.offset;
        GridError::OutOfExtent {
            x: p.x,
            y: p.y,
            z: p.z,
            min_x: e.min.x + o.x,
            max_x: e.max.x + o.x,
            min_y: e.min.y + o.y,
            max_y: e.max.y + o.y,
            min_z: e.min.z + o.z,
            max_z: e.max.z + o.z,
        }
    }

    /// The log-odds of the cell holding the world point `p` (`None` = unknown).
    pub fn log_odds_at(&self, p: &Point3) -> Result<Option<f32>> {
        Ok(self.store.get(self.key(p)?))
    }

    /// State and log-odds of the cell holding `p`.
    pub fn state_at(&self, p: &Point3) -> Result<(CellState, Option<f32>)> {
        let l = self.log_odds_at(p)?;
        Ok((self.params.model.state(l), l))
    }

    /// The state of a log-odds value.
    pub fn state(&self, l: Option<f32>) -> CellState {
        self.params.model.state(l)
    }

    /// Every known finest-level cell, sorted by key `(z, y, x)`.
    pub fn cells_sorted(&self) -> Vec<(CellKey, f32)> {
        self.cells_sorted_where(|_| true)
    }

    /// The known cells whose log-odds pass `keep`, sorted by key `(z, y, x)` (a dump of
    /// the occupied cells sorts only those).
    pub fn cells_sorted_where(&self, keep: impl Fn(f32) -> bool) -> Vec<(CellKey, f32)> {
        // (z, y, x) order as one integer, computed once per cell: each unsigned key
        // takes 21 bits.
        const MASK: u64 = (1 << 21) - 1;
        let mut v: Vec<(u64, f32)> = Vec::new();
        self.store.for_each_cell(&mut |k, l| {
            if keep(l) {
                let [x, y, z] = k.unsigned();
                v.push(((z as u64) << 42 | (y as u64) << 21 | x as u64, l));
            }
        });
        v.par_sort_unstable_by_key(|c| c.0);
        v.into_par_iter()
            .map(|(o, l)| {
                let u = [o & MASK, o >> 21 & MASK, o >> 42].map(|c| c as u32);
                (CellKey::from_unsigned(u), l)
            })
            .collect()
    }

    /// Finest-level cells by state.
    pub fn counts(&self) -> CellCounts {
        let (occupied, free) = self.store.count_split(self.params.model.threshold_log());
        CellCounts { occupied, free }
    }

    /// The known cells whose box intersects the world box `b`, sorted by key `(z, y, x)`.
    pub fn cells_in_box(&self, b: &Aabb3) -> Result<Vec<(CellKey, f32)>> {
        let lo = self.key(&b.min)?;
        let hi = self.key(&b.max)?;
        let mut v = Vec::new();
        self.store.for_each_in_box(lo, hi, &mut |k, l| v.push((k, l)));
        v.sort_unstable_by_key(|c| c.0);
        Ok(v)
    }

    /// Blocks of `2^level` cells per axis with the maximum log-odds of their known cells,
    /// sorted by their minimum cell's key. Octree depth `d` is `level = 21 − d`.
    pub fn coarse_cells(&self, level: u32) -> Vec<(CoarseKey, f32)> {
        let mut v = Vec::new();
        self.store.for_each_coarse(level, &mut |k, l| v.push((k, l)));
        v.sort_unstable_by_key(|c| c.0.min);
        v
    }

    /// Cast a ray from `origin` along `direction` (OctoMap's `castRay`): the first occupied
    /// cell, starting with the origin's own. Unknown cells stop the ray unless
    /// `ignore_unknown`. Without `max_range` the ray runs to the edge of the grid extent.
    /// `origin` is in the world frame.
    pub fn cast_ray(
        &self,
        origin: &Point3,
        direction: &Vector3,
        max_range: Option<f64>,
        ignore_unknown: bool,
    ) -> Result<RayCast> {
        let g = &self.params.grid;
        self.key(origin)?;
        let origin = &self.to_local(origin);
        let n = direction.norm();
        if !(n.is_finite() && n > 0.0) {
            return Err(Error::InvalidParameter {
                name: "ray",
                reason: "the direction must be a finite non-zero vector".into(),
            });
        }
        let dir = direction / n;
        let ext = g.extent();
        // Distance to the extent's boundary along the ray (slab method), just inside.
        let mut t_exit = f64::INFINITY;
        for a in 0..3 {
            if dir[a] > 0.0 {
                t_exit = t_exit.min((ext.max[a] - origin[a]) / dir[a]);
            } else if dir[a] < 0.0 {
                t_exit = t_exit.min((ext.min[a] - origin[a]) / dir[a]);
            }
        }
        let cs = g.cell_size();
        let t_end =
            max_range.unwrap_or(f64::INFINITY).min(t_exit - cs[0].min(cs[1]).min(cs[2]) * 1e-3);
        let end = origin + dir * t_end.max(0.0);
        let classify = |k: CellKey| -> Option<RayCast> {
            let l = self.store.get(k);
            let d = (g.center(k) - origin).norm();
            match self.params.model.state(l) {
                CellState::Occupied => Some(RayCast::Occupied(k, d)),
                CellState::Unknown if !ignore_unknown => Some(RayCast::Unknown(k, d)),
                _ => None,
            }
        };
        let start = g.key(origin)?;
        let end_key = g.key(&end)?;
        let mut out = None;
        if start != end_key {
            try_for_each_ray_cell(g, origin, &end, RayArith::F64, |k| {
                out = classify(k);
                out.is_none()
            })?;
        }
        // The walk excludes its end cell; the cast includes it.
        Ok(out.or_else(|| classify(end_key)).unwrap_or(RayCast::Nothing))
    }

    /// Bytes the store holds.
    pub fn memory_bytes(&self) -> usize {
        self.store.memory_bytes()
    }
}

/// Digits after the point to try first for centres of cells of edge `size`: one more than
/// the edge needs (0.1 m cells have centres at 0.05 m). Fewer could only print the same
/// value: a decimal with fewer digits that passes also passes padded with zeros.
fn first_digits(size: f64) -> usize {
    ((-size.log10()).ceil() + 1.0).clamp(0.0, 17.0) as usize
}

/// The shortest decimal (fewest digits after the point, trying from `start`) within a few
/// ulps of `local + offset` that `accept`s, as the f64 nearest it; `local + offset` itself
/// when none does. "A few ulps" covers the rounding of `(k + 0.5)·size` and of the sum.
fn short_decimal(local: f64, offset: f64, start: usize, accept: impl Fn(f64) -> bool) -> f64 {
    let exact = local + offset;
    let tol = (local.abs().max(exact.abs()) * f64::EPSILON * 4.0).max(f64::MIN_POSITIVE);
    for digits in start..=17 {
        let v: f64 = match format!("{exact:.digits$}").parse() {
            Ok(v) => v,
            Err(_) => break,
        };
        if (v - exact).abs() <= tol && accept(v) {
            return v;
        }
    }
    exact
}
