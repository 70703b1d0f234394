//! [`apply_block`] compiled three ways, chosen at run time: as is, for any x86-64 (whose
//! baseline has no `popcnt`, so `count_ones` is a dozen instructions); with `popcnt`; and
//! for x86-64-v3 (AVX2, BMI1/2, `popcnt`), where a known block's values make room for its new
//! cells and its touched cells are updated in one pass, 8 lanes at a time.
//!
//! Why the AVX2 update: a later scan's cells mostly fall in blocks known already, where the
//! portable update visits each touched cell on its own (its rank among the known cells, its
//! update picked, its value clamped: about 30 instructions), and values moved up for the
//! block's new cells one by one. Three KITTI frames at 0.1 m spent 309 M instructions in the
//! store update with `popcnt`, 162 M in this compilation (callgrind, `--toggle-collect`
//! `*apply_scan*`); its CPU time fell by a fifth (docs/PERFORMANCE.md).
#![allow(unsafe_code)] // calling `#[target_feature]` functions once the features are detected

use super::{BlockMask, Update, UpdateBlock, apply_block};

/// Which compilation of [`apply_block`] runs. Only [`Kernel::detect`] makes one that asks for
/// a feature, so holding it proves the CPU has it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Kernel(Level);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Level {
    Portable,
    Popcnt,
    /// AVX2, BMI1, BMI2 and `popcnt`, on a CPU whose `pext` is fast.
    V3,
}

impl Kernel {
    /// The portable compilation, whatever the CPU (the fallback, and the tests' reference).
    #[cfg_attr(not(test), allow(dead_code))]
    pub(super) const PORTABLE: Kernel = Kernel(Level::Portable);

    /// The fastest compilation this CPU runs (found once per process).
    #[inline]
    pub(super) fn detect() -> Kernel {
        static DETECTED: std::sync::OnceLock<Kernel> = std::sync::OnceLock::new();
        *DETECTED.get_or_init(|| Kernel(detect_level()))
    }

    /// Every compilation this CPU runs, the portable one first (for the tests): the AVX2
    /// one wherever the features are, also where `detect` passes it over for a slow `pext`.
    #[cfg(test)]
    pub(super) fn all_detected() -> Vec<Kernel> {
        [Level::Portable, Level::Popcnt, Level::V3]
            .into_iter()
            .filter(|&l| match l {
                Level::Portable => true,
                Level::Popcnt => has_popcnt(),
                Level::V3 => has_v3_features(),
            })
            .map(Kernel)
            .collect()
    }

    /// `apply_block(...)` in this compilation.
    #[inline(always)]
    pub(super) fn apply(
        self,
        values: &mut [f32],
        known: &BlockMask,
        ub: &UpdateBlock,
        hit: &Update,
        miss: &Update,
        threshold: f32,
    ) -> isize {
        match self.0 {
            Level::Portable => apply_block(values, known, ub, hit, miss, threshold),
            // SAFETY: a `Kernel` other than the portable one comes from `detect_level`, which
            // found the CPU has the features of its compilation.
            #[cfg(target_arch = "x86_64")]
            Level::Popcnt => unsafe { apply_popcnt(values, known, ub, hit, miss, threshold) },
            #[cfg(target_arch = "x86_64")]
            Level::V3 => unsafe { apply_v3(values, known, ub, hit, miss, threshold) },
            #[cfg(not(target_arch = "x86_64"))]
            _ => apply_block(values, known, ub, hit, miss, threshold),
        }
    }
}

#[cfg(target_arch = "x86_64")]
fn has_popcnt() -> bool {
    std::arch::is_x86_feature_detected!("popcnt")
}

#[cfg(not(target_arch = "x86_64"))]
fn has_popcnt() -> bool {
    false
}

/// Whether the CPU has the features of the x86-64-v3 compilation (AVX2, BMI1/2, `popcnt`).
fn has_v3_features() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("bmi1")
            && std::arch::is_x86_feature_detected!("bmi2")
            && has_popcnt()
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

fn detect_level() -> Level {
    #[cfg(target_arch = "x86_64")]
    if has_v3_features() && pext_is_fast() {
        return Level::V3;
    }
    if has_popcnt() { Level::Popcnt } else { Level::Portable }
}

