//! The map file (`.rmap`): a versioned little-endian binary with the structure, the
//! parameters, the cells and a CRC-32 checksum, written atomically.
//!
//! ```text
//! offset  size  field
//!      0     8  magic "RMAPOCC\0"
//!      8     4  version (u32) = 4
//!     12     1  structure code (1 octree, 2 hash, 3 kdtree, 4 rtree)
//!     13     1  R-tree anchor (0 grid, 1 point)
//!     14     1  free-space model (0 full, 1 dynamic: `rmap insert --free-space`)
//!     15     1  tile split (0 whole map; else the prefix depth 1–18, bit 7 set for the xy
//!               split: `rmap insert --tile`)
//!     16    24  cell size x, y, z (f64)
//!     40    40  p_hit, p_miss, clamp_min, clamp_max, occupied_threshold (f64)
//!     80     8  scans integrated (u64)
//!     88     8  points integrated (u64)
//!     96    24  world offset x, y, z (f64): a cell's world position is its grid position
//!               plus this (`rmap insert --offset`)
//!    120     8  tile index (u64; 0 for a whole map)
//!    128     …  blocks of 8³ cells in increasing code order, each:
//!                 code word (u64): bits 0–53 the block's code (its cells' Morton codes
//!                   shifted right by 9), bits 54–61 zero, bits 62–63 the values' form
//!                 known (8 × u64): bit i of word w = the cell of local Morton index 64w + i
//!                 the known cells' log-odds in that form ([`values`]: each as f32, one
//!                   f32 for all, or a palette and an index per cell)
//!    end−20  8  block count m (u64)
//!    end−12  8  cell count n (u64)
//!    end−4   4  CRC-32 (IEEE) of all preceding bytes
//! ```
//!
//! The blocks are the hash table's own blocks and the octree's bricks, so writing streams
//! them (the checksum computed on the way) and loading hands them over whole; the counts
//! come last because they are known only once the blocks are written. The order and the
//! forms depend only on the cells: every structure writes the same bytes for the same cells.
//!
//! A tile's map holds only cells of its tile, and loading checks that every block lies in it.
//!
//! Older versions still load. Version 3 is version 4 with every block's values each as f32
//! (its code word is the code). Version 2: the cell count at 120, then the cells sorted by key
//! (z, y, x) as x, y, z (i32) and log-odds (f32), 16 bytes each, from 128; byte 15 reserved, 0.
//! Version 1: no offset, the count at 96, the cells at 104, offset 0. The byte layout
//! ([`OccupancyMap::write_to`], [`OccupancyMap::from_bytes`]) is kept apart from the file
//! I/O ([`OccupancyMap::save`], [`OccupancyMap::load`]).

mod values;

use std::fs::File;
use std::io::{BufRead, BufReader, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use rmap_geom::{CellKey, Grid, Vector3};

use crate::map::OccupancyMap;
use crate::model::SensorModel;
use crate::scan::{BLOCK_CELLS, BlockMask};
use crate::store::{BlockRuns, CellBlock, OccupancyStore, block_cells};
use crate::structure::{FreeSpace, MapParams, RTreeAnchor, Structure};
use crate::tile::Tile;
use crate::{Error, Result};
use values::{BadValue, Kind};

const MAGIC: &[u8; 8] = b"RMAPOCC\0";
const VERSION: u32 = 4;
/// The first version whose cells are blocks (and that has a tile).
const BLOCKS_SINCE: u32 = 3;
/// Header bytes of versions 4 to 2, and of version 1 (read only).
const HEADER: usize = 128;
const HEADER_V1: usize = 104;
/// A version-1/2 cell.
const CELL: usize = 16;
/// A block without its values: code word and mask.
const BLOCK_HEAD: usize = 8 + BLOCK_CELLS / 8;
/// The trailer of versions 3 and 4: block count, cell count, CRC-32.
const TRAILER: usize = 20;
/// Block codes hold 3 × 21 − 9 bits.
const CODE_LIMIT: u64 = 1 << 54;

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Io { path: path.to_path_buf(), source }
}

/// The version a map file's header names, from the file's first bytes `head`: `Some` when
/// they start with the map files' magic (`RMAPOCC\0`) and a version, `None` when they do not
/// (a point cloud, an OctoMap file, fewer than 12 bytes). More than 12 are not looked at, and
/// the rest of the file is not checked ([`OccupancyMap::from_bytes`] does that). It takes
/// bytes, not a path, so that a caller reads a pipe once: bytes read from a pipe to look at
/// are gone for the reader after it.
pub fn map_header_version(head: &[u8]) -> Option<u32> {
    let version = head.strip_prefix(MAGIC.as_slice())?.get(..4)?;
    Some(u32::from_le_bytes(version.try_into().ok()?))
}

/// An [`rmap_io::AtomicFile`] error as this crate's, naming `path` (the file the user asked
/// for, not the temporary one) and keeping the I/O source.
pub(crate) fn atomic_err(path: &Path) -> impl Fn(rmap_io::Error) -> Error + Copy + '_ {
    move |e| {
        let source = match e {
            rmap_io::Error::Io { err, .. } => err,
            other => std::io::Error::other(other.to_string()),
        };
        Error::Io { path: path.to_path_buf(), source }
    }
}

/// A writer that computes the CRC-32 of what passes through it, in chunks.
struct CrcWriter<W: Write> {
    out: W,
    buf: Vec<u8>,
    crc: crc32fast::Hasher,
}

impl<W: Write> CrcWriter<W> {
    const CHUNK: usize = 1 << 18;

    fn new(out: W) -> Self {
        CrcWriter { out, buf: Vec::with_capacity(Self::CHUNK), crc: crc32fast::Hasher::new() }
    }

    #[inline]
    fn put(&mut self, b: &[u8]) -> std::io::Result<()> {
        if self.buf.len() + b.len() > Self::CHUNK {
            self.drain()?;
        }
        self.buf.extend_from_slice(b);
        Ok(())
    }

    /// One block's bytes (see [`encode_block`]).
    #[inline]
    fn put_block(&mut self, code: u64, known: &BlockMask, values: &[f32]) -> std::io::Result<()> {
        if self.buf.len() + BLOCK_MAX > Self::CHUNK {
            self.drain()?;
        }
        encode_block(&mut self.buf, code, known, values);
        Ok(())
    }

    /// Bytes whose checksum `crc` is already computed (in parallel, by [`encode_run`]).
    fn put_checked(&mut self, bytes: &[u8], crc: &crc32fast::Hasher) -> std::io::Result<()> {
        self.drain()?;
        self.crc.combine(crc);
        self.out.write_all(bytes)
    }

    fn drain(&mut self) -> std::io::Result<()> {
        self.crc.update(&self.buf);
        self.out.write_all(&self.buf)?;
        self.buf.clear();
        Ok(())
    }

    /// Write what is buffered and the checksum of everything.
    fn finish(mut self) -> std::io::Result<()> {
        self.drain()?;
        let crc = self.crc.finalize();
        self.out.write_all(&crc.to_le_bytes())?;
        self.out.flush()
    }
}

/// The most bytes a block takes (its values each as f32: the largest form).
const BLOCK_MAX: usize = BLOCK_HEAD + 4 * BLOCK_CELLS;

/// Append one block's bytes to `out`: code word, mask, then the values (at most
/// [`BLOCK_CELLS`]) in the smallest form ([`values::encode`]), which the code word names.
#[inline]
fn encode_block(out: &mut Vec<u8>, code: u64, known: &BlockMask, values: &[f32]) {
    let mut head = [0u8; BLOCK_HEAD];
    for (i, word) in known.words().iter().enumerate() {
        head[8 + 8 * i..16 + 8 * i].copy_from_slice(&word.to_le_bytes());
    }
    let at = out.len();
    out.extend_from_slice(&head);
    let kind = values::encode(out, &values[..values.len().min(BLOCK_CELLS)]);
    let word = code | kind.bits() << values::KIND_SHIFT;
    out[at..at + 8].copy_from_slice(&word.to_le_bytes());
}

