//! Merging maps of one grid (`rmap merge`): cell by cell under a policy, in argument
//! order, so the same inputs give the same map.
//!
//! Maps are added one at a time ([`Merger::add`]): what is held is the merged cells so far
//! plus one input. Tile maps (`rmap insert --tile`) merge only with tiles of the same split,
//! each tile once: their keys are disjoint, and the union of all `N` is the map one process
//! builds from the same inputs.

use std::cmp::Ordering;
use std::path::{Path, PathBuf};

use rmap_geom::CellKey;

use crate::map::OccupancyMap;
use crate::structure::{MapParams, Structure};
use crate::tile::Tile;
use crate::{Error, Result};

/// How two inputs' values of one cell combine (`--policy`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MergePolicy {
    /// Add the log-odds, then clamp to the sensor model's bounds (independent evidence).
    #[default]
    Sum,
    /// The larger log-odds (the more occupied).
    Max,
    /// The later input's value.
    Newer,
}

impl std::str::FromStr for MergePolicy {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        match s {
            "sum" => Ok(MergePolicy::Sum),
            "max" => Ok(MergePolicy::Max),
            "newer" => Ok(MergePolicy::Newer),
            other => Err(format!("unknown merge policy '{other}' (expected sum, max or newer)")),
        }
    }
}

/// What the first input fixed, and where it came from.
#[derive(Debug)]
struct First {
    path: PathBuf,
    params: MapParams,
    offset: rmap_geom::Vector3,
    tile: Option<Tile>,
    scans: u64,
    points: u64,
}

/// Maps merged one at a time: [`Merger::add`] each input in order, then [`Merger::finish`].
#[derive(Debug)]
pub struct Merger {
    policy: MergePolicy,
    first: Option<First>,
    /// The merged cells so far, sorted by key `(z, y, x)`.
    cells: Vec<(CellKey, f32)>,
    /// Tiles seen: index and file, in input order.
    tiles: Vec<(u64, PathBuf)>,
    scans: u64,
    points: u64,
}

impl Merger {
    /// An empty merge under `policy`.
    pub fn new(policy: MergePolicy) -> Self {
        Merger { policy, first: None, cells: Vec::new(), tiles: Vec::new(), scans: 0, points: 0 }
    }

    /// Merge `map` (read from `path`, which errors name) into what was added before.
    /// Errors when its grid, sensor model, free-space model or offset differ from the first
    /// input's, or when tiles and whole maps mix, splits differ, a tile comes twice or tiles
    /// were built from different scans.
    pub fn add(&mut self, path: &Path, map: OccupancyMap) -> Result<()> {
        let cells = map.cells_sorted();
        self.add_cells(path, map, cells)
    }

