//! Scan integration: from a scan's points to the set of cells it updates.
//!
//! OctoMap's `insertPointCloud` semantics: rays from the sensor origin to every point
//! mark the cells they pass through free (end cell excluded), every endpoint's cell is
//! occupied, each cell is updated at most once per scan, and occupied wins over free.
//! The sets are computed in parallel (rayon) as sets of 8×8×8 blocks with one bit per
//! cell: consecutive ray steps mostly stay in one block, so a step costs a bit-set
//! instead of a hash lookup. Set union is order-free, so the result does not depend on
//! the number of threads; it is handed out in Morton order.

use std::sync::{Mutex, PoisonError};

use rayon::prelude::*;
use rmap_geom::{BlockSink, CellKey, Grid, GridError, Point3, RayArith, RayOrigin, RayWalk};

use crate::hashing::U64Map;
use crate::{Error, Result};

pub use rmap_geom::block::{BLOCK_CELLS, BLOCK_LEVEL, BlockMask};
pub(crate) use rmap_geom::block::{
    block_code, local, local_bit, packed_block, packed_cell, unpack_block,
};

/// How a scan is integrated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InsertOptions {
    /// Rays longer than this (metres) clear space up to it and add no hit (`--max-range`).
    pub max_range: Option<f64>,
    /// Cast rays (true) or insert endpoints only (false, `--no-rays`).
    pub rays: bool,
    /// Ray arithmetic (OctoMap's `f32` or full `f64`).
    pub arith: RayArith,
    /// OctoMap's discretized insertion (`insertPointCloud(..., discretize = true)`,
    /// graph2tree `-discretize`): the scan is first reduced to one point per distinct endpoint
    /// cell, that cell's centre, and rays are cast to those (`--discretize`). See
    /// [`discretize_points`].
    pub discretize: bool,
}

impl Default for InsertOptions {
    fn default() -> Self {
        InsertOptions { max_range: None, rays: true, arith: RayArith::F64, discretize: false }
    }
}

/// OctoMap's `computeDiscreteUpdate`: one point per distinct cell of the scan, the cell's
/// centre (`keyToCoord`), in the order the cells are first met.
///
/// OctoMap keys each point as it is stored (`f32`: with [`RayArith::OctoMapF32`] the point
/// is rounded first) and stores the centre as an `f32` again, which the ray walk's own
/// rounding reproduces. A point outside the grid's extent is kept as it is, so the update
/// reports it (or clips it at `--max-range`) exactly as without discretization.
pub fn discretize_points(grid: &Grid, points: &[Point3], arith: RayArith) -> Vec<Point3> {
    discretize_indexed(grid, points, arith).0
}

/// [`discretize_points`], and for each point kept the index of the input point it came from
/// (so that an error names the user's point, not the reduced list's).
fn discretize_indexed(
    grid: &Grid,
    points: &[Point3],
    arith: RayArith,
) -> (Vec<Point3>, Vec<usize>) {
    let mut seen: U64Map<()> = U64Map::default();
    seen.reserve(points.len() / 4);
    let mut out = Vec::with_capacity(points.len() / 4);
    let mut from = Vec::with_capacity(points.len() / 4);
    // The cell of the point before: a scan's consecutive points often share one (a 3DTK
    // scan's near the scanner), and a repeat needs no lookup.
    let mut last = u64::MAX;
    for (i, p) in points.iter().enumerate() {
        let q = match arith {
            RayArith::OctoMapF32 => round_f32(p),
            _ => *p,
        };
        match grid.key(&q) {
            Ok(k) => {
                // The packed key, not the Morton code: only identity matters here.
                let cell = packed_cell(k);
                if cell != last && seen.insert(cell, ()).is_none() {
                    out.push(grid.center(k));
                    from.push(i);
                }
                last = cell;
            }
            Err(_) => {
                out.push(*p);
                from.push(i);
            }
        }
    }
    (out, from)
}

/// One 8³ block of a scan's update: which of its cells are free and which occupied.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UpdateBlock {
    /// The block's Morton code: the Morton code of its cells shifted right by 9.
    pub code: u64,
    /// Cells a ray passed through and no endpoint fell into.
    pub free: BlockMask,
    /// Cells holding an endpoint.
    pub occupied: BlockMask,
}