/// Whether `pext` is a single fast instruction: not on AMD's Zen 1 and 2 (family 17h, and
/// Hygon's 18h), which run it in microcode at hundreds of cycles for a full mask.
#[cfg(target_arch = "x86_64")]
fn pext_is_fast() -> bool {
    use std::arch::x86_64::__cpuid;
    let vendor = __cpuid(0);
    let amd = matches!(
        (vendor.ebx, vendor.edx, vendor.ecx),
        // "AuthenticAMD" and "HygonGenuine", as CPUID returns them.
        (0x6874_7541, 0x6974_6e65, 0x444d_4163) | (0x6f67_7948, 0x6e65_476e, 0x656e_6975)
    );
    let eax = __cpuid(1).eax;
    let base = eax >> 8 & 0xf;
    let family = if base == 0xf { base + (eax >> 20 & 0xff) } else { base };
    !amd || family >= 0x19
}

/// [`apply_block`] (inlined whole) with `popcnt`: `count_ones` is one instruction.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "popcnt")]
fn apply_popcnt(
    values: &mut [f32],
    known: &BlockMask,
    ub: &UpdateBlock,
    hit: &Update,
    miss: &Update,
    threshold: f32,
) -> isize {
    apply_block(values, known, ub, hit, miss, threshold)
}

/// Per byte of a mask, for each lane whose bit is set, its rank among the set bits: the
/// permutation that spreads a run's first values out to the lanes of its known cells.
#[cfg(target_arch = "x86_64")]
static SPREAD: [[u32; 8]; 256] = {
    let mut t = [[0u32; 8]; 256];
    let mut b = 0;
    while b < 256 {
        let (mut lane, mut rank) = (0, 0);
        while lane < 8 {
            if b >> lane & 1 == 1 {
                t[b][lane] = rank;
                rank += 1;
            }
            lane += 1;
        }
        b += 1;
    }
    t
};

