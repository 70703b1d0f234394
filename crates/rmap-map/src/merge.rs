//! Merging maps of one grid (`rmap merge`): cell by cell under a policy, in argument
//! order, so the same inputs give the same map.
//!
//! Map files of versions 3 and 4 merge block by block ([`StreamingMerge`]): the inputs' blocks
//! come sorted, so what is held is one block per input, whatever the maps' size. Other
//! maps are added one at a time ([`Merger::add`]): what is held is the merged cells so far
//! plus one input. Tile maps (`rmap insert --tile`) merge only with tiles of the same split,
//! each tile once: their keys are disjoint, and the union of all `N` is the map one process
//! builds from the same inputs.

use std::cmp::{Ordering, Reverse};
use std::collections::BinaryHeap;
use std::path::{Path, PathBuf};

use rmap_geom::CellKey;

use crate::file::{MapFileBlocks, MapFileWriter};
use crate::map::OccupancyMap;
use crate::scan::{BLOCK_CELLS, BLOCK_LEVEL, BlockMask};
use crate::store::CellBlock;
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

flag_names!(MergePolicy, "merge policy", { Sum => "sum", Max => "max", Newer => "newer" });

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
        let first = self.first.is_none();
        self.admit(path, &map)?;
        drop(map);
        if first {
            self.cells = cells;
            return Ok(());
        }
        let bad = |reason: String| Error::Merge { path: path.to_path_buf(), reason };
        let (tiled, combine) = self.combine();
        let old = std::mem::take(&mut self.cells);
        let new = cells;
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
                    out.push((old[i].0, combine(old[i].1, new[j].1)));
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

    /// Check `map`'s header against the first input's (or make it the first) and count
    /// its tile, scans and points: everything [`Merger::add`] checks but the cells.
    fn admit(&mut self, path: &Path, map: &OccupancyMap) -> Result<()> {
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
        Ok(())
    }

    /// Whether the inputs are tiles, and how an earlier and a later value of one cell
    /// combine. Only after the first input.
    fn combine(&self) -> (bool, impl Fn(f32, f32) -> f32 + use<>) {
        let first = self.first.as_ref().expect("an input");
        let (lo, hi) = (first.params.model.min_log(), first.params.model.max_log());
        let policy = self.policy;
        let combine = move |a: f32, b: f32| match policy {
            // OctoMap's addValue then clamp, in f32.
            MergePolicy::Sum => (a + b).clamp(lo, hi),
            MergePolicy::Max => a.max(b),
            MergePolicy::Newer => b,
        };
        (first.tile.is_some(), combine)
    }

    /// The merged map's header (no cells) on `structure` (default: the first input's).
    fn header(&self, structure: Option<Structure>) -> Result<Option<OccupancyMap>> {
        let Some(first) = &self.first else { return Ok(None) };
        let params =
            MapParams { structure: structure.unwrap_or(first.params.structure), ..first.params };
        params.model.validate()?;
        let store = params.structure.create(&params)?;
        Ok(Some(OccupancyMap::from_parts(params, store, self.scans, self.points, first.offset)))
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
        let Some(mut map) = self.header(structure)? else { return Ok(None) };
        map.store_mut().set_cells(&self.cells);
        Ok(Some(map))
    }
}

/// Map files of version 3 or 4 merged block by block into a map file: the inputs' blocks come in
/// one order (increasing code), so a k-way merge holds one block per input and writes
/// each merged block as it is complete. Memory is a read buffer and a block per input,
/// whatever the maps' size. The bytes are [`Merger`]'s map saved ([`OccupancyMap::save`]):
/// a map file's blocks do not depend on its structure, only byte 12 names it.
#[derive(Debug)]
pub struct StreamingMerge {
    policy: MergePolicy,
    paths: Vec<PathBuf>,
    /// The headers' checks and counts (no cells).
    merger: Merger,
    inputs: Vec<MapFileBlocks>,
}

/// The process's limit on open files stopped [`StreamingMerge::open`], which holds every
/// input open at once: say so, and what to raise, instead of the bare system error.
fn too_many_open(e: Error, inputs: usize) -> Error {
    /// `EMFILE`, the same number on Linux, macOS and the BSDs.
    const EMFILE: i32 = 24;
    match e {
        Error::Io { path, source } if cfg!(unix) && source.raw_os_error() == Some(EMFILE) => {
            let reason = format!(
                "{source}: the merge holds all {inputs} inputs open at once; raise the limit \
                 (`ulimit -n`) above {inputs}"
            );
            Error::Merge { path, reason }
        }
        e => e,
    }
}