impl UpdateBlock {
    /// The key of the cell with local index `bit` (0..512).
    #[inline]
    pub fn key(&self, bit: u32) -> CellKey {
        CellKey::from_morton(self.code << (3 * BLOCK_LEVEL) | bit as u64)
    }
}

/// The cells one scan updates, each once, free and occupied disjoint, in Morton order;
/// and, for the stores that place cells by point, the hit points.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ScanUpdate {
    blocks: Vec<UpdateBlock>,
    free: usize,
    occupied: usize,
    hits: Option<Vec<Point3>>,
}

impl ScanUpdate {
    /// Blocks in increasing Morton code.
    pub fn blocks(&self) -> &[UpdateBlock] {
        &self.blocks
    }

    /// The scan's points that add a hit (inside `--max-range`), in the map frame and in scan
    /// order, when the update carries them (the point-anchored R-tree needs them; see
    /// [`crate::OccupancyMap::insert_scan`]).
    pub fn hit_points(&self) -> Option<&[Point3]> {
        self.hits.as_deref()
    }

    /// The update carrying `hits` as its [`ScanUpdate::hit_points`].
    pub fn with_hit_points(mut self, hits: Vec<Point3>) -> Self {
        self.hits = Some(hits);
        self
    }

    /// Number of free cells.
    pub fn free_len(&self) -> usize {
        self.free
    }

    /// Number of occupied cells.
    pub fn occupied_len(&self) -> usize {
        self.occupied
    }

    /// Keep only the free cells that already exist in the map (RMAP's dynamic cells, see
    /// [`crate::FreeSpace::Dynamic`]): `known(code)` is the mask of the cells of block `code`
    /// that the map holds. Occupied cells stay; blocks left empty are dropped.
    pub fn retain_known_free(&mut self, mut known: impl FnMut(u64) -> BlockMask) {
        let mut free = 0;
        for b in &mut self.blocks {
            if !b.free.is_empty() {
                b.free &= known(b.code);
                free += b.free.count();
            }
        }
        self.blocks.retain(|b| !(b.free | b.occupied).is_empty());
        self.free = free;
    }

    /// Keep only the blocks whose Morton code passes `keep` (a tile's blocks, see
    /// [`crate::Tile`]): whole blocks go, free and occupied alike.
    pub fn retain_blocks(&mut self, mut keep: impl FnMut(u64) -> bool) {
        self.blocks.retain(|b| keep(b.code));
        self.free = self.blocks.iter().map(|b| b.free.count()).sum();
        self.occupied = self.blocks.iter().map(|b| b.occupied.count()).sum();
    }

    /// Visit every updated cell in Morton order with `true` for occupied.
    #[inline]
    pub fn for_each(&self, mut visit: impl FnMut(CellKey, bool)) {
        for b in &self.blocks {
            for bit in (b.free | b.occupied).iter() {
                visit(b.key(bit as u32), b.occupied.contains(bit));
            }
        }
    }

    /// The free cells, in Morton order.
    pub fn free_keys(&self) -> Vec<CellKey> {
        let mut v = Vec::with_capacity(self.free);
        self.for_each(|k, occ| {
            if !occ {
                v.push(k)
            }
        });
        v
    }

    /// The occupied cells, in Morton order.
    pub fn occupied_keys(&self) -> Vec<CellKey> {
        let mut v = Vec::with_capacity(self.occupied);
        self.for_each(|k, occ| {
            if occ {
                v.push(k)
            }
        });
        v
    }

    /// An update from explicit cell lists (duplicates merged, occupied wins).
    pub fn from_keys(free: &[CellKey], occupied: &[CellKey]) -> Self {
        let mut f = BlockSet::default();
        let mut o = BlockSet::default();
        free.iter().for_each(|&k| f.insert(k));
        occupied.iter().for_each(|&k| o.insert(k));
        Self::from_sets(&[f], &[o])
    }