/// [`apply_block`] in one pass over the block's values, 8 at a time, from the last down.
///
/// `pext` gathers, at each known cell of the block after the update, whether it was known
/// before, whether the scan touches it and whether it holds an endpoint: bit `r` of each
/// gathered mask is about value `r`. A run of 8 values takes the old values that belong in
/// it from wherever they lie now (one masked load and one permutation, [`SPREAD`]; NaN at
/// the cells new to the block: [`super::spread`] in place, as the values only move up),
/// computes both updates in every lane (the same f32 operations as [`Update::apply`]), and
/// keeps each touched lane's. A new block's values are written as the other compilations
/// write them ([`super::fill_new_block`]: a word of one update is a fill).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,bmi1,bmi2,popcnt")]
fn apply_v3(
    values: &mut [f32],
    known: &BlockMask,
    ub: &UpdateBlock,
    hit: &Update,
    miss: &Update,
    threshold: f32,
) -> isize {
    use std::arch::x86_64::*;

    if known.is_empty() {
        return super::fill_new_block(values, ub, hit, miss, threshold);
    }
    const WORDS: usize = super::BLOCK_CELLS / 64;
    let after = *known | ub.free | ub.occupied;
    // One word more than a block's: a word's gathered bits may spill into the next.
    let (mut was, mut touched, mut occupied) =
        ([0u64; WORDS + 1], [0u64; WORDS + 1], [0u64; WORDS + 1]);
    let mut n = 0usize;
    for (w, &k) in after.words().iter().enumerate() {
        let o = ub.occupied.words()[w];
        let bits = [known.words()[w], ub.free.words()[w] | o, o].map(|m| _pext_u64(m, k));
        let (i, s) = (n / 64, n % 64);
        for (gathered, b) in [&mut was, &mut touched, &mut occupied].into_iter().zip(bits) {
            gathered[i] |= b << s;
            if s != 0 {
                gathered[i + 1] |= b >> (64 - s);
            }
        }
        n += k.count_ones() as usize;
    }
    debug_assert_eq!(values.len(), n, "a block's slot holds its known cells");
    let Some(values) = values.get_mut(..n) else { return 0 };

    let splat =
        |u: &Update| (_mm256_set1_ps(u.delta), _mm256_set1_ps(u.min), _mm256_set1_ps(u.max));
    let (hit, miss) = (splat(hit), splat(miss));
    // `Update::apply`: add, then the upper bound, then the lower (NaN compares false in both).
    let apply = |v: __m256, (delta, min, max): (__m256, __m256, __m256)| {
        let v = _mm256_add_ps(v, delta);
        let v = _mm256_blendv_ps(v, max, _mm256_cmp_ps::<_CMP_GT_OQ>(v, max));
        _mm256_blendv_ps(v, min, _mm256_cmp_ps::<_CMP_LT_OQ>(v, min))
    };
    let threshold = _mm256_set1_ps(threshold);
    let at_least = |v: __m256| {
        _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_GE_OQ>(v, threshold)).count_ones() as i32
    };
    let lane_bits = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
    let lanes = |byte: u64| {
        let b = _mm256_and_si256(_mm256_set1_epi32(byte as i32), lane_bits);
        _mm256_cmpeq_epi32(b, lane_bits)
    };
    let lanes_below = |k: usize| {
        _mm256_cmpgt_epi32(_mm256_set1_epi32(k as i32), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7))
    };
    let nan = _mm256_set1_ps(f32::NAN);

    let ptr = values.as_mut_ptr();
    // One run of 8 values: `before` its values before the update (NaN: unknown), `t` and `o`
    // its touched and occupied lanes; stores the updated values and returns the change.
    let update = |at: usize, before: __m256, t: u64, o: u64| {
        // Unknown starts at 0.
        let unknown = _mm256_cmp_ps::<_CMP_UNORD_Q>(before, before);
        let base = _mm256_blendv_ps(before, _mm256_setzero_ps(), unknown);
        let (o, t) = (_mm256_castsi256_ps(lanes(o)), _mm256_castsi256_ps(lanes(t)));
        let after =
            _mm256_blendv_ps(before, _mm256_blendv_ps(apply(base, miss), apply(base, hit), o), t);
        let len = n - at;
        // SAFETY: the lanes below `len` lie in `values` at `at`; only they are written.
        unsafe {
            if len >= 8 {
                _mm256_storeu_ps(ptr.add(at), after)
            } else {
                _mm256_maskstore_ps(ptr.add(at), lanes_below(len), after)
            }
        }
        at_least(after) - at_least(before)
    };
    let byte = |m: &[u64; WORDS + 1], run: usize| m[run / 8] >> (run % 8 * 8) & 0xff;
    let mut change = 0i32;

    // The runs from the one with the lowest new cell up: their old values move up, from the
    // last run down. Old values not placed yet: `..below`.
    let first_new = was
        .iter()
        .position(|&w| w != u64::MAX)
        .map_or(n, |i| i * 64 + was[i].trailing_ones() as usize)
        .min(n);
    let mut below = known.count();
    for run in (first_new / 8..n.div_ceil(8)).rev() {
        let at = run * 8;
        let old = byte(&was, run);
        let k = old.count_ones() as usize;
        below -= k;
        // SAFETY: the `k` old values lie in `values` at `below` (`below + k <= n`), and only
        // they are read. They lie below the runs written already (`below + k` old values
        // fill at most `at + 8` cells), so none was overwritten.
        let before = if k == 0 {
            nan
        } else {
            let from = unsafe { _mm256_maskload_ps(ptr.add(below), lanes_below(k)) };
            let order = unsafe { _mm256_loadu_si256(SPREAD[old as usize].as_ptr().cast()) };
            let spread = _mm256_permutevar8x32_ps(from, order);
            _mm256_blendv_ps(nan, spread, _mm256_castsi256_ps(lanes(old)))
        };
        change += update(at, before, byte(&touched, run), byte(&occupied, run));
    }
    debug_assert_eq!(below, first_new / 8 * 8, "the values below are in place");

    // The runs below: every value known before and in place; only the touched runs.
    let end = first_new / 8 * 8;
    for (w, &t) in touched.iter().enumerate().take(end.div_ceil(64)) {
        let mut left = if (w + 1) * 64 <= end { t } else { t & ((1u64 << (end - w * 64)) - 1) };
        while left != 0 {
            let run = w * 8 + left.trailing_zeros() as usize / 8;
            left &= !(0xff << (run % 8 * 8));
            let at = run * 8;
            // SAFETY: the run lies below `first_new / 8 * 8 <= n`: 8 values at `at`.
            let before = unsafe { _mm256_loadu_ps(ptr.add(at)) };
            change += update(at, before, byte(&touched, run), byte(&occupied, run));
        }
    }
    change as isize
}
