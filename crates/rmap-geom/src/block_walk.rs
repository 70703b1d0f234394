//! Many ray walks at once, their cells gathered block by block.
//!
//! One walk's steps form a chain: each step's comparison waits for the previous step's
//! addition, so a single walk runs at the latency of that chain, not at the processor's
//! throughput. Four independent walks in the lanes of one AVX2 register step together with
//! the same instructions, branch-free: the walk costs about what one lane did. Every lane
//! steps exactly as [`RayWalk::advance`] does (the same `f64` comparisons and additions in
//! the same order), so the cells are identical; the tests compare the two walkers.
//!
//! Cells are handed on per 8³ block: a lane gathers the bits of the block it is in and
//! passes them on when it leaves the block or its walk ends (the AVX-512 walker first ORs the
//! visits of neighbouring rays to a block in a small table, so the [`BlockSink`] sees a block
//! once for many visits).
#![allow(unsafe_code)] // SIMD intrinsics behind runtime detection, and their loads/stores.

use crate::RayWalk;
use crate::block::{BlockMask, LINEAR_TO_BIT, local, local_bit, packed_block};

/// Where [`walk_into_blocks`] puts the cells it walks.
pub trait BlockSink {
    /// OR `bits` (local Morton order) into the block `block` ([`crate::block::packed_block`]
    /// of its cells; [`crate::block::unpack_block`] gives its first cell).
    fn merge(&mut self, block: u64, bits: &BlockMask);
}

/// Walk every ray of `walks`, handing each block's visited cells to `sink` (a block may be
/// handed on several times; the sink ORs). The cells are those of [`RayWalk::advance`],
/// whichever walker runs: eight lanes at once where the processor has AVX-512, four where
/// it has AVX2, one by one elsewhere.
pub fn walk_into_blocks(walks: impl Iterator<Item = RayWalk>, sink: &mut impl BlockSink) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the processor has AVX-512F (checked just above).
            unsafe { avx512::walk(walks, sink) };
            return;
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the processor has AVX2 (checked just above).
            unsafe { avx2::walk(walks, sink) };
            return;
        }
    }
    walk_one_by_one(walks, sink);
}

/// The portable walker, one ray after the other (also the reference of the tests).
pub fn walk_one_by_one(walks: impl Iterator<Item = RayWalk>, sink: &mut impl BlockSink) {
    for mut walk in walks {
        let mut acc = BlockMask::EMPTY;
        let mut in_block = walk.key();
        let mut l = local(in_block);
        let steps = walk.steps();
        loop {
            acc.set(local_bit(l));
            let Some(axis) = walk.advance() else { break };
            l[axis] += steps[axis];
            if !(0..8).contains(&l[axis]) {
                l[axis] &= 7;
                sink.merge(packed_block(in_block), &acc);
                acc = BlockMask::EMPTY;
                in_block = walk.key();
            }
        }
        sink.merge(packed_block(in_block), &acc);
    }
}

/// Rays that start or end this close (in cells) to the extent's edge are walked one by
/// one: a lane's packed key has no room to step outside the extent, so lanes take only
/// walks that cannot reach the edge (a walk ends at most a cell past its end cell).
#[cfg(target_arch = "x86_64")]
const EDGE: i32 = 16;

/// The lanes' walk state in memory, for (re)filling lanes; the loop keeps it in
/// registers. Keys are `packed_cell`s; a step adds the axis's packed ±1.
#[cfg(target_arch = "x86_64")]
struct LaneState<const N: usize> {
    current: [u64; N],
    end: [u64; N],
    step: [[u64; N]; 3],
    t_max: [[f64; N]; 3],
    t_delta: [[f64; N]; 3],
    length: [f64; N],
}

#[cfg(target_arch = "x86_64")]
impl<const N: usize> LaneState<N> {
    /// Every lane parked: no step moves it, none ends it (all `t` equal and zero steps,
    /// an end it never reaches, an infinite length).
    fn parked() -> Self {
        LaneState {
            current: [0; N],
            end: [1; N],
            step: [[0; N]; 3],
            t_max: [[0.0; N]; 3],
            t_delta: [[0.0; N]; 3],
            length: [f64::INFINITY; N],
        }
    }

    fn load(&mut self, lane: usize, w: &RayWalk) {
        use crate::block::{PACKED_AXIS_BITS, packed_cell};
        let key = |k: [i32; 3]| packed_cell(crate::CellKey::new(k[0], k[1], k[2]));
        self.current[lane] = key(w.current);
        self.end[lane] = key(w.end);
        for a in 0..3 {
            self.step[a][lane] = ((w.step[a] as i64) << (a as u32 * PACKED_AXIS_BITS)) as u64;
            self.t_max[a][lane] = w.t_max[a];
            self.t_delta[a][lane] = w.t_delta[a];
        }
        self.length[lane] = w.length;
    }

    /// Park lane `lane` (see [`LaneState::parked`]).
    fn park(&mut self, lane: usize) {
        self.current[lane] = 0;
        self.end[lane] = 1;
        for a in 0..3 {
            self.step[a][lane] = 0;
            self.t_max[a][lane] = 0.0;
            self.t_delta[a][lane] = 0.0;
        }
        self.length[lane] = f64::INFINITY;
    }
}

