//! The brick update and build compiled for x86-64-v3's AVX2, BMI1 and `popcnt`, chosen at run
//! time (as the hash table's kernel is): a block's masks are walked with `tzcnt` and counted
//! with `popcnt`, and a block's 8 values fit one vector register. The same source as the
//! portable compilation; a property test compares the two word for word.
#![cfg(target_arch = "x86_64")]
#![allow(unsafe_code)] // calling a `#[target_feature]` function once the features are detected

use super::build::{BuiltBlock, LoadedValues, build_loaded};
use super::change::BlockChange;
use super::update::{BrickUpdate, apply_brick_portable};
use super::{BlockMask, Brick, Node};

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