    /// The union of several workers' sets, free cells that are also occupied dropped.
    /// Sorting (code, set, block) entries and OR-ing each code's masks is parallel
    /// throughout, and the sort key makes the result independent of how work was split.
    fn from_sets(free: &[BlockSet], occupied: &[BlockSet]) -> Self {
        if let ([free], [occupied]) = (free, occupied) {
            return Self::from_set_pair(free, occupied);
        }
        // (code, which set: bit 31 = occupied, block index in that set)
        let total = free.iter().chain(occupied).map(|s| s.codes.len()).sum();
        let mut entries: Vec<(u64, u32, u32)> = Vec::with_capacity(total);
        for (kind, sets) in [(0u32, free), (1 << 31, occupied)] {
            for (si, set) in sets.iter().enumerate() {
                let tag = kind | si as u32;
                entries.extend(set.codes.iter().enumerate().map(|(i, &c)| (c, tag, i as u32)));
            }
        }
        entries.par_sort_unstable();
        let starts: Vec<usize> =
            (0..entries.len()).filter(|&i| i == 0 || entries[i].0 != entries[i - 1].0).collect();
        let blocks: Vec<UpdateBlock> = starts
            .par_iter()
            .enumerate()
            .map(|(g, &from)| {
                let to = starts.get(g + 1).copied().unwrap_or(entries.len());
                let mut b = UpdateBlock {
                    code: entries[from].0,
                    free: BlockMask::EMPTY,
                    occupied: BlockMask::EMPTY,
                };
                for &(_, tag, i) in &entries[from..to] {
                    let (sets, out) = if tag >> 31 == 1 {
                        (occupied, &mut b.occupied)
                    } else {
                        (free, &mut b.free)
                    };
                    let set = &sets[(tag & !(1 << 31)) as usize];
                    if let Some(m) = set.masks.get(i as usize) {
                        *out |= m.0;
                    }
                }
                b.free = b.free.and_not(&b.occupied);
                b
            })
            .collect();
        let (free, occupied) = blocks
            .par_iter()
            .map(|b| (b.free.count(), b.occupied.count()))
            .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
        ScanUpdate { blocks, free, occupied, hits: None }
    }

    /// [`ScanUpdate::from_sets`] of one thread's pair of sets: each set's blocks sorted by
    /// code (a set holds a code once) and the two lists merged, in one pass and without
    /// the (code, set, block) entries (a fifth of a KITTI frame's one-thread time in sets).
    fn from_set_pair(free: &BlockSet, occupied: &BlockSet) -> Self {
        let by_code = |s: &BlockSet| {
            let mut v: Vec<(u64, u32)> =
                s.codes.iter().enumerate().map(|(i, &c)| (c, i as u32)).collect();
            v.sort_unstable();
            v
        };
        let (f, o) = (by_code(free), by_code(occupied));
        let mask = |s: &BlockSet, i: u32| s.masks.get(i as usize).map_or(BlockMask::EMPTY, |m| m.0);
        let mut blocks = Vec::with_capacity(f.len() + o.len());
        let (mut fi, mut oi) = (f.iter().peekable(), o.iter().peekable());
        let (mut n_free, mut n_occupied) = (0, 0);
        loop {
            let b = match (fi.peek(), oi.peek()) {
                (Some(&&(fc, i)), Some(&&(oc, j))) if fc == oc => {
                    fi.next();
                    oi.next();
                    let occupied = mask(occupied, j);
                    UpdateBlock { code: fc, free: mask(free, i).and_not(&occupied), occupied }
                }
                (Some(&&(fc, i)), o) if o.is_none_or(|&&(oc, _)| fc < oc) => {
                    fi.next();
                    UpdateBlock { code: fc, free: mask(free, i), occupied: BlockMask::EMPTY }
                }
                (_, Some(&&(oc, j))) => {
                    oi.next();
                    UpdateBlock { code: oc, free: BlockMask::EMPTY, occupied: mask(occupied, j) }
                }
                (_, None) => break,
            };
            n_free += b.free.count();
            n_occupied += b.occupied.count();
            blocks.push(b);
        }
        ScanUpdate { blocks, free: n_free, occupied: n_occupied, hits: None }
    }
}

/// A set of cells as 8³ blocks of bits.
///
/// Consecutive ray steps mostly stay in one block, and consecutive rays of a scan pass
/// through the blocks the previous ray touched: a ray is walked with its position inside
/// the current block kept incrementally, and a block is looked up only when the walk
/// leaves it — first in a small direct-mapped cache of recent blocks, then in the map.
#[derive(Debug)]
struct BlockSet {
    /// Packed block coordinates → index in `codes` / `masks`.
    index: U64Map<u32>,
    /// Morton code of each block.
    codes: Vec<u64>,
    masks: Vec<AlignedMask>,
    /// Recently used blocks: `(packed coordinates, index)`, slot chosen by a hash.
    cache: Box<[(u64, u32); CACHE_SLOTS]>,
}