/// One run of blocks encoded: its bytes, their checksum, its block and cell counts.
struct EncodedRun {
    bytes: Vec<u8>,
    crc: crc32fast::Hasher,
    blocks: u64,
    cells: u64,
}

fn encode_run(runs: &dyn BlockRuns, run: usize) -> EncodedRun {
    let mut bytes = Vec::new();
    let (mut blocks, mut cells) = (0u64, 0u64);
    runs.visit(run, &mut |code, known, values| {
        encode_block(&mut bytes, code, known, values);
        blocks += 1;
        cells += values.len().min(BLOCK_CELLS) as u64;
    });
    let mut crc = crc32fast::Hasher::new();
    crc.update(&bytes);
    EncodedRun { bytes, crc, blocks, cells }
}

/// Write `runs` to `w`, encoding the next window of runs in parallel while this thread
/// writes the last.
fn write_runs<W: Write>(w: &mut MapFileWriter<W>, runs: &dyn BlockRuns) -> std::io::Result<()> {
    // Two runs per thread at once: memory stays a few megabytes.
    let window = 2 * rayon::current_num_threads();
    let encode = |from: usize| -> Vec<EncodedRun> {
        let to = (from + window).min(runs.len());
        (from..to).into_par_iter().map(|r| encode_run(runs, r)).collect()
    };
    let mut ready = encode(0);
    let mut from = ready.len();
    while !ready.is_empty() {
        let mut next = Vec::new();
        // The writer stays on this thread (it need not be `Send`); the encoding is spawned.
        let written = rayon::in_place_scope(|s| {
            if from < runs.len() {
                s.spawn(|_| next = encode(from));
            }
            ready.iter().try_for_each(|e| w.put_run(e))
        });
        written?;
        from += next.len();
        ready = next;
    }
    Ok(())
}

impl OccupancyMap {
    /// The map file's header (the first [`HEADER`] bytes, version 3).
    fn header(&self) -> Vec<u8> {
        let p = self.params();
        let mut b = Vec::with_capacity(HEADER);
        b.extend_from_slice(MAGIC);
        b.extend_from_slice(&VERSION.to_le_bytes());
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
        b.extend_from_slice(&self.tile().map_or(0, |t| t.index()).to_le_bytes());
        b
    }

    /// Write the map file's bytes to `out`, streaming the store's blocks (a store that
    /// gives its blocks in runs has them encoded in parallel, a window of runs at a time,
    /// while the previous window is written).
    pub fn write_to(&self, out: impl Write) -> std::io::Result<()> {
        let mut w = MapFileWriter::new(self, out)?;
        match self.store().block_runs() {
            Some(runs) => write_runs(&mut w, runs.as_ref())?,
            None => {
                let mut failed: Option<std::io::Error> = None;
                self.store().for_each_block(&mut |code, known, values| {
                    if failed.is_none() {
                        failed = w.put_block(code, known, values).err();
                    }
                });
                if let Some(e) = failed {
                    return Err(e);
                }
            }
        }
        w.finish()
    }

    /// The map file's bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut b = Vec::new();
        // Writing to memory cannot fail.
        let _ = self.write_to(&mut b);
        b
    }

    /// Write the map to `path` atomically through [`rmap_io::AtomicFile`]: a temporary
    /// file beside it renamed into place (a link followed, a device written through).
    pub fn save(&self, path: &Path) -> Result<()> {
        let to_err = atomic_err(path);
        let mut out = rmap_io::AtomicFile::create(path).map_err(to_err)?;
        self.write_to(&mut out).map_err(|e| to_err(rmap_io::Error::io(out.name(), e)))?;
        out.commit().map_err(to_err)
    }

    /// Read a map file.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(io_err(path))?;
        Self::from_bytes(&bytes, path)
    }

    /// Parse a map file's bytes (`path` names it in errors).
    pub fn from_bytes(b: &[u8], path: &Path) -> Result<Self> {
        let (mut map, cells) = Self::parse(b, path, true)?;
        match cells {
            FileCells::Blocks(blocks) => map.store_mut().set_blocks(blocks),
            FileCells::Sorted(cells) => map.store_mut().set_cells(&cells),
            FileCells::Stored => {}
        }
        Ok(map)
    }

    /// [`OccupancyMap::from_bytes`] without building the store: the map with its header
    /// and no cells, and the file's cells (checked, sorted by key `(z, y, x)`) beside it —
    /// for a caller that wants the cells in order, not a structure (`rmap merge`).
    pub fn from_bytes_unstored(b: &[u8], path: &Path) -> Result<(Self, Vec<(CellKey, f32)>)> {
        let (map, cells) = Self::parse(b, path, false)?;
        Ok((
            map,
            match cells {
                FileCells::Blocks(blocks) => block_cells(blocks),
                FileCells::Sorted(cells) => cells,
                FileCells::Stored => Vec::new(),
            },
        ))
    }

    /// The header as a map with an empty store, and the checked cells; or, with `store`, a
    /// hash map's or an octree's blocks in its store already ([`FileCells::Stored`]).
    fn parse(b: &[u8], path: &Path, store: bool) -> Result<(Self, FileCells)> {
        let bad = bad_in(path);
        let version = check_start(b, b.len(), &bad)?;
        let header = if version == 1 { HEADER_V1 } else { HEADER };
        if version < BLOCKS_SINCE {
            let count_at = if version == 1 { 96 } else { 120 };
            let n = u64_at(b, count_at);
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
        }
        let body = b.len() - 4;
        let stored = u32::from_le_bytes(b[body..].try_into().expect("4 bytes"));
        let crc = crc32fast::hash(&b[..body]);
        if crc != stored {
            return Err(checksum_mismatch(stored, crc, version, body, &bad));
        }
        let map = parse_header(b, version, &bad)?;
        // The hash table and the octree take a block file's blocks their own way.
        let threshold = map.params().model.threshold_log();
        let own: Option<Box<dyn OccupancyStore>> = match map.params().structure {
            _ if version < BLOCKS_SINCE || !store => None,
            Structure::Hash => {
                let (heads, values) = parse_blocks_into_one(b, version, map.tile(), &bad)?;
                Some(Box::new(crate::hash::BlockHash::from_file_blocks(&heads, values, threshold)))
            }
            Structure::Octree => {
                let mut tree = crate::octree::Octree::new();
                tree.track_threshold(threshold);
                build_octree(&mut tree, b, version, map.tile(), &bad)?;
                Some(Box::new(tree))
            }
            Structure::KdTree | Structure::RTree => None,
        };
        if let Some(own) = own {
            let mut stored = OccupancyMap::from_parts(
                *map.params(),
                own,
                map.scans(),
                map.points(),
                map.offset(),
            );
            stored.set_loaded_tile(map.tile());
            return Ok((stored, FileCells::Stored));
        }
        let cells = if version >= BLOCKS_SINCE {
            let blocks = parse_blocks(b, version, map.tile(), &bad)?;
            FileCells::Blocks(blocks)
        } else {
            FileCells::Sorted(parse_cells(&b[header..body], header, &bad)?)
        };
        Ok((map, cells))
    }
}

/// Every block lies in the map's tile, if it has one.
fn check_tile(
    tile: Option<Tile>,
    heads: &[FileHead],
    bad: &dyn Fn(usize, String) -> Error,
) -> Result<()> {
    if let Some(t) = tile {
        for (i, h) in heads.iter().enumerate() {
            if !t.contains_block(h.code) {
                return Err(bad(h.at, format!("block {i}: lies outside the map's tile {t}")));
            }
        }
    }
    Ok(())
}

/// The error maker of a map file's checks: `bad(offset, reason)`.
fn bad_in(path: &Path) -> impl Fn(usize, String) -> Error + '_ {
    move |offset, reason| Error::BadMapFile {
        path: path.to_path_buf(),
        offset: offset as u64,
        reason,
    }
}

fn u64_at(b: &[u8], o: usize) -> u64 {
    u64::from_le_bytes(b[o..o + 8].try_into().expect("8 bytes"))
}

