//! The map file (`.rmap`): a versioned little-endian binary with the structure, the
//! parameters, the cells and a CRC-32 checksum, written atomically.
//!
//! ```text
//! offset  size  field
//!      0     8  magic "RMAPOCC\0"
//!      8     4  version (u32) = 2, or 3 for a tile's map
//!     12     1  structure code (1 octree, 2 hash, 3 kdtree, 4 rtree)
//!     13     1  R-tree anchor (0 grid, 1 point)
//!     14     1  free-space model (0 full, 1 dynamic: `rmap insert --free-space`)
//!     15     1  tile split (0 whole map; version 3: the prefix depth 1–18, bit 7 set for
//!               the xy split: `rmap insert --tile`)
//!     16    24  cell size x, y, z (f64)
//!     40    40  p_hit, p_miss, clamp_min, clamp_max, occupied_threshold (f64)
//!     80     8  scans integrated (u64)
//!     88     8  points integrated (u64)
//!     96    24  world offset x, y, z (f64): a cell's world position is its grid position
//!               plus this (`rmap insert --offset`)
//!    120     8  cell count n (u64)
//!    128  16·n  cells sorted by key (z, y, x): x, y, z (i32), log-odds (f32)
//! 128+16n    4  CRC-32 (IEEE) of all preceding bytes
//! ```
//!
//! Version 3 is a tile's map: version 2's layout with the tile index (u64) at 120, so the
//! cell count at 128 and the cells at 136 (one reserved byte cannot hold the index). Maps of
//! the whole key space are still written as version 2, byte for byte as before. Version 1
//! files (no offset: the cell count at 96, the cells at 104) still load, with offset 0. The byte layout ([`OccupancyMap::to_bytes`], [`OccupancyMap::from_bytes`]) is
//! kept apart from the file I/O ([`OccupancyMap::save`], [`OccupancyMap::load`]).

use std::io::Write;
use std::path::Path;

use rmap_geom::{CellKey, Grid, Vector3};

use crate::map::OccupancyMap;
use crate::model::SensorModel;
use crate::structure::{FreeSpace, MapParams, RTreeAnchor, Structure};
use crate::tile::Tile;
use crate::{Error, Result};

const MAGIC: &[u8; 8] = b"RMAPOCC\0";
const VERSION: u32 = 2;
/// The version of a tile's map: version 2 with the tile index before the cell count.
const VERSION_TILE: u32 = 3;
/// Header bytes of version 2 (the one written), of version 3 (a tile's) and of version 1
/// (read only).
const HEADER: usize = 128;
const HEADER_TILE: usize = 136;
const HEADER_V1: usize = 104;
const CELL: usize = 16;

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Io { path: path.to_path_buf(), source }
}

