//! rmap's maps ↔ OctoMap trees ([`rmap_io::OctomapTree`]).
//!
//! OctoMap keys are 16 bits per axis with the origin at key 32768, so OctoMap key `k` is
//! rmap key `k − 32768`: OctoMap's root is the 2^16-cell cube around the origin, and its
//! depth `d` is rmap's octree depth `d + 5`. Both trees are pruned the same way (eight
//! known equal leaves collapse) and both keep the maximum of the children in an inner node,
//! so the tree built here from a map's leaves is the one OctoMap holds for the same cells.

use std::path::Path;

use rayon::prelude::*;
use rmap_geom::{Aabb3, CellKey, Grid};
use rmap_io::{
    OCTOMAP_DEPTH, OCTOMAP_KEY_OFFSET, OctomapFormat, OctomapNode, OctomapTree, OctomapTreeId,
};

use crate::map::OccupancyMap;
use crate::model::SensorModel;
use crate::store::CoarseKey;
use crate::structure::{MapParams, Structure};
use crate::{Error, Result};

/// The rmap key range OctoMap's keys cover on each axis.
const OCTO_MIN: i64 = -(OCTOMAP_KEY_OFFSET as i64);
const OCTO_MAX: i64 = OCTOMAP_KEY_OFFSET as i64 - 1;

/// The most cells an OctoMap tree is expanded into (16 bytes each while loading).
const MAX_EXPANDED_CELLS: u128 = 1 << 27;

/// A leaf in OctoMap's key space: Morton code of its minimum cell, level, value.
#[derive(Debug, Clone, Copy)]
struct Leaf {
    code: u64,
    level: u32,
    value: f32,
}

/// Inclusive key bounds `(min, max)` per axis.
type KeyBox = ([i64; 3], [i64; 3]);

/// Blocks of a map's leaves that OctoMap can hold, clipped to `crop` (rmap keys, inclusive),
/// and the key extent of what lies beyond OctoMap's range.
fn collect_leaves(
    map: &OccupancyMap,
    crop: Option<(CellKey, CellKey)>,
) -> (Vec<Leaf>, Option<KeyBox>) {
    let mut leaves = Vec::new();
    let mut outside: Option<KeyBox> = None;
    let (crop_lo, crop_hi) = match crop {
        Some((a, b)) => (a.to_array().map(i64::from), b.to_array().map(i64::from)),
        // No crop: everything is kept, and what OctoMap cannot hold is reported.
        None => ([i64::MIN; 3], [i64::MAX; 3]),
    };
    let mut stack: Vec<CoarseKey> = Vec::new();
    let mut all: Option<KeyBox> = None;
    map.store().for_each_leaf(&mut |k, v| {
        let lo = k.min.to_array().map(i64::from);
        let e = all.get_or_insert((lo, lo));
        for a in 0..3 {
            e.0[a] = e.0[a].min(lo[a]);
            e.1[a] = e.1[a].max(lo[a] + (1i64 << k.level) - 1);
        }
        stack.push(k);
        while let Some(b) = stack.pop() {
            let lo = b.min.to_array().map(i64::from);
            let hi = lo.map(|x| x + (1i64 << b.level) - 1);
            let inside = |l: [i64; 3], h: [i64; 3]| (0..3).all(|a| lo[a] >= l[a] && hi[a] <= h[a]);
            let disjoint = |l: [i64; 3], h: [i64; 3]| (0..3).any(|a| hi[a] < l[a] || lo[a] > h[a]);
            if disjoint(crop_lo, crop_hi) {
                continue;
            }
            if b.level < OCTOMAP_DEPTH && inside([OCTO_MIN; 3], [OCTO_MAX; 3]) {
                if inside(crop_lo, crop_hi) {
                    // The Morton code of OctoMap's (unsigned, 16-bit) key: rmap-geom's.
                    let u = lo.map(|x| (x - OCTO_MIN) as u32);
                    let code = CellKey::from_unsigned(u).morton();
                    leaves.push(Leaf { code, level: b.level, value: v });
                    continue;
                }
            } else if b.level < OCTOMAP_DEPTH && disjoint([OCTO_MIN; 3], [OCTO_MAX; 3]) {
                // Aligned blocks below level 16 lie wholly inside or outside OctoMap's cube.
                let e = outside.get_or_insert((lo, hi));
                for a in 0..3 {
                    e.0[a] = e.0[a].min(lo[a]);
                    e.1[a] = e.1[a].max(hi[a]);
                }
                continue;
            }
            // Straddles the crop or OctoMap's cube: its eight children.
            let half = b.level - 1;
            for c in 0..8 {
                let off = |a: usize| if c >> a & 1 == 1 { 1i32 << half } else { 0 };
                let min = CellKey::new(b.min.x + off(0), b.min.y + off(1), b.min.z + off(2));
                stack.push(CoarseKey { min, level: half });
            }
        }
    });
    // What is reported is the whole map's extent.
    (leaves, outside.and(all))
}