/// The magic, the version and the length of a file of `len` bytes whose first bytes are
/// `b` (at least its first 12, or all of a shorter file): the version.
fn check_start(b: &[u8], len: usize, bad: &dyn Fn(usize, String) -> Error) -> Result<u32> {
    if len < MAGIC.len() || &b[..MAGIC.len()] != MAGIC {
        return Err(bad(0, "not an rmap map file (bad magic)".into()));
    }
    if len < MAGIC.len() + 4 {
        return Err(bad(len, format!("truncated: {len} bytes, no version")));
    }
    let version = u32::from_le_bytes(b[8..12].try_into().expect("4 bytes"));
    let (header, tail) = match version {
        1 => (HEADER_V1, 4),
        2 => (HEADER, 4),
        BLOCKS_SINCE..=VERSION => (HEADER, TRAILER),
        _ => {
            return Err(bad(
                8,
                format!("unsupported version {version} (this build reads 1 to {VERSION})"),
            ));
        }
    };
    if len < header + tail {
        return Err(bad(
            len,
            format!("truncated: {len} bytes, the header needs {}", header + tail),
        ));
    }
    Ok(version)
}

fn checksum_mismatch(
    stored: u32,
    computed: u32,
    version: u32,
    body: usize,
    bad: &dyn Fn(usize, String) -> Error,
) -> Error {
    bad(
        body,
        // The block versions' counts come last, so a cut file is told only by its checksum.
        format!(
            "checksum mismatch (stored {stored:08x}, computed {computed:08x}): {} file",
            if version >= BLOCKS_SINCE { "truncated or corrupt" } else { "corrupt" }
        ),
    )
}

/// The header's fields (`b` holds at least the header), checked: the map with an empty
/// store and the file's tile.
fn parse_header(
    b: &[u8],
    version: u32,
    bad: &dyn Fn(usize, String) -> Error,
) -> Result<OccupancyMap> {
    let f64_at = |o: usize| f64::from_bits(u64_at(b, o));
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
    let grid =
        Grid::cuboid([f64_at(16), f64_at(24), f64_at(32)]).map_err(|e| bad(16, e.to_string()))?;
    let model = SensorModel {
        p_hit: f64_at(40),
        p_miss: f64_at(48),
        clamp_min: f64_at(56),
        clamp_max: f64_at(64),
        occupied_threshold: f64_at(72),
    };
    model.validate().map_err(|e| bad(40, e.to_string()))?;
    let (scans, points) = (u64_at(b, 80), u64_at(b, 88));
    let offset = if version == 1 {
        Vector3::zeros()
    } else {
        let o = Vector3::new(f64_at(96), f64_at(104), f64_at(112));
        if !o.iter().all(|c| c.is_finite()) {
            return Err(bad(96, format!("offset {:?} is not finite", [o.x, o.y, o.z])));
        }
        o
    };
    // Byte 15 was reserved (written 0) before version 3 named a tile's split there.
    let tile = match (version, b[15]) {
        (_, 0) if version < BLOCKS_SINCE || u64_at(b, 120) == 0 => None,
        (BLOCKS_SINCE.., code) => {
            Some(Tile::from_code(code, u64_at(b, 120)).map_err(|e| bad(15, format!("tile: {e}")))?)
        }
        (_, c) => {
            return Err(bad(
                15,
                format!("reserved byte is {c}, not 0 (a tile needs version {BLOCKS_SINCE})"),
            ));
        }
    };
    let params = MapParams { model, rtree_anchor, free_space, ..MapParams::new(structure, grid) };
    let store = structure.create(&params)?;
    let mut map = OccupancyMap::from_parts(params, store, scans, points, offset);
    map.set_loaded_tile(tile);
    Ok(map)
}

/// A file's cells as stored: the blocks of versions 3 and 4, or older versions' cells
/// sorted by key.
enum FileCells {
    Blocks(Vec<CellBlock>),
    Sorted(Vec<(CellKey, f32)>),
    /// In the map's store already (a hash map's blocks decoded into its values' buffer, an
    /// octree's built from the file).
    Stored,
}

/// A block's head as read and checked: its code, mask and values' form, where it starts in
/// the file and how many bytes its values take.
#[derive(Clone, Copy, Debug)]
struct FileHead {
    code: u64,
    known: BlockMask,
    kind: Kind,
    at: usize,
    len: usize,
}

impl FileHead {
    /// The offset of its values.
    fn from(&self) -> usize {
        self.at + BLOCK_HEAD
    }

    /// Its values' bytes in the file `b`.
    fn bytes<'b>(&self, b: &'b [u8]) -> &'b [u8] {
        &b[self.from()..self.from() + self.len]
    }
}

/// The blocks (the bytes from [`HEADER`] to the trailer), checked.
///
/// The heads are checked in one pass (each gives the next block's offset), then the values
/// are decoded in parallel. The error is the one a block-by-block check meets first: a bad
/// value in a block before the first bad head, else that head's.
fn parse_blocks(
    b: &[u8],
    version: u32,
    tile: Option<Tile>,
    bad: &dyn Fn(usize, String) -> Error,
) -> Result<Vec<CellBlock>> {
    let Heads { heads, end } = parse_heads(b, version, bad)?;
    let decoded: Vec<std::result::Result<CellBlock, BadValue>> = heads
        .par_iter()
        .map(|h| {
            let mut values = vec![0.0; h.known.count()];
            values::decode(h.kind, h.bytes(b), &mut values)?;
            Ok(CellBlock { code: h.code, known: h.known, values })
        })
        .collect();
    let mut blocks = Vec::with_capacity(decoded.len());
    let mut bad_value = None;
    for (i, d) in decoded.into_iter().enumerate() {
        match d {
            Ok(block) => blocks.push(block),
            Err(e) => {
                bad_value = Some((i, e));
                break;
            }
        }
    }
    end.finish(&heads, bad_value, tile, bad)?;
    Ok(blocks)
}

/// [`parse_blocks`] straight into the bare octree `tree`: each block decoded into a buffer
/// of its building thread and built there (a block of one value from its mask and the
/// value alone), with no `Vec` of values per block; the errors are [`parse_blocks`]'s.
fn build_octree(
    tree: &mut crate::octree::Octree,
    b: &[u8],
    version: u32,
    tile: Option<Tile>,
    bad: &dyn Fn(usize, String) -> Error,
) -> Result<()> {
    let Heads { heads, end } = parse_heads(b, version, bad)?;
    let read = |i: usize, values: &mut Vec<f32>| {
        let h = &heads[i];
        if h.kind == Kind::One {
            return Some((h.code, h.known, Some(values::one(h.bytes(b)).ok()?)));
        }
        values.clear();
        values.resize(h.known.count(), 0.0);
        values::decode(h.kind, h.bytes(b), values).ok()?;
        Some((h.code, h.known, None))
    };
    let bad_value = tree.build_from_file(heads.len(), &read).err().map(|i| {
        // Decoded again for its error: the build keeps only which block failed.
        let h = &heads[i];
        let mut values = vec![0.0; h.known.count()];
        (i, values::decode(h.kind, h.bytes(b), &mut values).expect_err("the block failed"))
    });
    end.finish(&heads, bad_value, tile, bad)
}

/// A block's code, its mask of known cells, and where its values start in a buffer of
/// values (a hash table's).
type BlockHead = (u64, BlockMask, usize);

/// The blocks' heads, read up to the first bad one, and what is left to check once their
/// values are decoded.
struct Heads {
    heads: Vec<FileHead>,
    end: ListEnd,
}

/// The checks of a block list after its values: the first bad head's error (reported after a
/// bad value before it), the list's end, then the tile.
struct ListEnd {
    list: BlockList,
    error: Option<Error>,
}