impl StreamingMerge {
    /// Open every input and check the headers as [`Merger::add`] does, in order. `None`
    /// when an input is a map file of version 1 or 2 (an older one: merge through [`Merger`]).
    pub fn open(policy: MergePolicy, paths: &[PathBuf]) -> Result<Option<Self>> {
        if paths.is_empty() {
            return Ok(None);
        }
        let mut merger = Merger::new(policy);
        let mut inputs = Vec::with_capacity(paths.len());
        for path in paths {
            let opened = MapFileBlocks::open(path).map_err(|e| too_many_open(e, paths.len()))?;
            let Some((map, blocks)) = opened else { return Ok(None) };
            merger.admit(path, &map)?;
            inputs.push(blocks);
        }
        Ok(Some(StreamingMerge { policy, paths: paths.to_vec(), merger, inputs }))
    }

    /// As [`Merger::missing_tiles`].
    pub fn missing_tiles(&self) -> Option<(u64, Vec<u64>)> {
        self.merger.missing_tiles()
    }

    /// Merge into `out` (a map file on `structure`, default the first input's) through
    /// [`rmap_io::AtomicFile`]: it appears only when every input was read whole and
    /// checked. To a device or a pipe, which cannot wait, the inputs are read and checked
    /// once before (twice the reading, still bounded memory).
    pub fn write(self, structure: Option<Structure>, out: &Path) -> Result<()> {
        let to_err = crate::file::atomic_err(out);
        let mut file = rmap_io::AtomicFile::create(out).map_err(to_err)?;
        let this = if file.is_deferred() {
            self
        } else {
            let (policy, paths) = (self.policy, self.paths.clone());
            self.merge_into(structure, std::io::sink(), out)?;
            // The first pass read block files; one replaced meanwhile is an error, not a
            // fallback, since the output has begun.
            Self::open(policy, &paths)?.ok_or_else(|| Error::Merge {
                path: paths.first().cloned().unwrap_or_default(),
                reason: "an input changed between the checking pass and the merge".into(),
            })?
        };
        this.merge_into(structure, &mut file, out)?;
        file.commit().map_err(to_err)
    }