/// A block mask on its own cache line.
#[derive(Debug, Clone, Copy, Default)]
#[repr(align(64))]
struct AlignedMask(BlockMask);

const CACHE_BITS: u32 = 10;
const CACHE_SLOTS: usize = 1 << CACHE_BITS;
/// The blocks a set's index has room for before it first grows.
const INDEX_START: usize = 1 << 12;
/// No block packs to this (packed coordinates use 54 bits).
const NO_BLOCK: u64 = u64::MAX;

impl Default for BlockSet {
    fn default() -> Self {
        Self::with_capacity(0)
    }
}

impl BlockSet {
    /// An empty set with room for `blocks` blocks in its lists (reserved, not touched: pages
    /// a set does not use cost nothing, while growing by doubling copied it and faulted its
    /// pages in twice). The index grows as blocks come: a hash table spreads its entries
    /// over all its pages, so one reserved for `blocks` faults every page in even when the
    /// set ends up holding a tenth of them (a KITTI frame's sets hold 0.3-24 k blocks at
    /// 0.1 m: reserved for the worst, their indexes were a quarter of the scan's page faults).
    fn with_capacity(blocks: usize) -> Self {
        let mut index = U64Map::default();
        index.reserve(blocks.min(INDEX_START));
        BlockSet {
            index,
            codes: Vec::with_capacity(blocks),
            masks: Vec::with_capacity(blocks),
            cache: Box::new([(NO_BLOCK, 0); CACHE_SLOTS]),
        }
    }
}

impl BlockSet {
    /// The index of the block holding `key`, added empty if new.
    #[inline]
    fn block(&mut self, key: CellKey) -> usize {
        self.packed_block(packed_block(key))
    }

    /// [`BlockSet::block`] by the block's packed coordinates.
    #[inline]
    fn packed_block(&mut self, packed: u64) -> usize {
        let slot = (packed.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> (64 - CACHE_BITS)) as usize;
        let cached = &mut self.cache[slot];
        if cached.0 == packed {
            return cached.1 as usize;
        }
        let next = self.codes.len() as u32;
        let i = *self.index.entry(packed).or_insert(next);
        if i == next {
            self.codes.push(block_code(unpack_block(packed)));
            self.masks.push(AlignedMask::default());
        }
        *cached = (packed, i);
        i as usize
    }

    #[inline]
    fn set(&mut self, block: usize, bit: usize) {
        // `block` always indexes `masks`: it was pushed when first handed out.
        if let Some(m) = self.masks.get_mut(block) {
            m.0.set(bit);
        }
    }

    #[inline]
    fn insert(&mut self, key: CellKey) {
        let b = self.block(key);
        self.set(b, local_bit(local(key)));
    }
}

impl BlockSink for BlockSet {
    // Always: inlined, the OR is compiled in the walker's AVX2 context (an out-of-line
    // merge, as one build's inliner chose, cost 9 % of a frame's insertion).
    #[inline(always)]
    fn merge(&mut self, packed: u64, bits: &BlockMask) {
        let b = self.packed_block(packed);
        // `b` always indexes `masks`: it was pushed when first handed out.
        if let Some(m) = self.masks.get_mut(b) {
            m.0 |= *bits;
        }
    }
}

#[derive(Debug, Default)]
struct Accum {
    free: BlockSet,
    occupied: BlockSet,
    /// The lowest-indexed failing point seen.
    error: Option<(usize, GridError)>,
}

#[inline]
fn round_f32(p: &Point3) -> Point3 {
    Point3::new(p.x as f32 as f64, p.y as f32 as f64, p.z as f32 as f64)
}