impl ListEnd {
    /// The error a block-by-block check meets first, given `bad_value`, the first block
    /// (index among `heads`) whose values failed: that value's, else the first bad head's,
    /// else the list's end's, else a block outside `tile`.
    fn finish(
        self,
        heads: &[FileHead],
        bad_value: Option<(usize, BadValue)>,
        tile: Option<Tile>,
        bad: &dyn Fn(usize, String) -> Error,
    ) -> Result<()> {
        if let Some((i, e)) = bad_value {
            return Err(value_error(i as u64, heads[i].from(), e, bad));
        }
        if let Some(e) = self.error {
            return Err(e);
        }
        self.list.finish(bad)?;
        check_tile(tile, heads, bad)
    }
}

/// The blocks' heads, checked one after the other, up to the first bad head (returned beside
/// them, so that a bad value before it is reported first); and the list, to finish.
fn parse_heads(b: &[u8], version: u32, bad: &dyn Fn(usize, String) -> Error) -> Result<Heads> {
    let end = b.len() - TRAILER;
    let mut list = BlockList::new(version, b.len(), u64_at(b, end), u64_at(b, end + 8), bad)?;
    let mut heads: Vec<FileHead> = Vec::with_capacity(list.blocks as usize);
    let mut head_error = None;
    while list.more() {
        let checked = list.room_for_head(bad).and_then(|()| {
            let head = b[list.at..list.at + BLOCK_HEAD].try_into().expect("a block head");
            // `head` reads the first value byte only once it knows that it is in the list.
            list.head(head, || Ok(b[list.at + BLOCK_HEAD]), bad)
        });
        match checked {
            Ok(h) => {
                heads.push(h);
                list.skip_values(&h);
            }
            Err(e) => {
                head_error = Some(e);
                break;
            }
        }
    }
    Ok(Heads { heads, end: ListEnd { list, error: head_error } })
}

/// [`parse_blocks`] into one buffer of values, a hash table's (see
/// [`crate::hash::BlockHash::from_file_blocks`]): per block its code, mask and the start of
/// its values in the buffer, and the buffer. One buffer, decoded in parallel into its blocks'
/// parts, rather than a `Vec` per block copied into the table's buffer after: a 0.05 m
/// frame's load held both (226 MB against 189 MB before the table kept its values in one
/// buffer).
fn parse_blocks_into_one(
    b: &[u8],
    version: u32,
    tile: Option<Tile>,
    bad: &dyn Fn(usize, String) -> Error,
) -> Result<(Vec<BlockHead>, Vec<f32>)> {
    let Heads { heads, end } = parse_heads(b, version, bad)?;
    // Per block: its head and the start of its values in the buffer.
    let mut total = 0;
    let parts: Vec<(&FileHead, usize)> = heads
        .iter()
        .map(|h| {
            let start = total;
            total += h.known.count();
            (h, start)
        })
        .collect();
    // Zeroed by the allocator (fresh pages): each is first written by the thread decoding it.
    let mut values = vec![0.0f32; total];
    let decoded = crate::par::for_each_disjoint_slice(
        &mut values,
        &parts,
        &|&(h, start)| start..start + h.known.count(),
        &|out, &(h, _)| values::decode(h.kind, h.bytes(b), out),
    );
    let bad_value = decoded.into_iter().enumerate().find_map(|(i, d)| d.err().map(|e| (i, e)));
    end.finish(&heads, bad_value, tile, bad)?;
    Ok((parts.iter().map(|&(h, start)| (h.code, h.known, start)).collect(), values))
}

/// Block `i`'s bad value as the file's error (`from`: the offset of the block's values).
fn value_error(i: u64, from: usize, e: BadValue, bad: &dyn Fn(usize, String) -> Error) -> Error {
    match e {
        BadValue::NotFinite { at, value } => {
            bad(from + at, format!("block {i}: log-odds {value} is not finite"))
        }
        BadValue::Index { at, index, palette } => bad(
            from + at,
            format!("block {i}: value index {index} past its palette of {palette} values"),
        ),
    }
}

/// The block list of a version-3 or -4 file checked one block at a time, by the whole-file
/// parse and the streaming reader alike: `room_for_head`, `head`, then `values` or
/// `skip_values` per block while `more`, then `finish`.
#[derive(Debug)]
struct BlockList {
    version: u32,
    /// Blocks and cells the trailer gives.
    blocks: u64,
    cells: u64,
    /// The file's length and the trailer's offset.
    len: usize,
    end: usize,
    /// The next block: its offset and index; cells seen and the last code.
    at: usize,
    next: u64,
    seen: u64,
    prev: Option<u64>,
}

impl BlockList {
    fn new(
        version: u32,
        len: usize,
        blocks: u64,
        cells: u64,
        bad: &dyn Fn(usize, String) -> Error,
    ) -> Result<Self> {
        let end = len - TRAILER;
        // Every block takes at least BLOCK_HEAD + 4 bytes: a lying count allocates no more.
        if blocks > ((end - HEADER) / (BLOCK_HEAD + 4)) as u64 {
            return Err(bad(end, format!("{blocks} blocks do not fit in the file's {len} bytes")));
        }
        Ok(BlockList { version, blocks, cells, len, end, at: HEADER, next: 0, seen: 0, prev: None })
    }

    fn more(&self) -> bool {
        self.next < self.blocks
    }

    fn room_for_head(&self, bad: &dyn Fn(usize, String) -> Error) -> Result<()> {
        if self.at + BLOCK_HEAD > self.end {
            let (i, m) = (self.next, self.blocks);
            return Err(bad(self.at, format!("block {i}: truncated (the file holds {m} blocks)")));
        }
        Ok(())
    }

    /// The block head at `at`, checked: code, form, mask and known cells, whose values fit
    /// (`first` reads their first byte, a palette's size, when it lies in the list).
    fn head(
        &self,
        head: &[u8; BLOCK_HEAD],
        first: impl FnOnce() -> Result<u8>,
        bad: &dyn Fn(usize, String) -> Error,
    ) -> Result<FileHead> {
        let (i, at) = (self.next, self.at);
        let word = u64_at(head, 0);
        // Version 3's code word is the code; version 4's top two bits name the form.
        let (code, kind) = if self.version >= 4 {
            let bits = word >> values::KIND_SHIFT;
            let kind = Kind::from_bits(bits)
                .ok_or_else(|| bad(at + 7, format!("block {i}: unknown values' form {bits}")))?;
            (word & ((1 << values::KIND_SHIFT) - 1), kind)
        } else {
            (word, Kind::Each)
        };
        if code >= CODE_LIMIT {
            return Err(bad(at, format!("block {i}: code {code} outside the key range")));
        }
        if self.prev.is_some_and(|p| p >= code) {
            return Err(bad(at, format!("block {i}: codes not strictly increasing")));
        }
        let known = BlockMask::from_words(std::array::from_fn(|w| u64_at(head, 8 + 8 * w)));
        let k = known.count();
        if k == 0 {
            return Err(bad(at + 8, format!("block {i}: no known cell")));
        }
        let from = at + BLOCK_HEAD;
        let past = || bad(from, format!("block {i}: {k} values run past the block list"));
        if from >= self.end {
            return Err(past());
        }
        let first = if kind == Kind::Palette { first()? } else { 0 };
        let len = kind.len(k, first);
        if from + len > self.end {
            return Err(past());
        }
        Ok(FileHead { code, known, kind, at, len })
    }

    /// Block `h`'s values (its `len` bytes), checked into `values`; the list moves to the
    /// next block.
    fn values(
        &mut self,
        h: &FileHead,
        bytes: &[u8],
        values: &mut Vec<f32>,
        bad: &dyn Fn(usize, String) -> Error,
    ) -> Result<()> {
        values.clear();
        values.resize(h.known.count(), 0.0);
        values::decode(h.kind, bytes, values)
            .map_err(|e| value_error(self.next, h.from(), e, bad))?;
        self.skip_values(h);
        Ok(())
    }

    /// Move past block `h` (its values checked by the caller).
    fn skip_values(&mut self, h: &FileHead) {
        self.prev = Some(h.code);
        self.seen += h.known.count() as u64;
        self.at += BLOCK_HEAD + h.len;
        self.next += 1;
    }