/// Whether a walk stays well inside the extent (see `EDGE`).
#[cfg(target_arch = "x86_64")]
#[inline]
fn away_from_the_edge(w: &RayWalk) -> bool {
    use crate::{KEY_MAX, KEY_MIN};
    // One unsigned comparison a coordinate, and no early exit: a walk is almost never
    // near the edge.
    let span = (KEY_MAX - KEY_MIN - 2 * EDGE) as u32;
    let inside = |v: i32| (v.wrapping_sub(KEY_MIN + EDGE) as u32) <= span;
    w.current.iter().chain(&w.end).fold(true, |all, &v| all & inside(v))
}

/// The one-by-one walker's sink for the lane walkers' walks near the extent's edge: their
/// blocks in order, handed on at the end.
#[derive(Default)]
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
struct EdgeBlocks(Vec<(u64, BlockMask)>);

impl BlockSink for EdgeBlocks {
    fn merge(&mut self, block: u64, bits: &BlockMask) {
        self.0.push((block, *bits));
    }
}

#[inline(always)]
fn set_linear(acc: &mut BlockMask, linear: u64) {
    acc.set(LINEAR_TO_BIT[(linear & 511) as usize] as usize);
}

#[cfg(target_arch = "x86_64")]
// Lanes index several arrays in step; an index reads better than zipped iterators.
#[allow(clippy::needless_range_loop)]
mod avx2 {
    use std::arch::x86_64::*;

    use super::{BlockSink, set_linear, walk_one_by_one};
    use crate::RayWalk;
    use crate::block::{BlockMask, PACKED_AXIS_BITS, PACKED_BLOCK_MASK, packed_linear};

    const LANES: usize = 4;
    type State = super::LaneState<LANES>;