    /// [`Merger::add`] for a map whose cells come apart from it, sorted by key `(z, y, x)`
    /// (as [`OccupancyMap::from_bytes_unstored`] reads them; `map`'s own cells are ignored).
    pub fn add_cells(
        &mut self,
        path: &Path,
        map: OccupancyMap,
        cells: Vec<(CellKey, f32)>,
    ) -> Result<()> {
        let bad = |reason: String| Error::Merge { path: path.to_path_buf(), reason };
        let Some(first) = &self.first else {
            self.first = Some(First {
                path: path.to_path_buf(),
                params: *map.params(),
                offset: map.offset(),
                tile: map.tile(),
                scans: map.scans(),
                points: map.points(),
            });
            if let Some(t) = map.tile() {
                self.tiles.push((t.index(), path.to_path_buf()));
            }
            self.scans = map.scans();
            self.points = map.points();
            self.cells = cells;
            return Ok(());
        };
        let (p, q) = (&first.params, map.params());
        let fname = first.path.display();
        if p.grid != q.grid {
            return Err(bad(format!(
                "cells of {:?} m, but {fname}'s are {:?} m: merge maps of one resolution",
                q.grid.cell_size(),
                p.grid.cell_size()
            )));
        }
        if p.model != q.model {
            let m = |s: &crate::SensorModel| {
                format!(
                    "hit {} miss {} clamp {},{} threshold {}",
                    s.p_hit, s.p_miss, s.clamp_min, s.clamp_max, s.occupied_threshold
                )
            };
            return Err(bad(format!(
                "sensor model {}, but {fname}'s is {}: their log-odds do not add up",
                m(&q.model),
                m(&p.model)
            )));
        }
        if p.free_space != q.free_space {
            return Err(bad(format!(
                "free space {}, but {fname}'s is {}",
                q.free_space, p.free_space
            )));
        }
        if first.offset != map.offset() {
            let (a, b) = (map.offset(), first.offset);
            return Err(bad(format!(
                "world offset {},{},{}, but {fname}'s is {},{},{}: its keys mean other places",
                a.x, a.y, a.z, b.x, b.y, b.z
            )));
        }
        match (first.tile, map.tile()) {
            (None, None) => {
                self.scans = self.scans.saturating_add(map.scans());
                self.points = self.points.saturating_add(map.points());
            }
            (Some(_), None) | (None, Some(_)) => {
                let (tiled, whole) = if first.tile.is_some() {
                    (fname.to_string(), path.display().to_string())
                } else {
                    (path.display().to_string(), fname.to_string())
                };
                return Err(bad(format!(
                    "{tiled} is a tile and {whole} a whole map: merge the tiles first, then the maps"
                )));
            }
            (Some(a), Some(b)) => {
                if a.split() != b.split() || a.depth() != b.depth() {
                    return Err(bad(format!("tile {b}, but {fname} is tile {a}: splits differ")));
                }
                if let Some((_, other)) = self.tiles.iter().find(|t| t.0 == b.index()) {
                    return Err(bad(format!(
                        "tile {b} overlaps {}, also tile {b}: tiles merge once each",
                        other.display()
                    )));
                }
                if (map.scans(), map.points()) != (first.scans, first.points) {
                    return Err(bad(format!(
                        "tile of {} scans, {} points, but {fname}'s has {} scans, {} points: \
                         tiles of different inputs",
                        map.scans(),
                        map.points(),
                        first.scans,
                        first.points
                    )));
                }
                self.tiles.push((b.index(), path.to_path_buf()));
            }
        }
        let tiled = first.tile.is_some();
        let (lo, hi) = (first.params.model.min_log(), first.params.model.max_log());
        let policy = self.policy;
        let old = std::mem::take(&mut self.cells);
        let new = cells;
        drop(map);
        let mut out = Vec::with_capacity(old.len() + new.len());
        let (mut i, mut j) = (0, 0);
        while i < old.len() && j < new.len() {
            match old[i].0.cmp(&new[j].0) {
                Ordering::Less => {
                    out.push(old[i]);
                    i += 1;
                }
                Ordering::Greater => {
                    out.push(new[j]);
                    j += 1;
                }
                Ordering::Equal => {
                    if tiled {
                        // The loader checks each tile's cells: only a lying file gets here.
                        return Err(bad(format!(
                            "cell {:?} is also in an earlier tile: tiles overlap",
                            new[j].0.to_array()
                        )));
                    }
                    let (a, b) = (old[i].1, new[j].1);
                    let v = match policy {
                        // OctoMap's addValue then clamp, in f32.
                        MergePolicy::Sum => (a + b).clamp(lo, hi),
                        MergePolicy::Max => a.max(b),
                        MergePolicy::Newer => b,
                    };
                    out.push((old[i].0, v));
                    i += 1;
                    j += 1;
                }
            }
        }
        out.extend_from_slice(&old[i..]);
        out.extend_from_slice(&new[j..]);
        self.cells = out;
        Ok(())
    }

    /// For merged tiles: the split's tile count and the indices no input held, ascending.
    pub fn missing_tiles(&self) -> Option<(u64, Vec<u64>)> {
        let t = self.first.as_ref()?.tile?;
        let mut have: Vec<u64> = self.tiles.iter().map(|t| t.0).collect();
        have.sort_unstable();
        let count = t.count();
        // At most a few missing are listed by the caller; a huge split is not walked.
        let missing = if count <= 1 << 20 {
            (0..count).filter(|i| have.binary_search(i).is_err()).collect()
        } else {
            Vec::new()
        };
        Some((count, missing))
    }