    /// The k-way merge: the smallest code among the inputs' current blocks, its cells
    /// combined in input order (as [`Merger`] does), written; those inputs read on.
    fn merge_into(
        mut self,
        structure: Option<Structure>,
        out: impl std::io::Write,
        out_path: &Path,
    ) -> Result<()> {
        let io = |source| Error::Io { path: out_path.to_path_buf(), source };
        let header = self.merger.header(structure)?.ok_or_else(|| Error::Merge {
            path: out_path.to_path_buf(),
            reason: "no input to merge".into(),
        })?;
        let (tiled, combine) = self.merger.combine();
        let mut w = MapFileWriter::new(&header, out).map_err(io)?;
        let empty = || CellBlock { code: 0, known: BlockMask::EMPTY, values: Vec::new() };
        let mut current: Vec<CellBlock> = self.inputs.iter().map(|_| empty()).collect();
        let mut next = BinaryHeap::with_capacity(self.inputs.len());
        for (i, input) in self.inputs.iter_mut().enumerate() {
            if input.next_block(&mut current[i])? {
                next.push(Reverse((current[i].code, i)));
            }
        }
        let mut group: Vec<usize> = Vec::with_capacity(self.inputs.len());
        let mut values = [0f32; BLOCK_CELLS];
        let mut packed: Vec<f32> = Vec::with_capacity(BLOCK_CELLS);
        while let Some(Reverse((code, i))) = next.pop() {
            group.clear();
            group.push(i);
            while let Some(&Reverse((c, j))) = next.peek()
                && c == code
            {
                next.pop();
                group.push(j);
            }
            if let [i] = group[..] {
                let b = &current[i];
                w.put_block(b.code, &b.known, &b.values).map_err(io)?;
            } else {
                // Combined in input (argument) order: `newer` and `sum`'s clamps need it.
                group.sort_unstable();
                let mut known = current[group[0]].known;
                for (bit, &v) in known.iter().zip(&current[group[0]].values) {
                    values[bit] = v;
                }
                for &j in &group[1..] {
                    let b = &current[j];
                    if tiled {
                        // Each tile's blocks lie in it (checked as read): only a lying
                        // file gets here.
                        let bit = known.and(&b.known).iter().next().unwrap_or(0);
                        let key = CellKey::from_morton(code << (3 * BLOCK_LEVEL) | bit as u64);
                        return Err(Error::Merge {
                            path: self.inputs[j].path().to_path_buf(),
                            reason: format!(
                                "cell {:?} is also in an earlier tile: tiles overlap",
                                key.to_array()
                            ),
                        });
                    }
                    for (bit, &v) in b.known.iter().zip(&b.values) {
                        values[bit] = if known.contains(bit) { combine(values[bit], v) } else { v };
                    }
                    known |= b.known;
                }
                packed.clear();
                packed.extend(known.iter().map(|bit| values[bit]));
                w.put_block(code, &known, &packed).map_err(io)?;
            }
            for &j in &group {
                if self.inputs[j].next_block(&mut current[j])? {
                    next.push(Reverse((current[j].code, j)));
                }
            }
        }
        w.finish().map_err(io)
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

    /// `maps` saved, merged by [`StreamingMerge`] on `structure` and by [`Merger`]: both
    /// files' bytes.
    fn both_ways(
        policy: MergePolicy,
        maps: &[OccupancyMap],
        structure: Option<Structure>,
    ) -> (Vec<u8>, Vec<u8>) {
        let dir = tempfile::tempdir().unwrap();
        let paths: Vec<PathBuf> = (0..maps.len())
            .map(|i| {
                let p = dir.path().join(format!("m{i}.rmap"));
                maps[i].save(&p).unwrap();
                p
            })
            .collect();
        let out = dir.path().join("out.rmap");
        StreamingMerge::open(policy, &paths).unwrap().unwrap().write(structure, &out).unwrap();
        let mut m = Merger::new(policy);
        for p in &paths {
            m.add(p, OccupancyMap::load(p).unwrap()).unwrap();
        }
        let in_memory = m.finish(structure).unwrap().unwrap().to_bytes();
        (std::fs::read(&out).unwrap(), in_memory)
    }

    /// A version-3 input (every block's values each) streams beside version-4 ones: the
    /// output is the merge of the same maps saved as version 4.
    #[test]
    fn version_3_inputs_stream_as_version_4_ones() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (map(Structure::Hash, None, &[0, 1]), map(Structure::Octree, None, &[2]));
        let [v3, v4a, v4b, out3, out4] =
            ["a3", "a4", "b4", "o3", "o4"].map(|n| dir.path().join(format!("{n}.rmap")));
        std::fs::write(&v3, crate::file::testing::as_v3(&a)).unwrap();
        a.save(&v4a).unwrap();
        b.save(&v4b).unwrap();
        assert_ne!(std::fs::read(&v3).unwrap(), std::fs::read(&v4a).unwrap());
        let merge = |inputs: [&PathBuf; 2], out: &PathBuf| {
            let paths = inputs.map(|p| p.clone());
            let m = StreamingMerge::open(MergePolicy::Sum, &paths).unwrap();
            m.expect("block files stream").write(None, out).unwrap();
            std::fs::read(out).unwrap()
        };
        assert_eq!(merge([&v3, &v4b], &out3), merge([&v4a, &v4b], &out4));
    }

    /// -0.0 and 0.0 are one log-odds, but an octree prunes eight equal children into one
    /// and expands it on saving with one of their bit patterns: a file holding both must
    /// merge to the same bytes whatever the structure and path (no insertion writes -0.0;
    /// another tool's file may).
    #[test]
    fn negative_zero_log_odds_are_read_as_zero_on_every_structure() {
        let mut m = map(Structure::Hash, None, &[]);
        let octant = |i: i32| CellKey::new(2 + (i & 1), 4 + (i >> 1 & 1), 6 + (i >> 2));
        let cells: Vec<_> = (0..8).map(|i| (octant(i), if i == 5 { -0.0 } else { 0.0 })).collect();
        m.store_mut().set_cells(&cells);
        for structure in Structure::ALL {
            let (streamed, in_memory) =
                both_ways(MergePolicy::Sum, std::slice::from_ref(&m), Some(structure));
            assert_eq!(streamed, in_memory, "{structure}: streamed against in memory");
            // One block, of eight values 0.0.
            let blocks = crate::file::testing::listed_blocks(&streamed);
            let bits: Vec<u32> =
                blocks.iter().flat_map(|b| &b.values).map(|v| v.to_bits()).collect();
            assert_eq!(bits, [0; 8], "{structure}: the values are not all 0.0");
        }
    }

