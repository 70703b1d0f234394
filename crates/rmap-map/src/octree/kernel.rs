//! The brick update and build compiled for x86-64-v3's AVX2, BMI1 and `popcnt`, chosen at run
//! time (as the hash table's kernel is): a block's masks are walked with `tzcnt` and counted
//! with `popcnt`, and a block's 8 values fit one vector register. The same source as the
//! portable compilation; a property test compares the two word for word.
#![cfg(target_arch = "x86_64")]
#![allow(unsafe_code)] // calling a `#[target_feature]` function once the features are detected

use super::build::{BuiltBlock, LoadedValues, build_loaded};
use super::change::BlockChange;
use super::runs::brick_block_with;
use super::update::{BrickUpdate, apply_brick_portable};
use super::{BLOCK_CELLS, BlockMask, Brick, Node};

/// Proof that the CPU has the features: only [`V3::detect`] makes one.
#[derive(Debug, Clone, Copy)]
pub(super) struct V3(());

impl V3 {
    /// `Some` where the CPU has the features (std caches the query: an atomic load).
    #[inline]
    pub(super) fn detect() -> Option<V3> {
        let v3 = std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("bmi1")
            && std::arch::is_x86_feature_detected!("popcnt");
        v3.then_some(V3(()))
    }

    /// [`super::update::apply_brick`] in this compilation.
    #[inline]
    pub(super) fn apply_brick(
        self,
        brick: &mut Brick,
        change: &impl BlockChange,
        fill: Option<Node>,
        threshold: f32,
    ) -> BrickUpdate {
        // SAFETY: a `V3` exists only where `detect` found the features.
        unsafe { apply_brick_v3(brick, change, fill, threshold) }
    }

    /// [`super::runs::brick_block`] in this compilation, 8 leaves gathered at once.
    #[inline]
    pub(super) fn brick_block(
        self,
        brick: &Brick,
        values: &mut [f32; BLOCK_CELLS],
    ) -> (BlockMask, usize) {
        // SAFETY: a `V3` exists only where `detect` found the features.
        unsafe { brick_block_v3(brick, values) }
    }

    /// [`build_loaded`] in this compilation (a map file's load).
    #[inline]
    pub(super) fn build(
        self,
        known: &BlockMask,
        values: LoadedValues,
        threshold: f32,
    ) -> BuiltBlock {
        // SAFETY: a `V3` exists only where `detect` found the features.
        unsafe { build_v3(known, values, threshold) }
    }
}

/// Per mask byte, the indices of its set bits in order (then zeros): the permutation that
/// gathers 8 lanes' known ones to the front.
static GATHER: [[u32; 8]; 256] = {
    let mut t = [[0u32; 8]; 256];
    let mut b = 0;
    while b < 256 {
        let (mut k, mut n) = (0, 0);
        while k < 8 {
            if b >> k & 1 == 1 {
                t[b][n] = k as u32;
                n += 1;
            }
            k += 1;
        }
        b += 1;
    }
    t
};

/// [`super::runs::compact_leaves`] as one compare, one mask and one permutation of 8 lanes.
#[target_feature(enable = "avx2,bmi1,popcnt")]
fn compact_leaves_avx2(
    leaves: [f32; 8],
    values: &mut [f32; BLOCK_CELLS],
    n: usize,
) -> (u64, usize) {
    use std::arch::x86_64::{
        _CMP_ORD_Q, _mm256_cmp_ps, _mm256_loadu_ps, _mm256_loadu_si256, _mm256_movemask_ps,
        _mm256_permutevar8x32_ps, _mm256_storeu_ps,
    };
    // `n` is at most BLOCK_CELLS − 8 (it counts the cells before these 8): the slice holds 8.
    let out = &mut values[n..n + 8];
    // SAFETY: AVX2 is enabled; the loads read 8 lanes of `leaves` and of a table row, the
    // store writes the 8 of `out`.
    unsafe {
        let v = _mm256_loadu_ps(leaves.as_ptr());
        let byte = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_ORD_Q>(v, v)) as u32;
        let order = _mm256_loadu_si256(GATHER[byte as usize].as_ptr().cast());
        _mm256_storeu_ps(out.as_mut_ptr(), _mm256_permutevar8x32_ps(v, order));
        (u64::from(byte), byte.count_ones() as usize)
    }
}

#[target_feature(enable = "avx2,bmi1,popcnt")]
fn brick_block_v3(brick: &Brick, values: &mut [f32; BLOCK_CELLS]) -> (BlockMask, usize) {
    // The closure inherits this function's features: the call needs no `unsafe`.
    brick_block_with(brick, values, |l, v, n| compact_leaves_avx2(l, v, n))
}

#[target_feature(enable = "avx2,bmi1,popcnt")]
fn apply_brick_v3(
    brick: &mut Brick,
    change: &impl BlockChange,
    fill: Option<Node>,
    threshold: f32,
) -> BrickUpdate {
    apply_brick_portable(brick, change, fill, threshold)
}

#[target_feature(enable = "avx2,bmi1,popcnt")]
fn build_v3(known: &BlockMask, values: LoadedValues, threshold: f32) -> BuiltBlock {
    build_loaded(known, values, threshold)
}