/// Where a ray ends and whether its end is a hit, after `--max-range`.
#[inline]
fn ray_end(origin: &Point3, p: &Point3, opts: &InsertOptions) -> (Point3, bool) {
    let Some(r) = opts.max_range else { return (*p, true) };
    match opts.arith {
        RayArith::OctoMapF32 => {
            // OctoMap: (p - origin).norm() <= maxrange, else origin + direction * (float) maxrange.
            let (o, q) = (round_f32(origin), round_f32(p));
            let d = [(q.x - o.x) as f32, (q.y - o.y) as f32, (q.z - o.z) as f32];
            let len = ((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) as f64).sqrt();
            if len <= r {
                return (*p, true);
            }
            let l = len as f32;
            let rf = r as f32;
            let e = [
                o.x as f32 + d[0] / l * rf,
                o.y as f32 + d[1] / l * rf,
                o.z as f32 + d[2] / l * rf,
            ];
            (Point3::new(e[0] as f64, e[1] as f64, e[2] as f64), false)
        }
        _ => {
            let d = p - origin;
            let len = d.norm();
            if len <= r { (*p, true) } else { (origin + d * (r / len), false) }
        }
    }
}

/// Rays a worker walks before it looks for other work. Small, for balance: a scan's rays
/// differ widely in length (a KITTI frame's first rays, its upper lasers', are the longest:
/// the first eighth of its points crosses 24 k of its 27.6 k blocks), and a worker that took
/// a long chunk last keeps the others waiting. The sets are per thread, not per chunk, so
/// small chunks cost no merging.
const RAY_CHUNK: usize = 1024;

/// A worker pool of `threads` threads (`None` = one per core) for
/// [`compute_scan_update`]: run it inside `pool.install(|| ...)`.
pub fn thread_pool(threads: Option<usize>) -> Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()
        .map_err(|e| Error::InvalidParameter { name: "threads", reason: e.to_string() })
}

/// [`thread_pool`] with the calling thread as one of its `threads`, for a process's one
/// pool (a thread can be in one such pool at a time): with one thread the work runs on the
/// caller and allocates from glibc's main heap, not from a worker thread's arena, which glibc
/// grows by an `mprotect` call at a time (3,701 calls for one KITTI frame, `strace -c`).
/// A caller that is in a pool already gets a pool of its own threads ([`thread_pool`]).
pub fn thread_pool_with_caller(threads: Option<usize>) -> Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .use_current_thread()
        .build()
        .or_else(|_| thread_pool(threads))
}

/// The cells one scan updates: rays from `origin` through `points` (already in the
/// map's frame). Errors when the origin or a point lies outside the grid extent
/// (reporting the lowest such point index). Runs on the current rayon pool.
pub fn compute_scan_update(
    grid: &Grid,
    origin: &Point3,
    points: &[Point3],
    opts: &InsertOptions,
) -> Result<ScanUpdate> {
    Ok(compute_scan_update_and_ends(grid, origin, points, opts)?.0)
}

/// [`compute_scan_update`], and the points the rays went to: `points` itself, or with
/// [`InsertOptions::discretize`] the cell centres (so a caller that needs them, the
/// R-tree's point anchors, does not discretize a second time).
pub(crate) fn compute_scan_update_and_ends<'a>(
    grid: &Grid,
    origin: &Point3,
    points: &'a [Point3],
    opts: &InsertOptions,
) -> Result<(ScanUpdate, std::borrow::Cow<'a, [Point3]>)> {
    if !opts.discretize {
        return Ok((update_to(grid, origin, points, opts)?, points.into()));
    }
    let (ends, from) = discretize_indexed(grid, points, opts.arith);
    // An error names the user's point, not the reduced list's.
    let update = update_to(grid, origin, &ends, opts).map_err(|e| match e {
        Error::PointOutOfExtent { index, source } => {
            Error::PointOutOfExtent { index: from.get(index).copied().unwrap_or(index), source }
        }
        e => e,
    })?;
    Ok((update, ends.into()))
}