    /// After the last block: nothing left before the trailer, the cell count right.
    fn finish(&self, bad: &dyn Fn(usize, String) -> Error) -> Result<()> {
        let (at, end, m) = (self.at, self.end, self.blocks);
        if at != end {
            return Err(bad(at, format!("{} bytes after the {m} blocks", end - at)));
        }
        if self.seen != self.cells {
            let (n, seen) = (self.cells, self.seen);
            return Err(bad(end + 8, format!("the cell count says {n}, the blocks hold {seen}")));
        }
        Ok(())
    }
}

/// A version-3 or -4 map file read block by block with the checks of
/// [`OccupancyMap::load`], for a merge that holds one block per input (`rmap merge`). The
/// checksum is verified when the last block has been read; an error met before is reported
/// as the checksum's when the file's checksum is wrong, as the whole-file parse would.
#[derive(Debug)]
pub(crate) struct MapFileBlocks {
    path: PathBuf,
    input: BufReader<File>,
    crc: crc32fast::Hasher,
    stored_crc: u32,
    list: BlockList,
    tile: Option<Tile>,
    bytes: Vec<u8>,
}

impl MapFileBlocks {
    /// Read buffer per input: a merge of many inputs holds one each.
    const BUFFER: usize = 1 << 16;

    /// Open `path` and check its header: the map with its header and no cells, and its
    /// blocks to read. `None` for a version-1 or -2 map file (cells, not blocks).
    pub(crate) fn open(path: &Path) -> Result<Option<(OccupancyMap, MapFileBlocks)>> {
        let bad = bad_in(path);
        let mut file = File::open(path).map_err(io_err(path))?;
        let len = file.metadata().map_err(io_err(path))?.len();
        let len = usize::try_from(len).map_err(|_| bad(0, format!("{len} bytes: too large")))?;
        let mut head = vec![0u8; len.min(HEADER)];
        file.read_exact(&mut head).map_err(io_err(path))?;
        let version = check_start(&head, len, &bad)?;
        if version < BLOCKS_SINCE {
            return Ok(None);
        }
        let mut tail = [0u8; TRAILER];
        file.seek(SeekFrom::Start((len - TRAILER) as u64))
            .and_then(|_| file.read_exact(&mut tail))
            .map_err(io_err(path))?;
        let stored_crc = u32::from_le_bytes(tail[16..].try_into().expect("4 bytes"));
        let opened = parse_header(&head, version, &bad).and_then(|map| {
            let list = BlockList::new(version, len, u64_at(&tail, 0), u64_at(&tail, 8), &bad)?;
            Ok((map, list))
        });
        let (map, list) = match opened {
            Ok(o) => o,
            Err(e) => return Err(checksum_first(path, e)),
        };
        file.seek(SeekFrom::Start(HEADER as u64)).map_err(io_err(path))?;
        let mut crc = crc32fast::Hasher::new();
        crc.update(&head);
        let blocks = MapFileBlocks {
            path: path.to_path_buf(),
            input: BufReader::with_capacity(Self::BUFFER, file),
            crc,
            stored_crc,
            list,
            tile: map.tile(),
            bytes: Vec::with_capacity(4 * BLOCK_CELLS),
        };
        Ok(Some((map, blocks)))
    }

    /// The file read.
    pub(crate) fn path(&self) -> &Path {
        &self.path
    }

    /// Read the next block into `block`: false after the last, whose file's counts and
    /// checksum are then verified.
    pub(crate) fn next_block(&mut self, block: &mut CellBlock) -> Result<bool> {
        match self.read_block(block) {
            Ok(more) => Ok(more),
            Err(e) => Err(checksum_first(&self.path, e)),
        }
    }

    fn read_block(&mut self, block: &mut CellBlock) -> Result<bool> {
        let path = self.path.clone();
        let bad = bad_in(&path);
        if !self.list.more() {
            self.list.finish(&bad)?;
            let mut counts = [0u8; 16];
            self.read(&mut counts)?;
            let computed = self.crc.clone().finalize();
            if computed != self.stored_crc {
                let body = self.list.len - 4;
                return Err(checksum_mismatch(self.stored_crc, computed, VERSION, body, &bad));
            }
            return Ok(false);
        }
        self.list.room_for_head(&bad)?;
        let mut head = [0u8; BLOCK_HEAD];
        self.read(&mut head)?;
        let mut bytes = std::mem::take(&mut self.bytes);
        bytes.clear();
        let h = self.list.head(
            &head,
            || {
                let mut one = [0u8];
                read_into(&mut self.input, &mut self.crc, &path, &mut one)?;
                bytes.push(one[0]);
                Ok(one[0])
            },
            &bad,
        );
        let checked = h.and_then(|h| {
            let got = bytes.len();
            bytes.resize(h.len, 0);
            self.read(&mut bytes[got..])?;
            self.list.values(&h, &bytes, &mut block.values, &bad)?;
            Ok(h)
        });
        self.bytes = bytes;
        let h = checked?;
        if let Some(t) = self.tile
            && !t.contains_block(h.code)
        {
            let i = self.list.next - 1;
            return Err(bad(h.at, format!("block {i}: lies outside the map's tile {t}")));
        }
        block.code = h.code;
        block.known = h.known;
        Ok(true)
    }

    /// Fill `into` from the file, into the checksum too.
    fn read(&mut self, into: &mut [u8]) -> Result<()> {
        read_into(&mut self.input, &mut self.crc, &self.path, into)
    }
}

/// Fill `into` from `input` (the file `path`), into the checksum `crc` too.
fn read_into(
    input: &mut BufReader<File>,
    crc: &mut crc32fast::Hasher,
    path: &Path,
    into: &mut [u8],
) -> Result<()> {
    input.read_exact(into).map_err(io_err(path))?;
    crc.update(into);
    Ok(())
}

/// `e` (an error met in `path` before its checksum was verified), or the checksum's error
/// when the whole file's checksum is wrong: what [`OccupancyMap::load`] reports.
fn checksum_first(path: &Path, e: Error) -> Error {
    if !matches!(e, Error::BadMapFile { .. }) {
        return e;
    }
    let crc = || -> std::io::Result<Option<(u32, u32, usize)>> {
        let mut file = File::open(path)?;
        let len = file.metadata()?.len() as usize;
        if len < 4 {
            return Ok(None);
        }
        let body = len - 4;
        let mut input = BufReader::with_capacity(1 << 16, (&mut file).take(body as u64));
        let mut crc = crc32fast::Hasher::new();
        loop {
            let chunk = input.fill_buf()?;
            if chunk.is_empty() {
                break;
            }
            crc.update(chunk);
            let n = chunk.len();
            input.consume(n);
        }
        let mut stored = [0u8; 4];
        file.read_exact(&mut stored)?;
        Ok(Some((u32::from_le_bytes(stored), crc.finalize(), body)))
    };
    match crc() {
        Ok(Some((stored, computed, body))) if stored != computed => {
            checksum_mismatch(stored, computed, VERSION, body, &bad_in(path))
        }
        _ => e,
    }
}

/// A version-3 map file written block by block: header, blocks, counts and checksum.
/// [`OccupancyMap::write_to`] writes through it, and `rmap merge` streams its output
/// through it.
pub(crate) struct MapFileWriter<W: Write> {
    out: CrcWriter<W>,
    blocks: u64,
    cells: u64,
}

impl<W: Write> MapFileWriter<W> {
    /// Start with the header of `map` (its cells are not written).
    pub(crate) fn new(map: &OccupancyMap, out: W) -> std::io::Result<Self> {
        let mut out = CrcWriter::new(out);
        out.put(&map.header())?;
        Ok(MapFileWriter { out, blocks: 0, cells: 0 })
    }

    /// The next block: codes strictly increasing, `values` the known cells' in bit order.
    pub(crate) fn put_block(
        &mut self,
        code: u64,
        known: &BlockMask,
        values: &[f32],
    ) -> std::io::Result<()> {
        self.out.put_block(code, known, values)?;
        self.blocks += 1;
        self.cells += values.len().min(BLOCK_CELLS) as u64;
        Ok(())
    }