/// Append the canonical (pruned) subtree of `leaves` (sorted by code, all below one node at
/// `depth`) to `out`.
fn build(leaves: &[Leaf], depth: u32, out: &mut Vec<OctomapNode>) {
    let level = OCTOMAP_DEPTH - depth;
    if leaves.len() == 1 && leaves[0].level == level || level == 0 {
        out.push(OctomapNode { log_odds: leaves[0].value, children: 0 });
        return;
    }
    let idx = out.len();
    out.push(OctomapNode { log_odds: 0.0, children: 0 });
    let shift = 3 * (level - 1);
    let digit = |l: &Leaf| (l.code >> shift & 7) as u8;
    let mut mask = 0u8;
    let mut max = -f32::MAX;
    let mut equal_leaves = true;
    let mut first: Option<f32> = None;
    let mut i = 0;
    while i < leaves.len() {
        let c = digit(&leaves[i]);
        let n = leaves[i..].iter().position(|l| digit(l) != c).unwrap_or(leaves.len() - i);
        let child = out.len();
        build(&leaves[i..i + n], depth + 1, out);
        mask |= 1 << c;
        let k = out[child];
        max = max.max(k.log_odds);
        equal_leaves &= k.children == 0 && *first.get_or_insert(k.log_odds) == k.log_odds;
        i += n;
    }
    if mask == 0xff && equal_leaves {
        // OctoMap's pruneNode: eight equal leaves become their parent.
        out.truncate(idx + 1);
        out[idx] = OctomapNode { log_odds: max, children: 0 };
    } else {
        out[idx] = OctomapNode { log_odds: max, children: mask };
    }
}

impl OccupancyMap {
    /// The OctoMap tree of this map's cells (an octree's pruned nodes stay whole): log-odds
    /// leaves, inner nodes the maximum of their children, pruned as OctoMap prunes.
    ///
    /// `crop` (metres) keeps only the cells whose box lies in it; without it, a cell beyond
    /// OctoMap's ±32768 cells per axis is an error naming the map's extent.
    pub fn to_octomap_tree(&self, crop: Option<&Aabb3>) -> Result<OctomapTree> {
        let grid = &self.params().grid;
        // OctoMap's files hold no world offset: written as it is, the map would land
        // `offset` metres from where it belongs.
        if self.offset() != rmap_geom::Vector3::zeros() {
            let o = self.offset();
            return Err(Error::NotOctomap(format!(
                "the map has a world offset ({}, {}, {}) m (--offset) and OctoMap files hold none; \
                 build it without --offset (within ±32768 cells of the origin) to write .bt/.ot",
                o.x, o.y, o.z
            )));
        }
        if !grid.is_cubic() {
            let s = grid.cell_size();
            return Err(Error::NotOctomap(format!(
                "OctoMap's cells are cubes; this map's are {} x {} x {} m",
                s[0], s[1], s[2]
            )));
        }
        let res = grid.cell_size()[0];
        let crop = match crop {
            None => None,
            Some(b) => Some(crop_keys(grid, b)?),
        };
        let (mut leaves, outside) = collect_leaves(self, crop);
        if let Some((lo, hi)) = outside {
            let m = |k: i64| k as f64 * res;
            let reach = (0..3)
                .map(|a| (-m(lo[a]) / 32768.0).max(m(hi[a] + 1) / 32768.0))
                .fold(0.0f64, f64::max);
            return Err(Error::NotOctomap(format!(
                "the map reaches x {:.3}..{:.3}, y {:.3}..{:.3}, z {:.3}..{:.3} m, beyond OctoMap's ±32768 cells \
                 per axis ({} m at res {res}); a resolution of {} m or coarser would fit, or \
                 --crop X0,Y0,Z0,X1,Y1,Z1 keeps a part",
                m(lo[0]),
                m(hi[0] + 1),
                m(lo[1]),
                m(hi[1] + 1),
                m(lo[2]),
                m(hi[2] + 1),
                32768.0 * res,
                // Rounded up in the third significant digit so that it does fit.
                round_up_3(reach)
            )));
        }
        leaves.par_sort_unstable_by_key(|l| l.code);
        let mut tree = OctomapTree::new(OctomapTreeId::OcTree, res);
        if !leaves.is_empty() {
            tree.nodes.reserve(leaves.len() + leaves.len() / 4);
            build(&leaves, 0, &mut tree.nodes);
        }
        Ok(tree)
    }

