//! A fast hasher for the integer keys (Morton codes) of this crate's hash maps.
//!
//! std's SipHash is DoS-resistant but costs ~20 ns per lookup; these keys come from
//! sensor data, not an adversary, and every ray step looks one up. A multiply–xorshift
//! mix of the 64-bit key spreads Morton codes over both the low bits (bucket index)
//! and the high bits (hashbrown's tag) at a fraction of the cost.

use std::hash::{BuildHasherDefault, Hasher};

/// Hasher of one `u64` (other inputs are folded in 8 bytes at a time).
#[derive(Debug, Default, Clone, Copy)]
pub(crate) struct MixHasher(u64);

impl Hasher for MixHasher {
    #[inline]
    fn write(&mut self, bytes: &[u8]) {
        for c in bytes.chunks(8) {
            let mut b = [0u8; 8];
            b[..c.len()].copy_from_slice(c);
            self.write_u64(u64::from_le_bytes(b));
        }
    }

    #[inline]
    fn write_u64(&mut self, v: u64) {
        let h = (self.0 ^ v).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        self.0 = h ^ (h >> 29);
    }

    #[inline]
    fn finish(&self) -> u64 {
        self.0
    }
}

/// `HashMap<u64, V>` with [`MixHasher`].
pub(crate) type U64Map<V> = std::collections::HashMap<u64, V, BuildHasherDefault<MixHasher>>;