/// The update of rays to exactly `points` (no discretization).
fn update_to(
    grid: &Grid,
    origin: &Point3,
    points: &[Point3],
    opts: &InsertOptions,
) -> Result<ScanUpdate> {
    let o = match opts.arith {
        RayArith::OctoMapF32 => round_f32(origin),
        _ => *origin,
    };
    // Without rays the origin only measures `max_range` (in f64): it need not have a key.
    let ray_origin = if opts.rays {
        Some(
            RayOrigin::new(grid, &o, opts.arith)
                .map_err(|source| Error::OriginOutOfExtent { source })?,
        )
    } else {
        None
    };
    let threads = rayon::current_num_threads().max(1);
    let chunk = RAY_CHUNK;
    let per_thread = points.len().div_ceil(threads);
    // The rays of chunk `ci` into `acc`.
    let walk_chunk = |acc: &mut Accum, ci: usize| {
        let from = ci * chunk;
        // A chunk after this set's first failing point cannot fail lower.
        if acc.error.as_ref().is_some_and(|e| e.0 < from) {
            return;
        }
        let pts = &points[from..points.len().min(from + chunk)];
        let Accum { free, occupied, error } = acc;
        // The block the last hit fell into and its index in `occupied`: consecutive points
        // of a scan ring mostly share a block, so most hits skip the set's lookup.
        let mut last_hit = (NO_BLOCK, 0);
        // The walks are made as the walker asks for them; the first failing point ends
        // the chunk's walks (and is reported).
        let walks = pts.iter().enumerate().map_while(|(j, p)| {
            let (end, hit) = ray_end(origin, p, opts);
            let mut step = || -> std::result::Result<Option<RayWalk>, GridError> {
                // A hit's ray ends at its point (`ray_end`): the walk keys the hit cell.
                let (walk, hit_key) = match (ray_origin, hit) {
                    (Some(start), true) => {
                        let (key, walk) = start.walk_to(grid, &end)?;
                        (walk, Some(key))
                    }
                    (Some(start), false) => (start.walk_to(grid, &end)?.1, None),
                    (None, true) => {
                        let q = match opts.arith {
                            RayArith::OctoMapF32 => round_f32(p),
                            _ => *p,
                        };
                        (None, Some(grid.key(&q)?))
                    }
                    (None, false) => (None, None),
                };
                if let Some(key) = hit_key {
                    let packed = packed_block(key);
                    if packed != last_hit.0 {
                        last_hit = (packed, occupied.packed_block(packed));
                    }
                    occupied.set(last_hit.1, local_bit(local(key)));
                }
                Ok(walk)
            };
            match step() {
                Ok(walk) => Some(walk),
                Err(e) => {
                    if error.as_ref().is_none_or(|e| from + j < e.0) {
                        *error = Some((from + j, e));
                    }
                    None
                }
            }
        });
        // The chunk's walks are made first, then walked: the setup's divisions overlap
        // from ray to ray, and the walker refills a lane with a copy.
        let mut made = Vec::with_capacity(pts.len());
        made_walks::collect(&mut made, walks);
        rmap_geom::walk_into_blocks(made.into_iter(), free);
    };
    // A ray of a scan crosses a block or two of its own beyond the ones it shares; hits
    // share blocks far more (a KITTI frame's 124,668 points fall into 5,925 blocks at 0.1 m).
    // What is reserved and not touched costs nothing, except that a big buffer gets huge
    // pages (`alloc`): a set reserved for a block per point had its first 2 MiB resident for
    // the 0.4 MB it used. A set that outgrows its room doubles (a big one by moving pages).
    let new_accum = || Accum {
        free: BlockSet::with_capacity(per_thread * 2),
        occupied: BlockSet::with_capacity(per_thread / 8),
        error: None,
    };
    // One pair of sets per thread, whatever the stealing. Rayon splits the chunks into
    // contiguous runs, so a thread's rays stay neighbours and its set small; a set per
    // piece of work split off (a `fold`) made 23 sets of one frame under load, and
    // handing out chunks in turn made each thread's set span the whole frame (1.4x the
    // blocks to merge).
    let slots: Vec<Mutex<Option<Accum>>> = (0..threads).map(|_| Mutex::new(None)).collect();
    (0..points.len().div_ceil(chunk)).into_par_iter().for_each(|ci| {
        let t = rayon::current_thread_index().unwrap_or(0) % threads;
        // Only thread `t` takes slot `t`: the lock is never contended.
        let mut slot = slots[t].lock().unwrap_or_else(PoisonError::into_inner);
        walk_chunk(slot.get_or_insert_with(new_accum), ci);
    });
    let acc: Vec<Accum> = slots
        .into_iter()
        .filter_map(|m| m.into_inner().unwrap_or_else(PoisonError::into_inner))
        .collect();
    if let Some((index, source)) = acc.iter().filter_map(|a| a.error.clone()).min_by_key(|e| e.0) {
        return Err(Error::PointOutOfExtent { index, source });
    }
    let (free, occupied): (Vec<BlockSet>, Vec<BlockSet>) =
        acc.into_iter().map(|a| (a.free, a.occupied)).unzip();
    Ok(ScanUpdate::from_sets(&free, &occupied))
}