    /// Blocks encoded apart ([`encode_run`]), with their checksum.
    fn put_run(&mut self, run: &EncodedRun) -> std::io::Result<()> {
        self.out.put_checked(&run.bytes, &run.crc)?;
        self.blocks += run.blocks;
        self.cells += run.cells;
        Ok(())
    }

    /// The counts and the checksum.
    pub(crate) fn finish(mut self) -> std::io::Result<()> {
        self.out.put(&self.blocks.to_le_bytes())?;
        self.out.put(&self.cells.to_le_bytes())?;
        self.out.finish()
    }
}

/// Version 1/2 cells (`cells` starts at byte `header`), checked.
fn parse_cells(
    cells: &[u8],
    header: usize,
    bad: &dyn Fn(usize, String) -> Error,
) -> Result<Vec<(CellKey, f32)>> {
    let mut out = Vec::with_capacity(cells.len() / CELL);
    let mut prev: Option<CellKey> = None;
    for (i, c) in cells.chunks_exact(CELL).enumerate() {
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
        if prev.is_some_and(|p| p >= k) {
            return Err(bad(off, format!("cell {i}: keys not strictly increasing")));
        }
        prev = Some(k);
        out.push((k, crate::model::read_log_odds(v)));
    }
    Ok(out)
}

/// Version-4 files read and edited apart from this module's reader, for tests here and in
/// the merge.
#[cfg(test)]
pub(crate) mod testing {
    use super::{BLOCK_HEAD, HEADER, TRAILER, u64_at};
    use crate::map::OccupancyMap;
    use crate::scan::BlockMask;

    /// A block of a version-4 file as the layout above gives it, read without this
    /// module's reader: its offset, code, form bits, mask and values.
    pub(crate) struct ListedBlock {
        pub(crate) at: usize,
        pub(crate) code: u64,
        pub(crate) form: u64,
        pub(crate) known: BlockMask,
        pub(crate) values: Vec<f32>,
    }

    /// The bits of a palette of `p` values' indices, as the layout gives them: the least of
    /// 1, 2, 4, 8 with 2^w ≥ p.
    fn index_bits(p: usize) -> usize {
        [1, 2, 4, 8].into_iter().find(|&w| 1 << w >= p).expect("at most 256 values")
    }

    pub(crate) fn listed_blocks(b: &[u8]) -> Vec<ListedBlock> {
        let f32_at = |o: usize| f32::from_le_bytes(b[o..o + 4].try_into().unwrap());
        let (mut at, end, mut out) = (HEADER, b.len() - TRAILER, Vec::new());
        while at < end {
            let word = u64_at(b, at);
            let known = BlockMask::from_words(std::array::from_fn(|w| u64_at(b, at + 8 + 8 * w)));
            let (k, from) = (known.count(), at + BLOCK_HEAD);
            let (values, len): (Vec<f32>, usize) = match word >> 62 {
                0 => ((0..k).map(|j| f32_at(from + 4 * j)).collect(), 4 * k),
                1 => (vec![f32_at(from); k], 4),
                2 => {
                    // p values, then k indices of w bits (2^w ≥ p), from bit 0 up.
                    let p = b[from] as usize + 1;
                    let w = index_bits(p);
                    let at = from + 1 + 4 * p;
                    let index =
                        |i: usize| (b[at + i * w / 8] >> (i * w % 8)) as usize & ((1 << w) - 1);
                    let values = (0..k).map(|i| f32_at(from + 1 + 4 * index(i))).collect();
                    (values, 1 + 4 * p + (k * w).div_ceil(8))
                }
                f => panic!("form {f}"),
            };
            out.push(ListedBlock {
                at,
                code: word & ((1 << 54) - 1),
                form: word >> 62,
                known,
                values,
            });
            at = from + len;
        }
        assert_eq!(at, end);
        out
    }

    /// A version-3 file of `m`: version 4's header and trailer, every block's values each.
    pub(crate) fn as_v3(m: &OccupancyMap) -> Vec<u8> {
        let mut b = m.header();
        b[8..12].copy_from_slice(&3u32.to_le_bytes());
        let (mut blocks, mut cells) = (0u64, 0u64);
        m.store().for_each_block(&mut |code, known, values| {
            b.extend_from_slice(&code.to_le_bytes());
            known.words().iter().for_each(|w| b.extend_from_slice(&w.to_le_bytes()));
            values.iter().for_each(|v| b.extend_from_slice(&v.to_le_bytes()));
            blocks += 1;
            cells += values.len() as u64;
        });
        b.extend_from_slice(&blocks.to_le_bytes());
        b.extend_from_slice(&cells.to_le_bytes());
        let crc = crc32fast::hash(&b);
        b.extend_from_slice(&crc.to_le_bytes());
        b
    }

    /// Copies of the file `b` (checksummed again), each with one bad value in the first
    /// block of a form, its offset and what the error says: a log-odds that is not finite
    /// (each form) and an index past its palette.
    pub(crate) fn lying_values(b: &[u8]) -> Vec<(Vec<u8>, usize, &'static str)> {
        let blocks = listed_blocks(b);
        let first = |form| blocks.iter().find(|blk| blk.form == form);
        let mut edits = Vec::new();
        let nan = f32::NAN.to_le_bytes();
        let mut edit = |at: usize, bytes: &[u8], says| {
            let mut c = b.to_vec();
            c[at..at + bytes.len()].copy_from_slice(bytes);
            let n = c.len() - 4;
            let crc = crc32fast::hash(&c[..n]);
            c[n..].copy_from_slice(&crc.to_le_bytes());
            edits.push((c, at, says));
        };
        if let Some(blk) = first(0) {
            edit(blk.at + BLOCK_HEAD + 4 * (blk.values.len() - 1), &nan, "not finite");
        }
        if let Some(blk) = first(1) {
            edit(blk.at + BLOCK_HEAD, &nan, "not finite");
        }
        if let Some(blk) = first(2) {
            let from = blk.at + BLOCK_HEAD;
            let p = b[from] as usize + 1;
            edit(from + 1 + 4 * (p - 1), &nan, "not finite");
        }
        // An index past the palette: of p values, where w bits (2^w ≥ p) tell more apart.
        let palette =
            |blk: &ListedBlock| (blk.form == 2).then(|| b[blk.at + BLOCK_HEAD] as usize + 1);
        if let Some((blk, p)) = blocks
            .iter()
            .find_map(|blk| palette(blk).filter(|p| !p.is_power_of_two()).map(|p| (blk, p)))
        {
            let at = blk.at + BLOCK_HEAD + 1 + 4 * p;
            let w = index_bits(p);
            edit(at, &[b[at] & !((1u8 << w) - 1) | p as u8], "past its palette");
        }
        edits
    }
}

#[cfg(test)]
mod tests {
    use super::testing::{as_v3, listed_blocks, lying_values};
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

    /// A map whose blocks take each form: one value, two, three, and twenty distinct values.
    fn forms_sample(s: Structure) -> OccupancyMap {
        let mut m = sample(s);
        let mut cells = m.cells_sorted();
        for i in 0..64 {
            let (x, y, z) = (40 + i % 4, 40 + i / 4 % 4, 40 + i / 16);
            cells.push((CellKey::new(x, y, z), 0.25));
            cells.push((CellKey::new(x + 8, y, z), if i % 3 == 0 { 1.5 } else { -0.5 }));
            cells.push((CellKey::new(x + 16, y, z), (i % 20) as f32 * 0.1));
            cells.push((CellKey::new(x + 24, y, z), (i % 3) as f32 - 1.0));
        }
        cells.sort_unstable_by_key(|c| c.0);
        m.store_mut().set_cells(&cells);
        m
    }