    /// The merged map, on `structure` (default: the first input's). Its scans and points
    /// are the inputs' sums, or for tiles the count each tile holds. `None` before any input.
    pub fn finish(self, structure: Option<Structure>) -> Result<Option<OccupancyMap>> {
        let Some(first) = self.first else { return Ok(None) };
        let params =
            MapParams { structure: structure.unwrap_or(first.params.structure), ..first.params };
        params.model.validate()?;
        let mut store = params.structure.create(&params)?;
        store.set_cells(&self.cells);
        Ok(Some(OccupancyMap::from_parts(params, store, self.scans, self.points, first.offset)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{InsertOptions, TileSplit};
    use rmap_geom::{Grid, Point3};

    fn scan(seed: u64) -> Vec<Point3> {
        (0..300)
            .map(|i| {
                let t = (i as f64 + seed as f64 * 0.37) * 0.05;
                Point3::new(4.0 * t.cos(), 3.0 * t.sin(), -0.5 + 0.01 * i as f64)
            })
            .collect()
    }

    fn map(structure: Structure, tile: Option<Tile>, scans: &[u64]) -> OccupancyMap {
        let mut m =
            OccupancyMap::new(MapParams::new(structure, Grid::cubic(0.2).unwrap())).unwrap();
        m.set_tile(tile).unwrap();
        for &s in scans {
            let o = Point3::new(0.1 * s as f64, -0.05, 0.3);
            m.insert_scan(&o, &scan(s), &InsertOptions::default()).unwrap();
        }
        m
    }

    fn merged(policy: MergePolicy, maps: Vec<OccupancyMap>) -> OccupancyMap {
        let mut m = Merger::new(policy);
        for (i, x) in maps.into_iter().enumerate() {
            m.add(Path::new(&format!("m{i}.rmap")), x).unwrap();
        }
        m.finish(None).unwrap().unwrap()
    }

    #[test]
    fn eight_tiles_merge_to_the_whole_map_byte_for_byte() {
        for s in [Structure::Octree, Structure::Hash] {
            let whole = map(s, None, &[0, 1, 2]);
            let tiles: Vec<OccupancyMap> = (0..8)
                .map(|i| map(s, Some(Tile::new(i, 8, TileSplit::Octants).unwrap()), &[0, 1, 2]))
                .collect();
            assert!(tiles.iter().filter(|t| !t.store().is_empty()).count() >= 4);
            assert_eq!(merged(MergePolicy::Sum, tiles).to_bytes(), whole.to_bytes());
            let xy: Vec<OccupancyMap> = (0..16)
                .rev()
                .map(|i| map(s, Some(Tile::new(i, 16, TileSplit::Xy).unwrap()), &[0, 1, 2]))
                .collect();
            assert_eq!(merged(MergePolicy::Max, xy).to_bytes(), whole.to_bytes());
        }
    }

    #[test]
    fn policies_combine_shared_cells() {
        let a = map(Structure::Hash, None, &[0]);
        let b = map(Structure::Hash, None, &[1]);
        let (ca, cb) = (a.cells_sorted(), b.cells_sorted());
        let model = a.params().model;
        let sum = merged(MergePolicy::Sum, vec![a, b]);
        let (lo, hi) = (model.min_log(), model.max_log());
        let get = |c: &[(CellKey, f32)], k| c.iter().find(|x| x.0 == k).map(|x| x.1);
        let mut shared = 0;
        for (k, v) in sum.cells_sorted() {
            let want = match (get(&ca, k), get(&cb, k)) {
                (Some(x), Some(y)) => {
                    shared += 1;
                    (x + y).clamp(lo, hi)
                }
                (Some(x), None) | (None, Some(x)) => x,
                (None, None) => panic!("cell {k:?} from nowhere"),
            };
            assert_eq!(v, want);
        }
        assert!(shared > 50, "{shared}");
        assert_eq!((sum.scans(), sum.points()), (2, 600));
        let a = map(Structure::Hash, None, &[0]);
        let b = map(Structure::Octree, None, &[1]);
        let newer = merged(MergePolicy::Newer, vec![a, b]);
        let max = merged(
            MergePolicy::Max,
            vec![map(Structure::Hash, None, &[0]), map(Structure::Hash, None, &[1])],
        );
        for (k, v) in newer.cells_sorted() {
            assert_eq!(Some(v), get(&cb, k).or(get(&ca, k)));
        }
        for (k, v) in max.cells_sorted() {
            let w = match (get(&ca, k), get(&cb, k)) {
                (Some(x), Some(y)) => x.max(y),
                (x, y) => x.or(y).unwrap(),
            };
            assert_eq!(v, w);
        }
        assert_eq!(newer.params().structure, Structure::Hash);
    }

    #[test]
    fn mismatches_are_errors_naming_the_file() {
        let fine = || map(Structure::Hash, None, &[0]);
        let mut coarse =
            OccupancyMap::new(MapParams::new(Structure::Hash, Grid::cubic(0.3).unwrap())).unwrap();
        coarse.insert_scan(&Point3::origin(), &scan(0), &InsertOptions::default()).unwrap();
        let mut m = Merger::new(MergePolicy::Sum);
        m.add(Path::new("a.rmap"), fine()).unwrap();
        let e = m.add(Path::new("b.rmap"), coarse).unwrap_err().to_string();
        assert!(
            e.starts_with("b.rmap: ") && e.contains("a.rmap") && e.contains("resolution"),
            "{e}"
        );
        let t = |i| map(Structure::Hash, Some(Tile::new(i, 8, TileSplit::Octants).unwrap()), &[0]);
        let e = m.add(Path::new("c.rmap"), t(3)).unwrap_err().to_string();
        assert!(e.contains("tile") && e.contains("whole map"), "{e}");
        let mut m = Merger::new(MergePolicy::Sum);
        m.add(Path::new("t3.rmap"), t(3)).unwrap();
        let e = m.add(Path::new("t3b.rmap"), t(3)).unwrap_err().to_string();
        assert!(e.contains("overlaps t3.rmap"), "{e}");
        let e = m
            .add(
                Path::new("x.rmap"),
                map(Structure::Hash, Some(Tile::new(3, 64, TileSplit::Octants).unwrap()), &[0]),
            )
            .unwrap_err()
            .to_string();
        assert!(e.contains("splits differ"), "{e}");
        let e = m
            .add(
                Path::new("y.rmap"),
                map(Structure::Hash, Some(Tile::new(4, 8, TileSplit::Octants).unwrap()), &[0, 1]),
            )
            .unwrap_err()
            .to_string();
        assert!(e.contains("different inputs"), "{e}");
        m.add(Path::new("t5.rmap"), t(5)).unwrap();
        let (n, missing) = m.missing_tiles().unwrap();
        assert_eq!((n, missing), (8, vec![0, 1, 2, 4, 6, 7]));
    }
}
