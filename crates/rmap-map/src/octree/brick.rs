//! A brick: the three lowest levels below one depth-18 node, in blocks of 8 siblings.
//!
//! A block is stored as 32-byte units of 8 words: a block of inner nodes (depths 19 and 20)
//! is two units, the 8 values and then the 8 child indices; a block of leaves (depth 21)
//! is one unit, the 8 values alone. Leaves are most of a brick (8 below every depth-20 node
//! that has children), and a leaf never has children: the index an 8-byte node kept beside
//! each leaf's value doubled a brick's leaves for nothing. A unit is also the width of an
//! AVX2 register (the brick update has a compilation for AVX2: `update.rs`).
//!
//! Units 0 and 1 are the brick's 8 depth-19 nodes. A child index is the first unit of the
//! children's block: never 0, so [`NONE`] marks a childless node.

use super::NONE;
#[cfg(test)]
use super::prune::{Summary, summarize_block};

/// The heap this thread allocates in: its index in the rayon pool, if it is a worker.
#[inline]
pub(super) fn this_heap() -> Option<u16> {
    rayon::current_thread_index().and_then(|i| u16::try_from(i).ok())
}

/// Eight words of 8 siblings: their values (`f32` bits) or their children's indices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Unit(pub(super) [u32; 8]);

impl Unit {
    /// The child indices of 8 childless nodes.
    pub(super) const CHILDLESS: Unit = Unit([NONE; 8]);

    #[inline]
    pub(super) fn values(self) -> [f32; 8] {
        self.0.map(f32::from_bits)
    }

    #[inline]
    pub(super) fn from_values(values: [f32; 8]) -> Unit {
        Unit(values.map(f32::to_bits))
    }
}

/// The three levels below one depth-18 node (see the module documentation).
#[derive(Debug, Default)]
pub(super) struct Brick {
    pub(super) units: Vec<Unit>,
    /// The first released block of inner nodes and of leaves ([`NONE`] for none): each holds
    /// the next one's first unit in its first word. (Two `Vec`s of them made a brick 80
    /// bytes instead of 40, 4 % of an octree map.)
    pub(super) free: [u32; 2],
    /// The rayon worker that allocated `units`, if one did: glibc gives each thread a heap of
    /// its own, and `realloc` in another thread's heap waits for that thread ([`Brick::grow`]).
    pub(super) heap: Option<u16>,
}

/// [`Brick::free`]'s lists.
const NODES: usize = 0;
const LEAVES: usize = 1;

impl Clone for Brick {
    fn clone(&self) -> Self {
        Brick { units: self.units.clone(), free: self.free, heap: this_heap() }
    }
}

impl Brick {
    /// A brick whose 8 depth-19 nodes are all `fill` (childless), with room for `units`.
    pub(super) fn filled(fill: f32, units: usize) -> Brick {
        let mut b = Vec::with_capacity(units.max(2));
        b.extend_from_slice(&[Unit::from_values([fill; 8]), Unit::CHILDLESS]);
        Brick { units: b, free: [NONE; 2], heap: this_heap() }
    }

    /// A brick of laid-out `units` (its top block first), nothing released.
    pub(super) fn from_units(units: Vec<Unit>) -> Brick {
        Brick { units, free: [NONE; 2], heap: this_heap() }
    }

    /// The values and child indices of the block of inner nodes at unit `b`.
    #[inline]
    pub(super) fn nodes(&self, b: u32) -> ([f32; 8], [u32; 8]) {
        (self.units[b as usize].values(), self.units[b as usize + 1].0)
    }

    #[inline]
    pub(super) fn set_nodes(&mut self, b: u32, values: [f32; 8], children: [u32; 8]) {
        self.units[b as usize] = Unit::from_values(values);
        self.units[b as usize + 1] = Unit(children);
    }

    /// The values of the block of leaves at unit `b`.
    #[inline]
    pub(super) fn leaves(&self, b: u32) -> [f32; 8] {
        self.units[b as usize].values()
    }

    #[inline]
    pub(super) fn set_leaves(&mut self, b: u32, values: [f32; 8]) {
        self.units[b as usize] = Unit::from_values(values);
    }

    /// What the brick makes of its depth-18 node.
    #[cfg(test)]
    pub(super) fn summary(&self) -> Summary {
        let (v, c) = self.nodes(0);
        summarize_block(v, c)
    }

    /// Append `units` (whole blocks) with exactly the room they need. Short of room on a
    /// rayon worker, in a heap other than the worker's, the brick moves to a new buffer in
    /// the worker's heap and returns the old one, for the caller to free later: in a parallel
    /// pass, `realloc` of a buffer another thread had allocated waited for that thread's heap
    /// (glibc's arena lock, a futex), and two threads barely beat one. Otherwise it
    /// reallocates, which often grows the buffer where it lies.
    pub(super) fn grow(&mut self, units: &[Unit]) -> Vec<Unit> {
        let len = self.units.len() + units.len();
        let here = this_heap();
        if len <= self.units.capacity() || here.is_none() || here == self.heap {
            self.units.reserve_exact(units.len());
            self.units.extend_from_slice(units);
            return Vec::new();
        }
        let mut grown = Vec::with_capacity(len);
        grown.extend_from_slice(&self.units);
        grown.extend_from_slice(units);
        self.heap = here;
        std::mem::replace(&mut self.units, grown)
    }

    /// Take a released block of inner nodes (two units), if there is one.
    #[inline]
    pub(super) fn take_nodes(&mut self) -> Option<u32> {
        self.take(NODES)
    }

    /// Take a released block of leaves (one unit), if there is one.
    #[inline]
    pub(super) fn take_leaves(&mut self) -> Option<u32> {
        self.take(LEAVES)
    }

    #[inline]
    fn take(&mut self, list: usize) -> Option<u32> {
        let b = self.free[list];
        if b == NONE {
            return None;
        }
        self.free[list] = self.units[b as usize].0[0];
        Some(b)
    }

    /// Release the block of inner nodes at unit `b`.
    #[inline]
    pub(super) fn release_nodes(&mut self, b: u32) {
        self.release(NODES, b);
    }

    /// Release the block of leaves at unit `b`.
    #[inline]
    pub(super) fn release_leaves(&mut self, b: u32) {
        self.release(LEAVES, b);
    }

    #[inline]
    fn release(&mut self, list: usize, b: u32) {
        self.units[b as usize].0[0] = self.free[list];
        self.free[list] = b;
    }

    /// The released blocks: `(first unit, units)`.
    #[cfg(test)]
    pub(super) fn released(&self) -> Vec<(u32, usize)> {
        let mut out = Vec::new();
        for (list, len) in [(NODES, 2), (LEAVES, 1)] {
            let mut b = self.free[list];
            while b != NONE {
                out.push((b, len));
                b = self.units[b as usize].0[0];
            }
        }
        out
    }

    pub(super) fn capacity_bytes(&self) -> usize {
        self.units.capacity() * std::mem::size_of::<Unit>()
    }
}