    #[test]
    fn eight_tiles_merge_to_the_whole_map_byte_for_byte() {
        for s in [Structure::Octree, Structure::Hash] {
            let whole = map(s, None, &[0, 1, 2]);
            let tiles: Vec<OccupancyMap> = (0..8)
                .map(|i| map(s, Some(Tile::new(i, 8, TileSplit::Octants).unwrap()), &[0, 1, 2]))
                .collect();
            assert!(tiles.iter().filter(|t| !t.store().is_empty()).count() >= 4);
            let (streamed, in_memory) = both_ways(MergePolicy::Sum, &tiles, None);
            assert!(streamed == whole.to_bytes() && in_memory == streamed, "{s}");
            assert_eq!(merged(MergePolicy::Sum, tiles).to_bytes(), whole.to_bytes());
            let xy: Vec<OccupancyMap> = (0..16)
                .rev()
                .map(|i| map(s, Some(Tile::new(i, 16, TileSplit::Xy).unwrap()), &[0, 1, 2]))
                .collect();
            let (streamed, in_memory) = both_ways(MergePolicy::Max, &xy, None);
            assert!(streamed == whole.to_bytes() && in_memory == streamed, "{s}");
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

    #[test]
    fn streaming_writes_the_in_memory_merges_bytes_on_every_structure() {
        // Three overlapping maps of different structures: shared cells under every policy.
        let maps = [
            map(Structure::Hash, None, &[0]),
            map(Structure::Octree, None, &[1, 2]),
            map(Structure::KdTree, None, &[3]),
        ];
        let (a, b) = (maps[0].cells_sorted(), maps[1].cells_sorted());
        assert!(a.iter().filter(|c| b.binary_search_by_key(&c.0, |d| d.0).is_ok()).count() > 50);
        for policy in [MergePolicy::Sum, MergePolicy::Max, MergePolicy::Newer] {
            let (streamed, in_memory) = both_ways(policy, &maps, None);
            assert!(streamed == in_memory, "{policy:?}");
            assert_eq!(streamed[12], Structure::Hash.code());
        }
        for s in Structure::ALL {
            let (streamed, in_memory) = both_ways(MergePolicy::Sum, &maps, Some(s));
            assert!(streamed == in_memory && streamed[12] == s.code(), "{s}");
        }
        // The first input's R-tree anchor is the output's (byte 13).
        let mut p = MapParams::new(Structure::RTree, Grid::cubic(0.2).unwrap());
        p.rtree_anchor = crate::RTreeAnchor::Point;
        let mut point = OccupancyMap::new(p).unwrap();
        point
            .insert_scan(&Point3::new(0.1, -0.05, 0.3), &scan(4), &InsertOptions::default())
            .unwrap();
        let maps = [point, map(Structure::Hash, None, &[0])];
        let (streamed, in_memory) = both_ways(MergePolicy::Sum, &maps, None);
        assert!(streamed == in_memory && streamed[13] == 1);
    }

    /// One map per KITTI frame (`None` without the real data), each frame inserted at the
    /// origin so that the maps share most cells, at `res` m.
    fn kitti_maps(res: f64) -> Option<Vec<OccupancyMap>> {
        let mut maps = Vec::new();
        for i in 0..3 {
            let p = rmap_testdata::data(&format!("lidar/kitti_velodyne_{i:06}.bin"))?;
            let b = std::fs::read(p).unwrap();
            let f = |c: &[u8]| f32::from_le_bytes(c.try_into().unwrap()) as f64;
            let pts: Vec<Point3> = b
                .chunks_exact(16)
                .map(|c| Point3::new(f(&c[..4]), f(&c[4..8]), f(&c[8..12])))
                .collect();
            let s = [Structure::Hash, Structure::Octree, Structure::Hash][i];
            let mut m = OccupancyMap::new(MapParams::new(s, Grid::cubic(res).unwrap())).unwrap();
            m.insert_scan(&Point3::origin(), &pts, &InsertOptions::default()).unwrap();
            maps.push(m);
        }
        Some(maps)
    }

    #[test]
    fn streaming_and_in_memory_merges_agree_on_kitti_frames() {
        let Some(maps) = kitti_maps(0.8) else { return };
        let n = maps[0].store().len();
        assert!(n > 10_000, "{n} cells");
        let mut files = Vec::new();
        for policy in [MergePolicy::Sum, MergePolicy::Max, MergePolicy::Newer] {
            let (streamed, in_memory) = both_ways(policy, &maps, None);
            assert!(streamed == in_memory, "{policy:?}");
            files.push(streamed);
        }
        // The policies differ on these maps: the test compares merges that combine cells.
        assert!(files[0] != files[1] && files[1] != files[2] && files[0] != files[2]);
    }

    #[test]
    fn a_bad_input_mid_stream_is_an_error_with_its_offset_and_nothing_is_written() {
        let dir = tempfile::tempdir().unwrap();
        let good = dir.path().join("good.rmap");
        map(Structure::Hash, None, &[0]).save(&good).unwrap();
        let bytes = std::fs::read(&good).unwrap();
        let out = dir.path().join("out.rmap");
        let run = |bad: &[u8]| {
            let p = dir.path().join("bad.rmap");
            std::fs::write(&p, bad).unwrap();
            let paths = [good.clone(), p];
            let e = match StreamingMerge::open(MergePolicy::Sum, &paths) {
                Ok(m) => m.unwrap().write(None, &out).unwrap_err(),
                Err(e) => e,
            };
            // Only the inputs: no output, no temporary.
            let names = std::fs::read_dir(dir.path()).unwrap().count();
            assert_eq!(names, 2, "{e}");
            // The whole-file parse reports the same.
            let whole = OccupancyMap::from_bytes(bad, &paths[1]).unwrap_err();
            assert_eq!(e.to_string(), whole.to_string());
            e.to_string()
        };
        // Cut in the middle, and a byte changed: the checksum tells, at its offset.
        let cut = bytes.len() / 2;
        let e = run(&bytes[..cut]);
        assert!(e.contains("bad.rmap: byte") && e.contains("truncated or corrupt"), "{e}");
        let mut flipped = bytes.clone();
        flipped[cut] ^= 4;
        assert!(run(&flipped).contains("checksum mismatch"));
        // A lying block with a right checksum: the block's own error and offset, in every
        // form the input has.
        let lying = crate::file::testing::lying_values(&bytes);
        assert!(!lying.is_empty());
        for (bad, at, says) in &lying {
            let e = run(bad);
            assert!(e.contains(&format!("byte {at}:")) && e.contains(says), "{e}");
        }
        std::fs::write(dir.path().join("bad.rmap"), &lying[0].0).unwrap();
        // To a device, written as it goes, the inputs are checked in a first pass.
        let device = dir.path().join("null.rmap");
        std::os::unix::fs::symlink("/dev/null", &device).unwrap();
        let bad = dir.path().join("bad.rmap");
        let paths = [good.clone(), bad.clone()];
        let merge = StreamingMerge::open(MergePolicy::Sum, &paths).unwrap().unwrap();
        let e = merge.write(None, &device).unwrap_err().to_string();
        assert!(e.contains("bad.rmap: byte") && e.contains("not finite"), "{e}");
        std::fs::copy(&good, &bad).unwrap();
        let merge = StreamingMerge::open(MergePolicy::Sum, &paths).unwrap().unwrap();
        merge.write(None, &device).unwrap();
        std::fs::remove_file(&device).unwrap();
        // Tiles checked from the headers: overlap, another split.
        let t =
            |i, n| map(Structure::Hash, Some(Tile::new(i, n, TileSplit::Octants).unwrap()), &[0]);
        let paths: Vec<PathBuf> =
            ["t3.rmap", "t3b.rmap", "x.rmap"].iter().map(|n| dir.path().join(n)).collect();
        t(3, 8).save(&paths[0]).unwrap();
        t(3, 8).save(&paths[1]).unwrap();
        t(3, 64).save(&paths[2]).unwrap();
        let e = StreamingMerge::open(MergePolicy::Sum, &paths[..2]).unwrap_err().to_string();
        assert!(e.contains("t3b.rmap") && e.contains("overlaps"), "{e}");
        let e = StreamingMerge::open(MergePolicy::Sum, &[paths[0].clone(), paths[2].clone()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("splits differ"), "{e}");
    }
}