/// The making of a chunk's walks, compiled for AVX2 where the CPU has it (with the ray's
/// setup, `RayOrigin::walk_to`, inlined): 1-2 % fewer instructions of insertion than the
/// baseline compilation (callgrind, `*insert_scan_local*`: the 3DTK scans 619.4 M -> 608.3 M,
/// the KITTI frame 942.0 M -> 936.6 M); the walker itself has its own AVX2 compilation.
mod made_walks {
    #![allow(unsafe_code)] // calling a `#[target_feature]` function once the feature is detected

    use rmap_geom::RayWalk;

    /// `out.extend(walks.flatten())`.
    #[inline]
    pub(super) fn collect(out: &mut Vec<RayWalk>, walks: impl Iterator<Item = Option<RayWalk>>) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { collect_avx2(out, walks) };
        }
        out.extend(walks.flatten());
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn collect_avx2(out: &mut Vec<RayWalk>, walks: impl Iterator<Item = Option<RayWalk>>) {
        out.extend(walks.flatten());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rmap_geom::ray_keys;
    use std::collections::BTreeSet;

    fn reference(
        grid: &Grid,
        o: &Point3,
        pts: &[Point3],
        opts: &InsertOptions,
    ) -> (BTreeSet<CellKey>, BTreeSet<CellKey>) {
        let mut free = BTreeSet::new();
        let mut occ = BTreeSet::new();
        let mut ray = Vec::new();
        for p in pts {
            let (end, hit) = ray_end(o, p, opts);
            if opts.rays {
                ray_keys(grid, o, &end, opts.arith, &mut ray).unwrap();
                free.extend(ray.iter().copied());
            }
            if hit {
                occ.insert(grid.key(p).unwrap());
            }
        }
        let free = free.difference(&occ).copied().collect();
        (free, occ)
    }

    fn cloud(n: usize, seed: u64) -> Vec<Point3> {
        let mut s = seed;
        let mut next = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..n)
            .map(|_| Point3::new(next() * 20.0 - 10.0, next() * 20.0 - 10.0, next() * 4.0 - 2.0))
            .collect()
    }

    #[test]
    fn matches_a_plain_set_reference_and_occupied_wins() {
        let g = Grid::cubic(0.2).unwrap();
        let o = Point3::new(0.1, -0.3, 0.5);
        let pts = cloud(20_000, 7);
        for (opts, u, free, occ) in against_the_reference(&g, &o, &pts) {
            assert_eq!(u.free_len(), free.len());
            assert!(free.is_disjoint(&occ));
            if opts.rays {
                assert!(!free.is_empty());
            } else {
                assert!(free.is_empty());
            }
        }
    }

    #[test]
    fn hits_in_runs_of_one_block_match_the_reference() {
        // Consecutive points in one block (a scan ring's), a block left and met again, runs
        // across a chunk's end: the hits that skip the set's lookup land where they belong.
        let g = Grid::cubic(0.2).unwrap();
        let o = Point3::new(0.1, -0.3, 0.5);
        let mut pts = cloud(3000, 13);
        let block = |p: &Point3| packed_block(g.key(p).unwrap());
        pts.sort_by_key(block);
        let again: Vec<Point3> = pts.iter().step_by(7).copied().collect();
        pts.extend(again);
        assert!(pts.windows(2).filter(|w| block(&w[0]) == block(&w[1])).count() > 2000);
        assert_eq!(against_the_reference(&g, &o, &pts).len(), 3);
    }

    /// The update of `pts` under rays, `--max-range` and `--no-rays`, each checked cell for
    /// cell against [`reference`]: (options, update, free cells, occupied cells).
    fn against_the_reference(
        g: &Grid,
        o: &Point3,
        pts: &[Point3],
    ) -> Vec<(InsertOptions, ScanUpdate, BTreeSet<CellKey>, BTreeSet<CellKey>)> {
        let options = [
            InsertOptions::default(),
            InsertOptions { max_range: Some(6.0), ..Default::default() },
            InsertOptions { rays: false, ..Default::default() },
        ];
        options
            .into_iter()
            .map(|opts| {
                let u = compute_scan_update(g, o, pts, &opts).unwrap();
                let (free, occ) = reference(g, o, pts, &opts);
                assert_eq!(u.free_keys().into_iter().collect::<BTreeSet<_>>(), free, "{opts:?}");
                assert_eq!(u.occupied_keys().into_iter().collect::<BTreeSet<_>>(), occ, "{opts:?}");
                (opts, u, free, occ)
            })
            .collect()
    }

    #[test]
    fn max_range_adds_no_hit_and_cuts_the_ray() {
        let g = Grid::cubic(1.0).unwrap();
        let o = Point3::new(0.5, 0.5, 0.5);
        let opts = InsertOptions { max_range: Some(3.0), ..Default::default() };
        let u = compute_scan_update(&g, &o, &[Point3::new(10.5, 0.5, 0.5)], &opts).unwrap();
        assert_eq!(u.occupied_len(), 0);
        // Cut at x = 3.5: cells 0, 1, 2 free (the cut end's cell 3 excluded).
        assert_eq!(
            u.free_keys(),
            vec![CellKey::new(0, 0, 0), CellKey::new(1, 0, 0), CellKey::new(2, 0, 0)]
        );
    }

    #[test]
    fn independent_of_thread_count() {
        let g = Grid::cubic(0.1).unwrap();
        let o = Point3::origin();
        let pts = cloud(50_000, 3);
        let run =
            |n| {
                rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap().install(|| {
                    compute_scan_update(&g, &o, &pts, &InsertOptions::default()).unwrap()
                })
            };
        let one = run(1);
        assert_eq!(one, run(2));
        assert_eq!(one, run(3));
        // Morton order.
        assert!(one.blocks().windows(2).all(|w| w[0].code < w[1].code));
    }

    #[test]
    fn a_pool_with_the_caller_gives_the_same_update() {
        let g = Grid::cubic(0.1).unwrap();
        let pts = cloud(20_000, 9);
        let opts = InsertOptions::default();
        let want = thread_pool(Some(2))
            .unwrap()
            .install(|| compute_scan_update(&g, &Point3::origin(), &pts, &opts).unwrap());
        std::thread::spawn(move || {
            for n in [1, 2] {
                let pool = thread_pool_with_caller(Some(n)).unwrap();
                assert_eq!(pool.current_num_threads(), n);
                let got = pool
                    .install(|| compute_scan_update(&g, &Point3::origin(), &pts, &opts).unwrap());
                assert_eq!(got, want);
            }
        })
        .join()
        .unwrap();
    }

    #[test]
    fn the_lowest_failing_point_is_named_whatever_the_threads() {
        let g = Grid::cubic(0.1).unwrap();
        let mut pts = cloud(12_000, 11);
        // In chunks taken late (11), early (0) and in between, two in one chunk (3).
        for i in [11_500, 3_100, 3_090, 700, 9_000] {
            pts[i] = Point3::new(0.0, 3e5, 0.0);
        }
        for n in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap();
            let e = pool
                .install(|| {
                    compute_scan_update(&g, &Point3::origin(), &pts, &InsertOptions::default())
                })
                .unwrap_err();
            assert!(matches!(e, Error::PointOutOfExtent { index: 700, .. }), "{n} threads: {e}");
        }
    }

    #[test]
    fn out_of_extent_point_names_its_index() {
        let g = Grid::cubic(0.1).unwrap();
        let mut pts = cloud(10_000, 5);
        pts[7777] = Point3::new(0.0, 2e5, 0.0);
        pts[9000] = Point3::new(f64::NAN, 0.0, 0.0);
        let e = compute_scan_update(&g, &Point3::origin(), &pts, &InsertOptions::default())
            .unwrap_err();
        assert!(matches!(e, Error::PointOutOfExtent { index: 7777, .. }), "{e}");
        let e =
            compute_scan_update(&g, &Point3::new(1e9, 0.0, 0.0), &pts, &InsertOptions::default())
                .unwrap_err();
        assert!(e.to_string().contains("outside the grid extent"), "{e}");
    }
}