impl OccupancyMap {
    /// The map file's bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let cells = self.cells_sorted();
        let p = self.params();
        let mut b = Vec::with_capacity(HEADER_TILE + CELL * cells.len() + 4);
        b.extend_from_slice(MAGIC);
        let version = if self.tile().is_some() { VERSION_TILE } else { VERSION };
        b.extend_from_slice(&version.to_le_bytes());
        b.push(p.structure.code());
        b.push(match p.rtree_anchor {
            RTreeAnchor::Grid => 0,
            RTreeAnchor::Point => 1,
        });
        b.push(match p.free_space {
            FreeSpace::Full => 0,
            FreeSpace::Dynamic => 1,
        });
        b.push(self.tile().map_or(0, |t| t.split_code()));
        for s in p.grid.cell_size() {
            b.extend_from_slice(&s.to_le_bytes());
        }
        let m = &p.model;
        for v in [m.p_hit, m.p_miss, m.clamp_min, m.clamp_max, m.occupied_threshold] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b.extend_from_slice(&self.scans().to_le_bytes());
        b.extend_from_slice(&self.points().to_le_bytes());
        for o in self.offset().iter() {
            b.extend_from_slice(&o.to_le_bytes());
        }
        if let Some(t) = self.tile() {
            b.extend_from_slice(&t.index().to_le_bytes());
        }
        b.extend_from_slice(&(cells.len() as u64).to_le_bytes());
        for (k, v) in &cells {
            for c in k.to_array() {
                b.extend_from_slice(&c.to_le_bytes());
            }
            b.extend_from_slice(&v.to_le_bytes());
        }
        let crc = crc32fast::hash(&b);
        b.extend_from_slice(&crc.to_le_bytes());
        b
    }

    /// Write the map to `path` atomically through [`rmap_io::AtomicFile`]: a temporary
    /// file beside it renamed into place (a link followed, a device written through).
    pub fn save(&self, path: &Path) -> Result<()> {
        let to_err = |e: rmap_io::Error| {
            let source = match e {
                rmap_io::Error::Io { err, .. } => err,
                other => std::io::Error::other(other.to_string()),
            };
            Error::Io { path: path.to_path_buf(), source }
        };
        let mut out = rmap_io::AtomicFile::create(path).map_err(to_err)?;
        out.write_all(&self.to_bytes()).map_err(|e| to_err(rmap_io::Error::io(out.name(), e)))?;
        out.commit().map_err(to_err)
    }

    /// Read a map file.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(io_err(path))?;
        Self::from_bytes(&bytes, path)
    }

    /// Parse a map file's bytes (`path` names it in errors).
    pub fn from_bytes(b: &[u8], path: &Path) -> Result<Self> {
        let (mut map, cells) = Self::from_bytes_unstored(b, path)?;
        map.store_mut().set_cells(&cells);
        Ok(map)
    }

    /// [`OccupancyMap::from_bytes`] without building the store: the map with its header
    /// and no cells, and the file's cells (checked, sorted by key `(z, y, x)`) beside it —
    /// for a caller that wants the cells in order, not a structure (`rmap merge`).
    pub fn from_bytes_unstored(b: &[u8], path: &Path) -> Result<(Self, Vec<(CellKey, f32)>)> {
        let bad = |offset: usize, reason: String| Error::BadMapFile {
            path: path.to_path_buf(),
            offset: offset as u64,
            reason,
        };
        if b.len() < MAGIC.len() || &b[..MAGIC.len()] != MAGIC {
            return Err(bad(0, "not an rmap map file (bad magic)".into()));
        }
        if b.len() < MAGIC.len() + 4 {
            return Err(bad(b.len(), format!("truncated: {} bytes, no version", b.len())));
        }
        let u32_at = |o: usize| u32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]]);
        let u64_at = |o: usize| {
            let mut a = [0u8; 8];
            a.copy_from_slice(&b[o..o + 8]);
            u64::from_le_bytes(a)
        };
        let f64_at = |o: usize| f64::from_bits(u64_at(o));
        let version = u32_at(8);
        let (header, count_at) = match version {
            1 => (HEADER_V1, 96),
            VERSION => (HEADER, 120),
            VERSION_TILE => (HEADER_TILE, 128),
            _ => {
                return Err(bad(
                    8,
                    format!("unsupported version {version} (this build reads 1 to {VERSION_TILE})"),
                ));
            }
        };
        if b.len() < header + 4 {
            return Err(bad(
                b.len(),
                format!("truncated: {} bytes, the header needs {}", b.len(), header + 4),
            ));
        }
        let n = u64_at(count_at);
        let want = (n as u128) * CELL as u128 + header as u128 + 4;
        if want != b.len() as u128 {
            return Err(bad(
                count_at,
                format!(
                    "{n} cells need {want} bytes but the file has {} (truncated or corrupt)",
                    b.len()
                ),
            ));
        }
        let body = b.len() - 4;
        let stored = u32_at(body);
        let crc = crc32fast::hash(&b[..body]);
        if crc != stored {
            return Err(bad(
                body,
                format!(
                    "checksum mismatch (stored {stored:08x}, computed {crc:08x}): corrupt file"
                ),
            ));
        }
        let structure = Structure::from_code(b[12])
            .ok_or_else(|| bad(12, format!("unknown structure code {}", b[12])))?;
        let rtree_anchor = match b[13] {
            0 => RTreeAnchor::Grid,
            1 => RTreeAnchor::Point,
            c => return Err(bad(13, format!("unknown R-tree anchor code {c}"))),
        };
        // Byte 14 was reserved (written 0) before it named the free-space model.
        let free_space = match b[14] {
            0 => FreeSpace::Full,
            1 => FreeSpace::Dynamic,
            c => return Err(bad(14, format!("unknown free-space model code {c}"))),
        };
        let grid = Grid::cuboid([f64_at(16), f64_at(24), f64_at(32)])
            .map_err(|e| bad(16, e.to_string()))?;
        let model = SensorModel {
            p_hit: f64_at(40),
            p_miss: f64_at(48),
            clamp_min: f64_at(56),
            clamp_max: f64_at(64),
            occupied_threshold: f64_at(72),
        };
        model.validate().map_err(|e| bad(40, e.to_string()))?;
        let (scans, points) = (u64_at(80), u64_at(88));
        let offset = if version == 1 {
            Vector3::zeros()
        } else {
            let o = Vector3::new(f64_at(96), f64_at(104), f64_at(112));
            if !o.iter().all(|c| c.is_finite()) {
                return Err(bad(96, format!("offset {:?} is not finite", [o.x, o.y, o.z])));
            }
            o
        };
        // Byte 15 was reserved (written 0) before it named a tile's split (version 3).
        let tile = match (version, b[15]) {
            (VERSION_TILE, code) => Some(
                Tile::from_code(code, u64_at(120)).map_err(|e| bad(15, format!("tile: {e}")))?,
            ),
            (_, 0) => None,
            (_, c) => {
                return Err(bad(
                    15,
                    format!("reserved byte is {c}, not 0 (a tile needs version 3)"),
                ));
            }
        };
        let params =
            MapParams { model, rtree_anchor, free_space, ..MapParams::new(structure, grid) };
        let mut cells = Vec::with_capacity(n as usize);
        let mut prev: Option<CellKey> = None;
        for (i, c) in b[header..body].chunks_exact(CELL).enumerate() {
            let off = header + i * CELL;
            let k = CellKey::new(
                i32::from_le_bytes([c[0], c[1], c[2], c[3]]),
                i32::from_le_bytes([c[4], c[5], c[6], c[7]]),
                i32::from_le_bytes([c[8], c[9], c[10], c[11]]),
            );
            let v = f32::from_le_bytes([c[12], c[13], c[14], c[15]]);
            if !k.is_valid() {
                return Err(bad(
                    off,
                    format!("cell {i}: key {:?} outside the key range", k.to_array()),
                ));
            }
            if !v.is_finite() {
                return Err(bad(off + 12, format!("cell {i}: log-odds {v} is not finite")));
            }
            if let Some(t) = tile
                && !t.contains(k)
            {
                return Err(bad(
                    off,
                    format!("cell {i}: key {:?} lies outside the map's tile {t}", k.to_array()),
                ));
            }
            if prev.is_some_and(|p| p >= k) {
                return Err(bad(off, format!("cell {i}: keys not strictly increasing")));
            }
            prev = Some(k);
            cells.push((k, v));
        }
        let store = structure.create(&params)?;
        let mut map = OccupancyMap::from_parts(params, store, scans, points, offset);
        map.set_loaded_tile(tile);
        Ok((map, cells))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scan::InsertOptions;
    use rmap_geom::Point3;

    fn sample(s: Structure) -> OccupancyMap {
        let mut m =
            OccupancyMap::new(MapParams::new(s, Grid::cuboid([0.1, 0.2, 0.3]).unwrap())).unwrap();
        let pts: Vec<Point3> = (0..200)
            .map(|i| Point3::new(3.0 + (i % 7) as f64 * 0.13, -2.0 + i as f64 * 0.021, 0.4))
            .collect();
        m.insert_scan(&Point3::new(0.0, 0.0, 1.0), &pts, &InsertOptions::default()).unwrap();
        m.insert_scan(&Point3::new(-1.0, 0.5, 0.0), &pts, &InsertOptions::default()).unwrap();
        m
    }

    #[test]
    fn round_trip_every_structure() {
        let dir = tempfile::tempdir().unwrap();
        let all = Structure::ALL;
        for s in all {
            let m = sample(s);
            let p = dir.path().join(format!("{s}.rmap"));
            m.save(&p).unwrap();
            let back = OccupancyMap::load(&p).unwrap();
            assert_eq!(back.params(), m.params());
            assert_eq!(back.cells_sorted(), m.cells_sorted());
            assert_eq!((back.scans(), back.points()), (2, 400));
            assert_eq!(back.to_bytes(), std::fs::read(&p).unwrap());
        }
        // Only the map files: no temporaries left.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), all.len());
    }

    #[test]
    fn structures_write_identical_cells() {
        let bytes: Vec<Vec<u8>> = Structure::ALL
            .iter()
            .map(|&s| {
                let b = sample(s).to_bytes();
                b[HEADER..b.len() - 4].to_vec()
            })
            .collect();
        assert!(bytes.windows(2).all(|w| w[0] == w[1]));
    }

    #[test]
    fn truncated_and_corrupt_files_are_errors_with_offsets() {
        let p = Path::new("m.rmap");
        let b = sample(Structure::Hash).to_bytes();
        for cut in [0, 5, 50, HEADER + 3, b.len() - 1] {
            let e = OccupancyMap::from_bytes(&b[..cut], p).unwrap_err();
            assert!(matches!(e, Error::BadMapFile { .. }), "cut {cut}: {e}");
        }
        let mut flipped = b.clone();
        flipped[HEADER + 20] ^= 0x10;
        let e = OccupancyMap::from_bytes(&flipped, p).unwrap_err().to_string();
        assert!(e.contains("checksum mismatch") && e.contains("m.rmap"), "{e}");
        let mut v4 = b.clone();
        v4[8] = 4;
        let e = OccupancyMap::from_bytes(&v4, p).unwrap_err().to_string();
        assert!(e.contains("byte 8") && e.contains("version 4"), "{e}");
        let e = OccupancyMap::from_bytes(b"PLY\n not a map", p).unwrap_err().to_string();
        assert!(e.contains("bad magic"), "{e}");
    }

    /// A version-1 file: the version-2 bytes without the offset, checksummed again.
    fn as_v1(v2: &[u8]) -> Vec<u8> {
        let mut b = v2[..96].to_vec();
        b[8..12].copy_from_slice(&1u32.to_le_bytes());
        b.extend_from_slice(&v2[120..v2.len() - 4]);
        let crc = crc32fast::hash(&b);
        b.extend_from_slice(&crc.to_le_bytes());
        b
    }

    #[test]
    fn version_1_files_load_with_offset_zero() {
        let m = sample(Structure::Octree);
        let v1 = as_v1(&m.to_bytes());
        assert_eq!(v1.len(), HEADER_V1 + CELL * m.cells_sorted().len() + 4);
        let back = OccupancyMap::from_bytes(&v1, Path::new("old.rmap")).unwrap();
        assert_eq!(back.offset(), Vector3::zeros());
        assert_eq!(back.cells_sorted(), m.cells_sorted());
        assert_eq!((back.scans(), back.points()), (2, 400));
        // Saved again it is a version-2 file with the same cells.
        assert_eq!(back.to_bytes(), m.to_bytes());
        let e = OccupancyMap::from_bytes(&v1[..HEADER_V1], Path::new("old.rmap")).unwrap_err();
        assert!(e.to_string().contains("truncated"), "{e}");
    }

    #[test]
    fn the_offset_is_stored_and_applied() {
        let offset = Vector3::new(512_300.0, 5_403_100.0, 200.0);
        let grid = Grid::cubic(0.1).unwrap();
        let mut m = OccupancyMap::new(MapParams::new(Structure::Hash, grid)).unwrap();
        m.set_offset(offset).unwrap();
        let far: Vec<Point3> = (0..50)
            .map(|i| Point3::new(512_345.05 + i as f64 * 0.1, 5_403_178.25, 231.5))
            .collect();
        let origin = Point3::new(512_340.0, 5_403_170.0, 232.0);
        // Without the offset these coordinates are outside the 21-bit key range.
        assert!(grid.key(&far[0]).is_err());
        m.insert_scan(&origin, &far, &InsertOptions::default()).unwrap();
        let back = OccupancyMap::from_bytes(&m.to_bytes(), Path::new("o.rmap")).unwrap();
        assert_eq!(back.offset(), offset);
        assert_eq!(back.cells_sorted(), m.cells_sorted());
        let (state, _) = back.state_at(&far[7]).unwrap();
        assert_eq!(state, crate::CellState::Occupied);
        // Centres come back in world coordinates, short: the cell of 512345.75 spans
        // [512345.7, 512345.8) in the world.
        let c = back.world_center(back.key(&Point3::new(512_345.75, 5_403_178.25, 231.5)).unwrap());
        assert_eq!(c.x.to_string(), "512345.75");
        assert_eq!(c.y.to_string(), "5403178.25");
        assert_eq!(c.z.to_string(), "231.55");
        // A map that holds cells keeps its offset.
        assert!(m.set_offset(Vector3::zeros()).is_err());
        assert!(m.set_offset(offset).is_ok());
        let mut bad = m.to_bytes();
        bad[96..104].copy_from_slice(&f64::NAN.to_le_bytes());
        let n = bad.len() - 4;
        let crc = crc32fast::hash(&bad[..n]);
        bad[n..].copy_from_slice(&crc.to_le_bytes());
        let e = OccupancyMap::from_bytes(&bad, Path::new("o.rmap")).unwrap_err().to_string();
        assert!(e.contains("byte 96") && e.contains("offset"), "{e}");
    }

    /// Re-checksum `b` after an edit.
    fn reseal(b: &mut [u8]) {
        let n = b.len() - 4;
        let crc = crc32fast::hash(&b[..n]);
        b[n..].copy_from_slice(&crc.to_le_bytes());
    }

    #[test]
    fn a_tile_is_stored_in_version_3_and_checked() {
        let whole = sample(Structure::Hash);
        // The sample's cells lie in tile 7 of 8 (x, y, z ≥ 0) and tile 5 (x, z ≥ 0, y < 0).
        let tile = crate::Tile::new(7, 8, crate::TileSplit::Octants).unwrap();
        let grid = Grid::cuboid([0.1, 0.2, 0.3]).unwrap();
        let mut m = OccupancyMap::new(MapParams::new(Structure::Hash, grid)).unwrap();
        m.set_tile(Some(tile)).unwrap();
        let pts: Vec<Point3> = (0..200)
            .map(|i| Point3::new(3.0 + (i % 7) as f64 * 0.13, -2.0 + i as f64 * 0.021, 0.4))
            .collect();
        m.insert_scan(&Point3::new(0.0, 0.0, 1.0), &pts, &InsertOptions::default()).unwrap();
        m.insert_scan(&Point3::new(-1.0, 0.5, 0.0), &pts, &InsertOptions::default()).unwrap();
        let want: Vec<_> =
            whole.cells_sorted().into_iter().filter(|c| tile.contains(c.0)).collect();
        assert!(!want.is_empty() && want.len() < whole.cells_sorted().len());
        assert_eq!(m.cells_sorted(), want);
        let b = m.to_bytes();
        assert_eq!(u32::from_le_bytes(b[8..12].try_into().unwrap()), 3);
        assert_eq!((b[15], b.len()), (1, HEADER_TILE + CELL * want.len() + 4));
        let back = OccupancyMap::from_bytes(&b, Path::new("t.rmap")).unwrap();
        assert_eq!(back.tile(), Some(tile));
        assert_eq!(back.to_bytes(), b);
        // A cell outside the recorded tile, a bad split code, a stray byte 15 in version 2.
        let mut other = b.clone();
        other[120] = 6;
        reseal(&mut other);
        let e = OccupancyMap::from_bytes(&other, Path::new("t.rmap")).unwrap_err().to_string();
        assert!(e.contains("outside the map's tile 6/8") && e.contains("byte 136"), "{e}");
        let mut code = b.clone();
        code[15] = 40;
        reseal(&mut code);
        let e = OccupancyMap::from_bytes(&code, Path::new("t.rmap")).unwrap_err().to_string();
        assert!(e.contains("byte 15"), "{e}");
        let mut v2 = whole.to_bytes();
        assert_eq!(v2[15], 0);
        v2[15] = 1;
        reseal(&mut v2);
        let e = OccupancyMap::from_bytes(&v2, Path::new("w.rmap")).unwrap_err().to_string();
        assert!(e.contains("byte 15"), "{e}");
    }

    #[test]
    fn centres_print_as_short_decimals_that_key_back() {
        for (res, key, want) in [
            (0.1, -511, "-51.05"),
            (0.1, 3, "0.35"),
            (0.05, -1021, "-51.025"),
            (0.3, 7, "2.25"),
            (2.0, -3, "-5"),
        ] {
            let grid = Grid::cubic(res).unwrap();
            let m = OccupancyMap::new(MapParams::new(Structure::Hash, grid)).unwrap();
            let k = CellKey::new(key, key, key);
            let c = m.world_center(k);
            assert_eq!(c.x.to_string(), want, "res {res} key {key} (exact {})", grid.center(k).x);
            assert_eq!(m.key(&c).unwrap(), k);
        }
        // A resolution whose centres have no short decimal keeps the f64 centre's digits.
        let grid = Grid::cubic(1.0 / 3.0).unwrap();
        let m = OccupancyMap::new(MapParams::new(Structure::Hash, grid)).unwrap();
        let k = CellKey::new(5, 0, -2);
        assert_eq!(m.key(&m.world_center(k)).unwrap(), k);
        assert!((m.world_center(k).x - grid.center(k).x).abs() < 1e-14);
    }
}