    /// The bytes of this map as OctoMap writes its tree: `.bt` as `OcTree::writeBinary`
    /// (maximum likelihood, then pruned), `.ot` as `OcTree::write` (log-odds).
    pub fn to_octomap_bytes(&self, format: OctomapFormat, crop: Option<&Aabb3>) -> Result<Vec<u8>> {
        let tree = self.to_octomap_tree(crop)?;
        Ok(octomap_bytes(tree, format, &self.params().model))
    }

    /// Write the map as an OctoMap file, atomically (format by extension `.bt` / `.ot`).
    pub fn save_octomap(&self, path: &Path, crop: Option<&Aabb3>) -> Result<()> {
        use std::io::Write;
        let format = OctomapFormat::from_path(path).ok_or_else(|| {
            Error::NotOctomap(format!("{}: an OctoMap file ends in .bt or .ot", path.display()))
        })?;
        let bytes = self.to_octomap_bytes(format, crop).map_err(|e| match e {
            Error::NotOctomap(m) => Error::NotOctomap(format!("{}: {m}", path.display())),
            e => e,
        })?;
        let io = |source| Error::Io { path: path.to_path_buf(), source };
        let mut f = rmap_io::AtomicFile::create(path)?;
        f.write_all(&bytes).map_err(io)?;
        f.commit()?;
        Ok(())
    }

    /// A map of `structure` holding an OctoMap tree's leaves (a `.bt`'s at the clamping
    /// bounds it was read with). The model is OctoMap's default.
    pub fn from_octomap_tree(tree: &OctomapTree, structure: Structure) -> Result<OccupancyMap> {
        let grid = Grid::cubic(tree.resolution)?;
        let params = MapParams::new(structure, grid);
        let mut map = OccupancyMap::new(MapParams { model: SensorModel::default(), ..params })?;
        // Leaves become cells: refuse a tree whose coarse leaves stand for more cells than
        // fit in memory (a few bytes of `.bt` can say "all of space is free").
        let mut total: u128 = 0;
        tree.for_each_leaf(|l| total += 1u128 << (3 * l.level));
        if total > MAX_EXPANDED_CELLS {
            return Err(Error::NotOctomap(format!(
                "the tree's leaves stand for {total} cells, more than the {MAX_EXPANDED_CELLS} \
                 an rmap map is built from here"
            )));
        }
        let mut cells: Vec<(CellKey, f32)> = Vec::with_capacity(total as usize);
        tree.for_each_leaf(|l| {
            let n = 1i32 << l.level;
            let base = l.key.map(|k| k as i32 - OCTOMAP_KEY_OFFSET);
            for z in 0..n {
                for y in 0..n {
                    for x in 0..n {
                        cells.push((
                            CellKey::new(base[0] + x, base[1] + y, base[2] + z),
                            crate::model::read_log_odds(l.log_odds),
                        ));
                    }
                }
            }
        });
        map.store_mut().set_cells(&cells);
        Ok(map)
    }
}

/// Bytes of `tree` as OctoMap writes it with `model`'s clamping and threshold.
pub fn octomap_bytes(mut tree: OctomapTree, format: OctomapFormat, model: &SensorModel) -> Vec<u8> {
    let mut out = Vec::new();
    match format {
        OctomapFormat::Full => tree.write_ot(&mut out),
        OctomapFormat::Binary => {
            tree.to_max_likelihood(model.min_log(), model.max_log(), model.threshold_log());
            tree.prune();
            tree.write_bt(model.threshold_log(), &mut out);
        }
    }
    out
}

fn round_up_3(x: f64) -> f64 {
    if x <= 0.0 {
        return x;
    }
    let p = 10f64.powi(x.log10().floor() as i32 - 2);
    (x / p).ceil() * p
}

/// The inclusive rmap key range of the cells whose box lies within `b`.
fn crop_keys(grid: &Grid, b: &Aabb3) -> Result<(CellKey, CellKey)> {
    let s = grid.cell_size()[0];
    let lo = [0, 1, 2].map(|a| (b.min[a] / s).ceil() as i64);
    let hi = [0, 1, 2].map(|a| (b.max[a] / s).floor() as i64 - 1);
    if (0..3).any(|a| !(b.min[a].is_finite() && b.max[a].is_finite()) || lo[a] > hi[a]) {
        return Err(Error::InvalidParameter {
            name: "crop",
            reason: "the box must be finite and hold at least one cell".into(),
        });
    }
    let clamp = |v: i64| v.clamp(OCTO_MIN - 1, OCTO_MAX + 1) as i32;
    Ok((CellKey::from_array(lo.map(clamp)), CellKey::from_array(hi.map(clamp))))
}