    #[test]
    fn a_file_names_its_version_only_after_the_magic() {
        let m = sample(Structure::Hash);
        let bytes = m.to_bytes();
        assert_eq!(map_header_version(&bytes), Some(VERSION));
        assert_eq!(map_header_version(&bytes[..12]), Some(VERSION));
        assert_eq!(map_header_version(&bytes[..11]), None);
        assert_eq!(map_header_version(&as_v3(&m)), Some(3));
        for (name, bytes) in [
            ("cloud.xyz", &b"1 2 3\n4 5 6\n"[..]),
            ("short.rmap", &b"RMAPOCC\0\x04\0"[..]),
            ("empty.rmap", &b""[..]),
            ("other magic", &b"RMAPOCD\0\x04\0\0\0"[..]),
        ] {
            assert_eq!(map_header_version(bytes), None, "{name}");
        }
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
            assert_eq!(back.counts(), m.counts(), "{s}");
            // A loaded map (the hash table's values as the file's one buffer) takes more scans
            // as the map it was saved from does.
            let (mut back, mut m) = (back, m);
            let pts: Vec<Point3> = (0..300)
                .map(|i| Point3::new(3.5 - i as f64 * 0.02, 1.0, 0.1 * (i % 5) as f64))
                .collect();
            for map in [&mut back, &mut m] {
                map.insert_scan(&Point3::new(0.5, -0.5, 0.2), &pts, &InsertOptions::default())
                    .unwrap();
            }
            assert_eq!(back.cells_sorted(), m.cells_sorted(), "{s}");
            assert_eq!(back.counts(), m.counts(), "{s}");
        }
        // Only the map files: no temporaries left.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), all.len());
    }

    /// Runs given as lists of blocks.
    struct ListedRuns(Vec<Vec<CellBlock>>);

    impl BlockRuns for ListedRuns {
        fn len(&self) -> usize {
            self.0.len()
        }

        fn visit(&self, run: usize, visit: &mut dyn FnMut(u64, &BlockMask, &[f32])) {
            for b in &self.0[run] {
                visit(b.code, &b.known, &b.values);
            }
        }
    }

    #[test]
    fn runs_written_in_parallel_are_the_blocks_written_in_turn() {
        // More runs than one window of any thread count here, some empty, blocks of every
        // size: the bytes and the combined checksum are those of one pass.
        let mut code = 0;
        let runs: Vec<Vec<CellBlock>> = (0..61u64)
            .map(|r| {
                (0..r % 4)
                    .map(|i| {
                        code += 1 + r;
                        let n = ((r * 37 + i * 101) % BLOCK_CELLS as u64) as usize + 1;
                        let mut known = BlockMask::EMPTY;
                        (0..n).for_each(|b| known.set(b));
                        let values = (0..n).map(|v| (v as f32 - r as f32) * 0.125).collect();
                        CellBlock { code, known, values }
                    })
                    .collect()
            })
            .collect();
        let header = sample(Structure::Hash);
        let mut want = Vec::new();
        let mut one_pass = MapFileWriter::new(&header, &mut want).unwrap();
        for b in runs.iter().flatten() {
            one_pass.put_block(b.code, &b.known, &b.values).unwrap();
        }
        one_pass.finish().unwrap();
        let blocks = runs.iter().flatten().count() as u64;
        let cells = runs.iter().flatten().map(|b| b.values.len() as u64).sum::<u64>();
        let listed = ListedRuns(runs);
        for threads in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let mut got = Vec::new();
            let mut w = MapFileWriter::new(&header, &mut got).unwrap();
            pool.install(|| write_runs(&mut w, &listed)).unwrap();
            w.finish().unwrap();
            let end = got.len() - TRAILER;
            let counts = (u64_at(&got, end), u64_at(&got, end + 8));
            assert_eq!(counts, (blocks, cells), "{threads} threads");
            assert!(got == want, "{threads} threads: the bytes differ");
        }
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
    fn pruned_octree_nodes_write_their_blocks_whole() {
        // 16³ cells of one value (a pruned depth-17 node: 8 full blocks), a full block of
        // another (a pruned depth-18 node), a block with 64 equal cells (a pruned depth-19
        // node) and two single cells.
        let mut cells = Vec::new();
        for z in 0..16 {
            for y in 0..16 {
                for x in 0..16 {
                    cells.push((CellKey::new(x, y, z), 0.85f32));
                    if x < 8 && y < 8 && z < 8 {
                        cells.push((CellKey::new(x - 8, y, z), 1.5));
                    }
                }
            }
        }
        for z in 0..4 {
            for y in 0..4 {
                for x in 0..4 {
                    cells.push((CellKey::new(x + 40, y, z), -0.4));
                }
            }
        }
        cells.push((CellKey::new(100, -3, 7), 2.0));
        cells.push((CellKey::new(101, -3, 7), -2.0));
        cells.sort_unstable_by_key(|c| c.0);
        let files: Vec<Vec<u8>> = [Structure::Octree, Structure::Hash, Structure::KdTree]
            .into_iter()
            .map(|s| {
                let params = MapParams::new(s, Grid::cubic(0.1).unwrap());
                let mut m = OccupancyMap::new(params).unwrap();
                m.store_mut().set_cells(&cells);
                let b = m.to_bytes();
                let back = OccupancyMap::from_bytes(&b, Path::new("p.rmap")).unwrap();
                assert_eq!(back.cells_sorted(), cells, "{s}");
                b[HEADER..b.len() - 4].to_vec()
            })
            .collect();
        assert!(files.windows(2).all(|w| w[0] == w[1]));
        // Eleven blocks; the ten of one value each store it once, the two single cells' block
        // each of its two values.
        assert_eq!(files[0].len(), 11 * BLOCK_HEAD + 10 * 4 + 2 * 4 + 16);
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
        let mut v5 = b.clone();
        v5[8] = 5;
        let e = OccupancyMap::from_bytes(&v5, p).unwrap_err().to_string();
        assert!(e.contains("byte 8") && e.contains("version 5"), "{e}");
        let e = OccupancyMap::from_bytes(b"PLY\n not a map", p).unwrap_err().to_string();
        assert!(e.contains("bad magic"), "{e}");
    }

    /// A version-2 file of `m`, as version 2's writer laid it out: the header, the cell
    /// count at 120, every cell sorted by key (z, y, x) from 128, the CRC-32.
    fn as_v2(m: &OccupancyMap) -> Vec<u8> {
        let cells = m.cells_sorted();
        // Version 4's header up to the offset is version 2's (bytes 13–15 reserved, 0).
        let mut b = m.header()[..120].to_vec();
        b[8..12].copy_from_slice(&2u32.to_le_bytes());
        b[13..16].fill(0);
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

    /// A version-1 file: the version-2 bytes without the offset, checksummed again.
    fn as_v1(v2: &[u8]) -> Vec<u8> {
        let mut b = v2[..96].to_vec();
        b[8..12].copy_from_slice(&1u32.to_le_bytes());
        b.extend_from_slice(&v2[120..v2.len() - 4]);
        let crc = crc32fast::hash(&b);
        b.extend_from_slice(&crc.to_le_bytes());
        b
    }

    /// Make the CRC-32 agree with the bytes again.
    fn recrc(b: &mut [u8]) {
        let n = b.len() - 4;
        let crc = crc32fast::hash(&b[..n]);
        b[n..].copy_from_slice(&crc.to_le_bytes());
    }

    #[test]
    fn a_tile_is_stored_in_bytes_15_and_120_and_checked() {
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
        assert_eq!((b[15], u64::from_le_bytes(b[120..128].try_into().unwrap())), (1, 7));
        let back = OccupancyMap::from_bytes(&b, Path::new("t.rmap")).unwrap();
        assert_eq!(back.tile(), Some(tile));
        assert_eq!(back.to_bytes(), b);
        let (head, cells) = OccupancyMap::from_bytes_unstored(&b, Path::new("t.rmap")).unwrap();
        assert_eq!((head.tile(), cells), (Some(tile), want));
        // Cells outside the recorded tile, a bad split code, a whole map claiming tile 0.
        let mut other = b.clone();
        other[120] = 6;
        recrc(&mut other);
        let e = OccupancyMap::from_bytes(&other, Path::new("t.rmap")).unwrap_err().to_string();
        assert!(e.contains("outside the map's tile 6/8") && e.contains("byte 128"), "{e}");
        let mut code = b.clone();
        code[15] = 40;
        recrc(&mut code);
        let e = OccupancyMap::from_bytes(&code, Path::new("t.rmap")).unwrap_err().to_string();
        assert!(e.contains("byte 15"), "{e}");
        let mut w = whole.to_bytes();
        assert_eq!((w[15], &w[120..128]), (0, &[0u8; 8][..]));
        w[15] = 1;
        recrc(&mut w);
        let e = OccupancyMap::from_bytes(&w, Path::new("w.rmap")).unwrap_err().to_string();
        assert!(e.contains("outside the map's tile 0/8"), "{e}");
        let mut v2 = as_v2(&whole);
        v2[15] = 1;
        recrc(&mut v2);
        let e = OccupancyMap::from_bytes(&v2, Path::new("w.rmap")).unwrap_err().to_string();
        assert!(e.contains("byte 15") && e.contains("version 3"), "{e}");
    }

    #[test]
    fn version_2_files_load_and_save_as_version_4() {
        for s in Structure::ALL {
            let m = sample(s);
            let v2 = as_v2(&m);
            assert_eq!(v2.len(), HEADER + CELL * m.cells_sorted().len() + 4);
            let back = OccupancyMap::from_bytes(&v2, Path::new("old.rmap")).unwrap();
            assert_eq!(back.params(), m.params());
            assert_eq!(back.cells_sorted(), m.cells_sorted());
            assert_eq!((back.scans(), back.points()), (2, 400));
            assert_eq!(back.to_bytes(), m.to_bytes());
            assert_eq!(u32::from_le_bytes(back.to_bytes()[8..12].try_into().unwrap()), 4);
        }
        // Version 2's own checks still apply to version-2 files.
        let m = sample(Structure::Octree);
        let mut v2 = as_v2(&m);
        v2[HEADER + 28..HEADER + 32].copy_from_slice(&f32::NAN.to_le_bytes());
        recrc(&mut v2);
        let e = OccupancyMap::from_bytes(&v2, Path::new("old.rmap")).unwrap_err().to_string();
        assert!(e.contains("cell 1") && e.contains("not finite"), "{e}");
    }

    #[test]
    fn version_4_is_blocks_with_their_values_in_the_smallest_form() {
        let m = forms_sample(Structure::Octree);
        let cells = m.cells_sorted();
        let b = m.to_bytes();
        let blocks = listed_blocks(&b);
        assert_eq!(u64_at(&b, b.len() - 20), blocks.len() as u64);
        assert_eq!(u64_at(&b, b.len() - 12), cells.len() as u64);
        // Every block's cells, in Morton order, are the map's.
        let mut want: Vec<(u64, f32)> = cells.iter().map(|c| (c.0.morton(), c.1)).collect();
        want.sort_unstable_by_key(|c| c.0);
        let mut got = Vec::new();
        for blk in &blocks {
            assert!(blk.values.len() == blk.known.count() && blk.form < 3);
            let idx = blk.known.iter();
            got.extend(idx.zip(&blk.values).map(|(i, &v)| ((blk.code << 9) | i as u64, v)));
            // The form is the smallest: one value once, else a palette when it is smaller.
            let mut distinct: Vec<u32> = blk.values.iter().map(|v| v.to_bits()).collect();
            distinct.sort_unstable();
            distinct.dedup();
            let (p, k) = (distinct.len(), blk.values.len());
            let form = if p == 1 {
                1
            } else if p <= 16 && 1 + 4 * p + k < 4 * k {
                2
            } else {
                0
            };
            assert_eq!(blk.form, form, "block at {}", blk.at);
        }
        assert_eq!(got, want);
        // The sample has blocks of each form.
        for form in 0..3 {
            assert!(blocks.iter().any(|blk| blk.form == form), "no block of form {form}");
        }
    }

    #[test]
    fn version_3_files_load_and_save_as_version_4() {
        for s in Structure::ALL {
            let m = forms_sample(s);
            let v3 = as_v3(&m);
            let back = OccupancyMap::from_bytes(&v3, Path::new("old.rmap")).unwrap();
            assert_eq!(back.params(), m.params());
            assert_eq!(back.cells_sorted(), m.cells_sorted());
            assert_eq!(back.to_bytes(), m.to_bytes());
            assert!(back.to_bytes().len() < v3.len());
        }
        // Version 3 has no form bits: a code word past the key range is an error.
        let mut v3 = as_v3(&sample(Structure::Hash));
        v3[HEADER + 7] |= 0x40;
        recrc(&mut v3);
        let e = OccupancyMap::from_bytes(&v3, Path::new("old.rmap")).unwrap_err().to_string();
        assert!(e.contains("byte 128") && e.contains("key range"), "{e}");
    }

    #[test]
    fn lying_blocks_are_errors_with_offsets() {
        for s in Structure::ALL {
            lying_blocks_of(s);
        }
    }

    fn lying_blocks_of(s: Structure) {
        let p = Path::new("m.rmap");
        let b = sample(s).to_bytes();
        let check = |edit: &dyn Fn(&mut Vec<u8>), want: &str| {
            let mut c = b.clone();
            edit(&mut c);
            recrc(&mut c);
            let e = OccupancyMap::from_bytes(&c, p).unwrap_err().to_string();
            assert!(e.contains(want) && e.contains("m.rmap") && e.contains("byte"), "{e}");
        };
        let n = b.len();
        check(&|c| c[n - 12..n - 4].copy_from_slice(&7u64.to_le_bytes()), "cell count says 7");
        check(&|c| c[n - 20..n - 12].copy_from_slice(&1u64.to_le_bytes()), "bytes after");
        check(&|c| c[n - 20..n - 12].copy_from_slice(&u64::MAX.to_le_bytes()), "do not fit");
        check(&|c| c[HEADER..HEADER + 8].copy_from_slice(&(1u64 << 60).to_le_bytes()), "key range");
        check(&|c| c[HEADER + 8..HEADER + BLOCK_HEAD].fill(0), "no known cell");
        let m = u64::from_le_bytes(b[n - 20..n - 12].try_into().unwrap());
        check(&|c| c[n - 20..n - 12].copy_from_slice(&(m + 1).to_le_bytes()), "truncated");
        check(&|c| c[HEADER + 7] |= 0xc0, "unknown values' form 3");
        check(&|c| c[HEADER + 6] |= 0x40, "key range");
        let second = listed_blocks(&b)[1].at;
        check(&|c| c[second..second + 8].copy_from_slice(&b[HEADER..HEADER + 8]), "not strictly");
    }

    #[test]
    fn lying_values_are_errors_with_offsets_in_every_form() {
        // Each structure loads through its own path (the hash table into one buffer, the
        // octree built from the file's blocks, the others from blocks): the same errors.
        for s in Structure::ALL {
            let b = forms_sample(s).to_bytes();
            let edits = lying_values(&b);
            assert_eq!(edits.len(), 4, "the sample lacks a form");
            for (c, at, says) in edits {
                let e = OccupancyMap::from_bytes(&c, Path::new("m.rmap")).unwrap_err().to_string();
                assert!(e.contains(&format!("m.rmap: byte {at}:")) && e.contains(says), "{s}: {e}");
            }
        }
    }

    #[test]
    fn version_1_files_load_with_offset_zero() {
        let m = sample(Structure::Octree);
        let v1 = as_v1(&as_v2(&m));
        assert_eq!(v1.len(), HEADER_V1 + CELL * m.cells_sorted().len() + 4);
        let back = OccupancyMap::from_bytes(&v1, Path::new("old.rmap")).unwrap();
        assert_eq!(back.offset(), Vector3::zeros());
        assert_eq!(back.cells_sorted(), m.cells_sorted());
        assert_eq!((back.scans(), back.points()), (2, 400));
        // Saved again it is a version-4 file with the same cells.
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
        recrc(&mut bad);
        let e = OccupancyMap::from_bytes(&bad, Path::new("o.rmap")).unwrap_err().to_string();
        assert!(e.contains("byte 96") && e.contains("offset"), "{e}");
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