    #[inline]
    #[target_feature(enable = "avx2")]
    fn ld_u(a: &[u64; LANES]) -> __m256i {
        // SAFETY: `a` is 32 readable bytes; the load is unaligned.
        unsafe { _mm256_loadu_si256(a.as_ptr().cast()) }
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    fn ld_d(a: &[f64; LANES]) -> __m256d {
        // SAFETY: as above.
        unsafe { _mm256_loadu_pd(a.as_ptr()) }
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    fn st_u(a: &mut [u64; LANES], v: __m256i) {
        // SAFETY: `a` is 32 writable bytes; the store is unaligned.
        unsafe { _mm256_storeu_si256(a.as_mut_ptr().cast(), v) }
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    fn st_d(a: &mut [f64; LANES], v: __m256d) {
        // SAFETY: as above.
        unsafe { _mm256_storeu_pd(a.as_mut_ptr(), v) }
    }

    /// Blocks in flight, a ring of slots per lane: a lane writes its cells' bits into its
    /// current slot, and when it leaves the block (or its walk ends) it moves on to its
    /// next slot, branch-free: slot `k` of a lane holds the bits of one block, and the
    /// block is written beside it at every step. A lane's own ring needs no queue and no
    /// shared slot counter: a step costs each lane a store, an add and the bit's OR (the
    /// shared ring it replaces cost a queue entry, a slot select and a counter update).
    /// Every `FLUSH_EVERY` steps the slots lanes have left go to the sink. A lane takes at
    /// most one slot a step (it leaves its block, or its walk ends and the next one starts
    /// in a new slot), so at most `FLUSH_EVERY + 1` of its slots are ever in use.
    const SLOTS: usize = 64;
    const FLUSH_EVERY: u32 = 48;
    const _: () = assert!((FLUSH_EVERY as usize) < SLOTS);

    thread_local! {
        static RING_KEPT: std::cell::Cell<Option<Ring>> = const { std::cell::Cell::new(None) };
    }

    struct Ring {
        /// Lane `l`'s slot `k`: `masks[l][k % SLOTS]`.
        masks: Box<[[BlockMask; SLOTS]; LANES]>,
        /// A cell of the block of each slot (`packed_cell`; the block is its high bits).
        cells: Box<[[u64; SLOTS]; LANES]>,
        /// Each lane's current slot (a count; the slot is this modulo `SLOTS`).
        at: [usize; LANES],
        /// Each lane's first slot not handed on yet.
        flushed: [usize; LANES],
    }

    impl Ring {
        fn new() -> Ring {
            Ring {
                masks: Box::new([[BlockMask::EMPTY; SLOTS]; LANES]),
                cells: Box::new([[0; SLOTS]; LANES]),
                at: [0; LANES],
                flushed: [0; LANES],
            }
        }

        /// Hand on the slots the lanes have left (all but each lane's current one).
        #[inline(always)]
        fn flush(&mut self, sink: &mut impl BlockSink) {
            for lane in 0..LANES {
                for k in self.flushed[lane]..self.at[lane] {
                    let m = &mut self.masks[lane][k % SLOTS];
                    sink.merge(self.cells[lane][k % SLOTS] & PACKED_BLOCK_MASK, m);
                    *m = BlockMask::EMPTY;
                }
                self.flushed[lane] = self.at[lane];
            }
        }

        /// Lane `lane` marks `cell` in its current slot.
        #[inline(always)]
        fn set(&mut self, lane: usize, cell: u64) {
            set_linear(&mut self.masks[lane][self.at[lane] % SLOTS], packed_linear(cell));
        }

        /// Lane `lane`'s current slot is done: its block is `cell`'s.
        #[inline(always)]
        fn close(&mut self, lane: usize, cell: u64) {
            self.cells[lane][self.at[lane] % SLOTS] = cell;
            self.at[lane] += 1;
        }
    }

    /// The four-lane walker. Each step is `RayWalk::advance` on four lanes: the axis with the
    /// smallest `t_max` (a tie goes to the later axis) steps; the walk ends on the end cell
    /// or past the ray's length.
    #[target_feature(enable = "avx2")]
    pub(super) fn walk(walks: impl Iterator<Item = RayWalk>, sink: &mut impl BlockSink) {
        // Walks near the extent's edge go one by one, the rest into the lanes.
        let mut edge = None;
        let mut walks = walks.filter_map(|w| {
            if super::away_from_the_edge(&w) {
                Some(w)
            } else {
                walk_one_by_one(
                    std::iter::once(w),
                    edge.get_or_insert_with(super::EdgeBlocks::default),
                );
                None
            }
        });
        let mut s = State::parked();
        // A thread's ring, kept from call to call (as the AVX-512 walker's buffers): every
        // call ends with all its slots handed on and cleared.
        let mut ring = RING_KEPT.take().unwrap_or_else(Ring::new);
        let mut live = 0u32;
        for lane in 0..LANES {
            let Some(w) = walks.next() else { break };
            s.load(lane, &w);
            ring.set(lane, s.current[lane]);
            live |= 1 << lane;
        }
        let block_mask = _mm256_set1_epi64x(PACKED_BLOCK_MASK as i64);
        let ones = _mm256_castsi256_pd(_mm256_set1_epi64x(-1));
        let (low_x, low_y, low_z) =
            (_mm256_set1_epi64x(0o7), _mm256_set1_epi64x(0o70), _mm256_set1_epi64x(0o700));
        let mut until_flush = FLUSH_EVERY;
        while live != 0 {
            let mut cur = ld_u(&s.current);
            let end = ld_u(&s.end);
            let (sx, sy, sz) = (ld_u(&s.step[0]), ld_u(&s.step[1]), ld_u(&s.step[2]));
            let (mut tx, mut ty, mut tz) =
                (ld_d(&s.t_max[0]), ld_d(&s.t_max[1]), ld_d(&s.t_max[2]));
            let (dx, dy, dz) = (ld_d(&s.t_delta[0]), ld_d(&s.t_delta[1]), ld_d(&s.t_delta[2]));
            let length = ld_d(&s.length);
            let mut at = ring.at;
            let (done, old) = loop {
                // Which axis steps: x if tx < ty and min(tx, ty) < tz, y if not tx < ty and
                // min < tz, z otherwise (RayWalk::advance's selects).
                let xy_is_x = _mm256_cmp_pd::<_CMP_LT_OQ>(tx, ty);
                let t_xy = _mm256_blendv_pd(ty, tx, xy_is_x);
                let on_z = _mm256_cmp_pd::<_CMP_GE_OQ>(t_xy, tz);
                let on_x = _mm256_andnot_pd(on_z, xy_is_x);
                let on_y = _mm256_andnot_pd(_mm256_or_pd(on_z, xy_is_x), ones);
                tx = _mm256_add_pd(tx, _mm256_and_pd(on_x, dx));
                ty = _mm256_add_pd(ty, _mm256_and_pd(on_y, dy));
                tz = _mm256_add_pd(tz, _mm256_and_pd(on_z, dz));
                let old = cur;
                let step = _mm256_or_si256(
                    _mm256_or_si256(
                        _mm256_and_si256(_mm256_castpd_si256(on_x), sx),
                        _mm256_and_si256(_mm256_castpd_si256(on_y), sy),
                    ),
                    _mm256_and_si256(_mm256_castpd_si256(on_z), sz),
                );
                cur = _mm256_add_epi64(cur, step);

                let at_end = _mm256_castsi256_pd(_mm256_cmpeq_epi64(cur, end));
                let dist = _mm256_min_pd(_mm256_min_pd(tx, ty), tz);
                let past = _mm256_cmp_pd::<_CMP_GT_OQ>(dist, length);
                let done = _mm256_movemask_pd(_mm256_or_pd(at_end, past)) as u32;
                if done != 0 {
                    let mut o = [0u64; LANES];
                    st_u(&mut o, old);
                    st_u(&mut s.current, cur);
                    for (a, v) in [tx, ty, tz].into_iter().enumerate() {
                        st_d(&mut s.t_max[a], v);
                    }
                    break (done, o);
                }
                // A lane left its block when its key changed outside the in-block bits.
                let moved = _mm256_and_si256(_mm256_xor_si256(cur, old), block_mask);
                let same = _mm256_cmpeq_epi64(moved, _mm256_setzero_si256());
                let left = !(_mm256_movemask_pd(_mm256_castsi256_pd(same)) as u32);
                // The new cells' in-block linear indices (`block::packed_linear`).
                let linear = _mm256_or_si256(
                    _mm256_or_si256(
                        _mm256_and_si256(cur, low_x),
                        _mm256_and_si256(
                            _mm256_srli_epi64::<{ PACKED_AXIS_BITS as i32 - 3 }>(cur),
                            low_y,
                        ),
                    ),
                    _mm256_and_si256(
                        _mm256_srli_epi64::<{ 2 * PACKED_AXIS_BITS as i32 - 6 }>(cur),
                        low_z,
                    ),
                );
                let mut c = [0u64; LANES];
                st_u(&mut c, linear);
                let mut o = [0u64; LANES];
                st_u(&mut o, old);
                for lane in 0..LANES {
                    // Branch-free: the slot's cell is always written, the slot left only
                    // on leaving the block.
                    ring.cells[lane][at[lane] % SLOTS] = o[lane];
                    at[lane] += (left >> lane & 1) as usize;
                    set_linear(&mut ring.masks[lane][at[lane] % SLOTS], c[lane]);
                }
                until_flush -= 1;
                if until_flush == 0 {
                    ring.at = at;
                    ring.flush(sink);
                    until_flush = FLUSH_EVERY;
                }
            };
            ring.at = at;
            // Some walks ended: close their last slot and refill their lanes; the lanes
            // that went on stepped into a new cell, which is marked as the loop would have.
            for lane in 0..LANES {
                let bit = 1 << lane;
                if done & bit != 0 {
                    ring.close(lane, old[lane]);
                    match walks.next() {
                        Some(w) => s.load(lane, &w),
                        None => {
                            s.park(lane);
                            live &= !bit;
                            continue;
                        }
                    }
                } else if live & bit == 0 {
                    continue;
                } else if (s.current[lane] ^ old[lane]) & PACKED_BLOCK_MASK != 0 {
                    ring.close(lane, old[lane]);
                }
                ring.set(lane, s.current[lane]);
            }
            until_flush -= 1;
            if until_flush == 0 || live == 0 {
                ring.flush(sink);
                until_flush = FLUSH_EVERY;
            }
        }
        // Parked lanes marked their cell in their current slot, which no walk uses.
        for lane in 0..LANES {
            ring.masks[lane][ring.at[lane] % SLOTS] = BlockMask::EMPTY;
        }
        drop(walks);
        RING_KEPT.set(Some(ring));
        if let Some(blocks) = edge {
            for (block, bits) in blocks.0 {
                sink.merge(block, &bits);
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
// Lanes index several arrays in step; an index reads better than zipped iterators.
#[allow(clippy::needless_range_loop)]
mod avx512 {
    //! The AVX2 walker's step on eight lanes, with the lanes' block masks in registers.
    //!
    //! The masks of the eight lanes' current blocks are eight `zmm` registers, transposed:
    //! register `k` holds word `k` of every lane's mask, so a step sets each lane's new cell
    //! with eight vector operations and no memory access. A step that a lane leaves its block
    //! in (or ends its walk in) first copies the eight registers and the lanes' blocks to a
    //! ring of snapshots in memory, unconditionally (a branch on it would be mispredicted:
    //! some lane leaves its block in two steps of three); the sink gets the snapshots'
    //! leaving lanes when the ring is full, through a table that merges a block's visits by
    //! neighbouring rays ([`Coalesced`]). Walks wait in lane form in a buffer, and a lane
    //! whose walk ended takes the next one with expanding loads, without leaving the loop.
    use std::arch::x86_64::*;

    use super::{BlockSink, walk_one_by_one};
    use crate::RayWalk;
    use crate::block::{BlockMask, PACKED_AXIS_BITS, PACKED_BLOCK_MASK};

    const LANES: usize = 8;
    /// Walks in lane form, waiting for a lane: the buffer's length. It is refilled when
    /// fewer than `LANES` wait, to `PENDING - 2 · LANES` walks, so that `at + LANES` stays
    /// within it even when the walks have run out (see `Pending::refill`).
    const PENDING: usize = 80;
    /// Snapshots in the ring; they are handed on when it is full.
    const SNAPSHOTS: usize = 32;

    /// Local Morton bits of a 3-bit coordinate (bits 0, 1, 2 to 0, 3, 6), a lookup table
    /// for `_mm512_permutexvar_epi64`.
    const SPREAD8: [i64; 8] = [0, 1, 8, 9, 64, 65, 72, 73];

    #[inline]
    #[target_feature(enable = "avx512f")]
    fn st_u(a: &mut [u64; LANES], v: __m512i) {
        // SAFETY: `a` is 64 writable bytes; the store is unaligned.
        unsafe { _mm512_storeu_si512(a.as_mut_ptr().cast(), v) }
    }

    /// The lanes' masks and blocks at a step some lane left its block in.
    #[repr(C, align(64))]
    struct Snapshot {
        /// Word `k` of each lane's mask.
        words: [[u64; LANES]; 8],
        /// Each lane's block (`packed_block`).
        blocks: [u64; LANES],
        /// The lanes that left their block.
        leaving: u64,
    }

    /// Walks waiting for a lane, in lane form (keys are `packed_cell`s; a step adds the
    /// axis's packed ±1): `at..len` are waiting. Past the last walk come parked ones.
    struct Pending {
        lanes: super::LaneState<PENDING>,
        /// All ones for a walk, zero for a parked lane.
        live: [u64; PENDING],
        at: usize,
        len: usize,
        /// Whether the walks have run out (the entries past `len` are parked ones).
        exhausted: bool,
    }

    impl Pending {
        fn push(&mut self, w: &RayWalk) {
            let i = self.len % PENDING;
            self.lanes.load(i, w);
            self.live[i] = u64::MAX;
            self.len += 1;
        }

        /// A parked lane: no step moves it and none ends it.
        fn park(&mut self, i: usize) {
            let i = i % PENDING;
            self.lanes.park(i);
            self.live[i] = 0;
        }

        /// Make sure `LANES` entries wait at `at` (walks, or parked lanes once the walks
        /// have run out).
        #[inline(never)]
        fn refill(
            &mut self,
            walks: &mut impl Iterator<Item = RayWalk>,
            edge: &mut Option<super::EdgeBlocks>,
        ) {
            let (at, len) = (self.at, self.len);
            let l = &mut self.lanes;
            for a in [&mut l.current, &mut l.end, &mut self.live] {
                a.copy_within(at..len, 0);
            }
            for a in 0..3 {
                l.step[a].copy_within(at..len, 0);
                l.t_max[a].copy_within(at..len, 0);
                l.t_delta[a].copy_within(at..len, 0);
            }
            l.length.copy_within(at..len, 0);
            self.len = len - at;
            self.at = 0;
            while self.len < PENDING - 2 * LANES {
                let Some(w) = walks.next() else {
                    // At most one more walk ends per lane, and each takes a parked lane:
                    // `at` ends at most `LANES` past `len`.
                    for i in self.len..PENDING {
                        self.park(i);
                    }
                    self.exhausted = true;
                    return;
                };
                if super::away_from_the_edge(&w) {
                    self.push(&w);
                } else {
                    walk_one_by_one(
                        std::iter::once(w),
                        edge.get_or_insert_with(super::EdgeBlocks::default),
                    );
                }
            }
        }
    }

    /// Blocks on their way to the sink, in a direct-mapped table by a hash of the block:
    /// the eight lanes walk neighbouring rays, which pass through the same blocks at about
    /// the same time (a KITTI frame's rays visit a block 3.04 M times at 0.1 m; 256 visits in
    /// a row name 43 blocks on average), so masks are ORed here first and a block goes on
    /// to the sink when another block takes its slot, or at the end.
    struct Coalesced {
        blocks: [u64; COALESCED],
        masks: [AlignedMask; COALESCED],
    }

    /// Slots of [`Coalesced`] (a power of two).
    const COALESCED: usize = 1024;
    /// No block packs to this (packed coordinates use 63 bits).
    const NO_BLOCK: u64 = u64::MAX;

    #[derive(Clone, Copy)]
    #[repr(C, align(64))]
    struct AlignedMask(BlockMask);

    impl Coalesced {
        #[inline]
        #[target_feature(enable = "avx512f")]
        fn add(&mut self, block: u64, words: __m512i, sink: &mut impl BlockSink) {
            let h = (block.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> (64 - COALESCED.trailing_zeros()))
                as usize
                % COALESCED;
            let mask = self.masks[h].0.words_mut().as_mut_ptr().cast();
            if self.blocks[h] == block {
                // SAFETY: `mask` is the slot's 64 bytes, 64-aligned.
                unsafe {
                    _mm512_store_si512(mask, _mm512_or_si512(_mm512_load_si512(mask), words))
                };
            } else {
                if self.blocks[h] != NO_BLOCK {
                    sink.merge(self.blocks[h], &self.masks[h].0);
                }
                self.blocks[h] = block;
                // SAFETY: as above.
                unsafe { _mm512_store_si512(mask, words) };
            }
        }

        fn drain(&mut self, sink: &mut impl BlockSink) {
            for (block, mask) in self.blocks.iter_mut().zip(&self.masks) {
                if *block != NO_BLOCK {
                    sink.merge(*block, &mask.0);
                    *block = NO_BLOCK;
                }
            }
        }
    }

    /// Hand the ring's leaving lanes' masks on (to `coalesced`).
    #[inline(never)]
    #[target_feature(enable = "avx512f")]
    fn flush(ring: &[Snapshot], coalesced: &mut Coalesced, sink: &mut impl BlockSink) {
        // The (snapshot, lane) pairs first, compressed without a branch per snapshot (how
        // many lanes left in a step is close to random).
        let mut pairs = [0u16; SNAPSHOTS * LANES + LANES];
        let mut n = 0;
        let iota = _mm512_set_epi64(7, 6, 5, 4, 3, 2, 1, 0);
        for (i, s) in ring.iter().enumerate().take(SNAPSHOTS) {
            let ids = _mm512_or_si512(iota, _mm512_set1_epi64((i * LANES) as i64));
            let at = n % (SNAPSHOTS * LANES);
            let leaving = s.leaving as __mmask8;
            // SAFETY: `LANES` entries from `at < SNAPSHOTS * LANES`, inside `pairs`.
            unsafe {
                _mm512_mask_cvtepi64_storeu_epi16(
                    pairs.as_mut_ptr().add(at).cast(),
                    0xff,
                    _mm512_maskz_compress_epi64(leaving, ids),
                )
            };
            n += leaving.count_ones() as usize;
        }
        for &pair in &pairs[..n.min(SNAPSHOTS * LANES)] {
            let (s, lane) = (&ring[pair as usize / LANES % SNAPSHOTS], pair as usize % LANES);
            let w = |k: usize| s.words[k][lane] as i64;
            let words = _mm512_set_epi64(w(7), w(6), w(5), w(4), w(3), w(2), w(1), w(0));
            coalesced.add(s.blocks[lane], words, sink);
        }
    }

    /// The lanes' walks and masks. Keys are `packed_cell`s; a step adds the axis's packed ±1.
    struct Lanes {
        /// The cell each lane steps into next (its walk's first cell after taking a walk).
        fresh: __m512i,
        end: __m512i,
        step: [__m512i; 3],
        t_max: [__m512d; 3],
        t_delta: [__m512d; 3],
        length: __m512d,
        /// Word `k` of each lane's mask of its block.
        words: [__m512i; 8],
        /// The lanes that walk (not parked).
        live: __mmask8,
        /// The lanes whose `fresh` cell starts a new mask.
        leaving: __mmask8,
    }

    impl Lanes {
        /// Lanes `done` take the next walks (parked lanes once the walks have run out).
        #[inline]
        #[target_feature(enable = "avx512f")]
        fn take(&mut self, p: &mut Pending, done: __mmask8) {
            // `p.at <= PENDING - LANES` already (see `Pending::refill`); the `min` makes
            // the loads below safe whatever.
            let at = p.at.min(PENDING - LANES);
            // SAFETY: `at + LANES <= PENDING`: each load reads at most `LANES` entries
            // inside its array.
            unsafe {
                let u = |a: &[u64; PENDING], v| {
                    _mm512_mask_expandloadu_epi64(v, done, a.as_ptr().add(at).cast())
                };
                let d =
                    |a: &[f64; PENDING], v| _mm512_mask_expandloadu_pd(v, done, a.as_ptr().add(at));
                self.fresh = u(&p.lanes.current, self.fresh);
                self.end = u(&p.lanes.end, self.end);
                for a in 0..3 {
                    self.step[a] = u(&p.lanes.step[a], self.step[a]);
                    self.t_max[a] = d(&p.lanes.t_max[a], self.t_max[a]);
                    self.t_delta[a] = d(&p.lanes.t_delta[a], self.t_delta[a]);
                }
                self.length = d(&p.lanes.length, self.length);
                let lives = u(&p.live, _mm512_setzero_si512());
                self.live = (self.live & !done) | _mm512_test_epi64_mask(lives, lives);
            }
            p.at += done.count_ones() as usize;
        }
    }

    /// Step the lanes until the ring is full, all walks are over, or walks ended and too
    /// few wait in `p` (then returns those lanes, which have not taken a walk yet). No call
    /// in here, and the lanes in local variables: they stay in registers.
    #[inline(never)]
    #[target_feature(enable = "avx512f")]
    fn run(
        lanes: &mut Lanes,
        p: &mut Pending,
        ring: &mut [Snapshot; SNAPSHOTS],
        snapped: &mut usize,
    ) -> __mmask8 {
        let block_mask = _mm512_set1_epi64(PACKED_BLOCK_MASK as i64);
        let seven = _mm512_set1_epi64(7);
        let [s0, s1, s2, s3, s4, s5, s6, s7] = SPREAD8;
        let spread = _mm512_set_epi64(s7, s6, s5, s4, s3, s2, s1, s0);
        let one = _mm512_set1_epi64(1);
        let Lanes {
            mut fresh,
            mut end,
            step: [mut sx, mut sy, mut sz],
            t_max: [mut tx, mut ty, mut tz],
            t_delta: [mut dx, mut dy, mut dz],
            mut length,
            mut words,
            mut live,
            mut leaving,
        } = *lanes;
        let mut waiting = 0;
        while live != 0 && *snapped < SNAPSHOTS {
            // Each lane's new cell: its local Morton bit, set in word `bit / 64` of its
            // mask; the lanes that left their block start a new mask.
            let bit = _mm512_or_si512(
                _mm512_or_si512(
                    _mm512_permutexvar_epi64(_mm512_and_si512(fresh, seven), spread),
                    _mm512_slli_epi64::<1>(_mm512_permutexvar_epi64(
                        _mm512_srli_epi64::<{ PACKED_AXIS_BITS }>(fresh),
                        spread,
                    )),
                ),
                _mm512_slli_epi64::<2>(_mm512_permutexvar_epi64(
                    _mm512_srli_epi64::<{ 2 * PACKED_AXIS_BITS }>(fresh),
                    spread,
                )),
            );
            let keep = _mm512_maskz_mov_epi64(!leaving, _mm512_set1_epi64(-1));
            for (k, w) in words.iter_mut().enumerate() {
                // The shift is the bit's place in word `k`, or 64 or more (giving 0) when
                // the bit is in another word.
                let one_hot = _mm512_sllv_epi64(
                    one,
                    _mm512_xor_si512(bit, _mm512_set1_epi64((k as i64) << 6)),
                );
                // w & keep | one_hot
                *w = _mm512_ternarylogic_epi64::<0xEA>(*w, keep, one_hot);
            }
            let cur = fresh;

            // RayWalk::advance on eight lanes.
            let xy_is_x = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(tx, ty);
            let t_xy = _mm512_mask_blend_pd(xy_is_x, ty, tx);
            let on_z = _mm512_cmp_pd_mask::<_CMP_GE_OQ>(t_xy, tz);
            let on_x = !on_z & xy_is_x;
            let on_y = !(on_z | xy_is_x);
            tx = _mm512_mask_add_pd(tx, on_x, tx, dx);
            ty = _mm512_mask_add_pd(ty, on_y, ty, dy);
            tz = _mm512_mask_add_pd(tz, on_z, tz, dz);
            let step = _mm512_mask_mov_epi64(_mm512_mask_mov_epi64(sz, on_x, sx), on_y, sy);
            fresh = _mm512_add_epi64(cur, step);
            let at_end = _mm512_cmpeq_epi64_mask(fresh, end);
            let dist = _mm512_min_pd(_mm512_min_pd(tx, ty), tz);
            let past = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(dist, length);
            let done = at_end | past;
            // A lane left its block when its key changed outside the in-block bits.
            let moved = _mm512_and_si512(_mm512_xor_si512(fresh, cur), block_mask);
            leaving = _mm512_test_epi64_mask(moved, moved) | done;

            // The masks as they were, and the blocks, for the lanes leaving (kept only when
            // some lane leaves: the next step writes the same snapshot otherwise).
            let s = &mut ring[*snapped % SNAPSHOTS];
            for (k, w) in words.iter().enumerate() {
                st_u(&mut s.words[k], *w);
            }
            st_u(&mut s.blocks, _mm512_and_si512(cur, block_mask));
            s.leaving = leaving as u64;
            *snapped += (leaving != 0) as usize;

            if done != 0 {
                if !p.exhausted && p.at + LANES > p.len {
                    waiting = done;
                    break;
                }
                // The lanes whose walk ended take the next ones.
                let at = p.at.min(PENDING - LANES);
                // SAFETY: as in `Lanes::take`.
                unsafe {
                    let u = |a: &[u64; PENDING], v| {
                        _mm512_mask_expandloadu_epi64(v, done, a.as_ptr().add(at).cast())
                    };
                    let d = |a: &[f64; PENDING], v| {
                        _mm512_mask_expandloadu_pd(v, done, a.as_ptr().add(at))
                    };
                    fresh = u(&p.lanes.current, fresh);
                    end = u(&p.lanes.end, end);
                    sx = u(&p.lanes.step[0], sx);
                    sy = u(&p.lanes.step[1], sy);
                    sz = u(&p.lanes.step[2], sz);
                    tx = d(&p.lanes.t_max[0], tx);
                    ty = d(&p.lanes.t_max[1], ty);
                    tz = d(&p.lanes.t_max[2], tz);
                    dx = d(&p.lanes.t_delta[0], dx);
                    dy = d(&p.lanes.t_delta[1], dy);
                    dz = d(&p.lanes.t_delta[2], dz);
                    length = d(&p.lanes.length, length);
                    let lives = u(&p.live, _mm512_setzero_si512());
                    live = (live & !done) | _mm512_test_epi64_mask(lives, lives);
                }
                p.at += done.count_ones() as usize;
            }
        }
        *lanes = Lanes {
            fresh,
            end,
            step: [sx, sy, sz],
            t_max: [tx, ty, tz],
            t_delta: [dx, dy, dz],
            length,
            words,
            live,
            leaving,
        };
        waiting
    }

    /// The eight-lane walker (see the AVX2 walker for the step).
    #[target_feature(enable = "avx512f")]
    pub(super) fn walk(mut walks: impl Iterator<Item = RayWalk>, sink: &mut impl BlockSink) {
        let mut edge = None;
        let Scratch { pending: mut p, mut ring, mut coalesced } =
            SCRATCH.take().unwrap_or_else(Scratch::new);
        // What the last call left: its walks all taken and the table drained (every slot
        // empty); the lane arrays past `len` and the snapshots are written before they are read.
        (p.at, p.len, p.exhausted) = (0, 0, false);
        let mut snapped = 0usize;
        let (zero, zd) = (_mm512_setzero_si512(), _mm512_setzero_pd());
        // Every lane parked, then each takes a walk.
        let mut lanes = Lanes {
            fresh: zero,
            end: zero,
            step: [zero; 3],
            t_max: [zd; 3],
            t_delta: [zd; 3],
            length: zd,
            words: [zero; 8],
            live: 0,
            leaving: 0xff,
        };
        let mut waiting: __mmask8 = 0xff;
        loop {
            if waiting != 0 {
                if !p.exhausted && p.at + LANES > p.len {
                    p.refill(&mut walks, &mut edge);
                }
                lanes.take(&mut p, waiting);
            }
            if snapped == SNAPSHOTS || lanes.live == 0 {
                flush(&ring[..snapped], &mut coalesced, sink);
                snapped = 0;
                if lanes.live == 0 {
                    break;
                }
            }
            waiting = run(&mut lanes, &mut p, &mut ring, &mut snapped);
        }
        coalesced.drain(sink);
        SCRATCH.set(Some(Scratch { pending: p, ring, coalesced }));
        if let Some(blocks) = edge {
            for (block, bits) in blocks.0 {
                sink.merge(block, &bits);
            }
        }
    }

    /// A thread's buffers for [`walk`], kept from call to call: `rmap insert` walks a scan in
    /// calls of 1024 rays, and making them anew each time (98 KB, the table built on the
    /// stack and copied) was about 3 % of a KITTI frame's one-thread insertion at 0.1 m.
    struct Scratch {
        pending: Box<Pending>,
        ring: Box<[Snapshot; SNAPSHOTS]>,
        coalesced: Box<Coalesced>,
    }

    thread_local! {
        static SCRATCH: std::cell::Cell<Option<Scratch>> = const { std::cell::Cell::new(None) };
    }

    impl Scratch {
        fn new() -> Self {
            Scratch {
                pending: Box::new(Pending {
                    lanes: super::LaneState::parked(),
                    live: [0; PENDING],
                    at: 0,
                    len: 0,
                    exhausted: false,
                }),
                ring: Box::new(std::array::from_fn(|_| Snapshot {
                    words: [[0; LANES]; 8],
                    blocks: [0; LANES],
                    leaving: 0,
                })),
                coalesced: Box::new(Coalesced {
                    blocks: [NO_BLOCK; COALESCED],
                    masks: [AlignedMask(BlockMask::EMPTY); COALESCED],
                }),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::block::{block_code, unpack_block};
    use crate::{Grid, Point3, RayArith};
    use std::collections::BTreeMap;

    #[derive(Default)]
    struct Blocks(BTreeMap<u64, BlockMask>);

    impl BlockSink for Blocks {
        fn merge(&mut self, block: u64, bits: &BlockMask) {
            *self.0.entry(block_code(unpack_block(block))).or_default() |= *bits;
        }
    }

    fn walks<'a>(
        g: &'a Grid,
        o: Point3,
        pts: &'a [Point3],
        arith: RayArith,
    ) -> impl Iterator<Item = RayWalk> + 'a {
        pts.iter().filter_map(move |p| RayWalk::new(g, &o, p, arith).unwrap())
    }

    /// What every lane walker this processor runs makes of the walks `make` gives: the
    /// dispatching entry point and each kernel on its own (AVX2 is tested on an AVX-512
    /// machine too).
    fn lane_walkers(make: impl Fn() -> Vec<RayWalk>) -> Vec<(&'static str, Blocks)> {
        let mut out = Vec::new();
        let mut b = Blocks::default();
        walk_into_blocks(make().into_iter(), &mut b);
        out.push(("walk_into_blocks", b));
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                let mut b = Blocks::default();
                // SAFETY: the processor has AVX2.
                unsafe { avx2::walk(make().into_iter(), &mut b) };
                out.push(("avx2", b));
            }
            if std::arch::is_x86_feature_detected!("avx512f") {
                let mut b = Blocks::default();
                // SAFETY: the processor has AVX-512F.
                unsafe { avx512::walk(make().into_iter(), &mut b) };
                out.push(("avx512", b));
            }
        }
        out
    }

    fn cloud(n: usize, seed: u64, scale: f64) -> Vec<Point3> {
        let mut s = seed;
        let mut next = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        (0..n).map(|_| Point3::new(next() * scale, next() * scale, next() * scale * 0.2)).collect()
    }

    #[test]
    fn lanes_visit_exactly_the_cells_of_the_one_by_one_walk() {
        for (res, arith, n) in [
            (0.1, RayArith::OctoMapF32, 5001),
            (0.37, RayArith::F64, 3),
            (0.05, RayArith::F64, 2000),
            (1.0, RayArith::OctoMapF32, 1),
            (0.02, RayArith::OctoMapF32, 3000),
        ] {
            let g = Grid::cubic(res).unwrap();
            let o = Point3::new(0.03, -0.21, 1.7);
            let mut pts = cloud(n, 11, 60.0);
            // Axis-aligned rays and rays through cell corners, where ties decide.
            pts.extend([
                Point3::new(5.0, -0.21, 1.7),
                Point3::new(0.03, -7.0, 1.7),
                Point3::new(0.03, -0.21, -3.0),
                Point3::new(2.03, 1.79, 3.7),
                o,
            ]);
            let mut one = Blocks::default();
            walk_one_by_one(walks(&g, o, &pts, arith), &mut one);
            assert!(!one.0.is_empty());
            for (name, lanes) in lane_walkers(|| walks(&g, o, &pts, arith).collect()) {
                assert_eq!(lanes.0, one.0, "{name}: res {res} {arith:?}");
            }
        }
    }

    #[test]
    fn rays_at_the_edge_of_the_extent_are_walked_alike() {
        // At 0.1 m the extent ends near 104857.6 m: these rays start or end within a few
        // cells of it (the lanes hand them to the one-by-one walker), mixed with others.
        let g = Grid::cubic(0.1).unwrap();
        let o = Point3::new(104_847.03, -104_847.91, 0.2);
        let mut pts = cloud(60, 3, 18.0).into_iter().map(|p| o + p.coords).collect::<Vec<_>>();
        pts.extend([
            Point3::new(104_857.55, -104_857.55, 0.2),
            Point3::new(104_840.0, -104_857.58, 3.0),
        ]);
        let pts: Vec<Point3> = pts.into_iter().filter(|p| g.key(p).is_ok()).collect();
        assert_eq!(pts.len(), 62);
        for o in [o, Point3::new(104_857.52, -104_850.0, -0.3)] {
            let mut one = Blocks::default();
            walk_one_by_one(walks(&g, o, &pts, RayArith::F64), &mut one);
            assert!(!one.0.is_empty());
            for (name, lanes) in lane_walkers(|| walks(&g, o, &pts, RayArith::F64).collect()) {
                assert_eq!(lanes.0, one.0, "{name}");
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn walks_within_edge_cells_of_the_extent_are_kept_from_the_lanes() {
        use crate::{KEY_MAX, KEY_MIN};
        let walk = |v: i32, at_end: bool| {
            let (mut current, mut end) = ([0, 5, -7], [3, 1, 2]);
            if at_end {
                end[2] = v
            } else {
                current[1] = v
            }
            RayWalk { current, end, step: [1; 3], t_max: [0.5; 3], t_delta: [1.0; 3], length: 9.0 }
        };
        for at_end in [false, true] {
            for (v, inside) in [
                (KEY_MIN, false),
                (KEY_MIN + EDGE - 1, false),
                (KEY_MIN + EDGE, true),
                (0, true),
                (KEY_MAX - EDGE, true),
                (KEY_MAX - EDGE + 1, false),
                (KEY_MAX, false),
                (i32::MAX, false),
                (i32::MIN, false),
            ] {
                assert_eq!(away_from_the_edge(&walk(v, at_end)), inside, "{v} (end: {at_end})");
            }
        }
    }

    #[test]
    fn one_by_one_visits_the_cells_of_ray_keys() {
        let g = Grid::cubic(0.2).unwrap();
        let o = Point3::new(0.5, 0.1, -0.3);
        let pts = cloud(300, 5, 30.0);
        let mut one = Blocks::default();
        walk_one_by_one(walks(&g, o, &pts, RayArith::F64), &mut one);
        let mut reference = Blocks::default();
        let mut ray = Vec::new();
        for p in &pts {
            crate::ray_keys(&g, &o, p, RayArith::F64, &mut ray).unwrap();
            for k in &ray {
                reference.merge(packed_block(*k), &BlockMask::single(local_bit(local(*k))));
            }
        }
        assert_eq!(one.0, reference.0);
    }
}
