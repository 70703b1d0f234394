//! The arenas: nodes in blocks of 8 siblings, one for the top tier and one per brick.

use super::{Node, Octree};

/// Nodes in blocks of 8 siblings, with released blocks reused before the arena grows.
#[derive(Debug, Default)]
pub(super) struct Arena {
    pub(super) nodes: Vec<Node>,
    pub(super) free_blocks: Vec<u32>,
    /// The rayon worker that allocated `nodes`, if one did: glibc gives each thread a heap of
    /// its own, and `realloc` in another thread's heap waits for that thread ([`Arena::grow`]).
    pub(super) heap: Option<u16>,
}

impl Clone for Arena {
    fn clone(&self) -> Self {
        Arena {
            nodes: self.nodes.clone(),
            free_blocks: self.free_blocks.clone(),
            heap: this_heap(),
        }
    }
}

/// The heap this thread allocates in: its index in the rayon pool, if it is a worker.
#[inline]
pub(super) fn this_heap() -> Option<u16> {
    rayon::current_thread_index().and_then(|i| u16::try_from(i).ok())
}

impl Arena {
    pub(super) fn alloc_block(&mut self, fill: Node) -> u32 {
        if let Some(b) = self.free_blocks.pop() {
            self.nodes[b as usize..b as usize + 8].fill(fill);
            b
        } else {
            let b = self.nodes.len() as u32;
            self.nodes.extend_from_slice(&[fill; 8]);
            b
        }
    }

    /// Append `nodes` (whole blocks) with exactly the room they need. Short of room on a
    /// rayon worker, in a heap other than the worker's, the arena moves to a new buffer in
    /// the worker's heap and returns the old one, for the caller to free later: in a parallel
    /// pass, `realloc` of a buffer another thread had allocated waited for that thread's heap
    /// (glibc's arena lock, a futex), and two threads barely beat one. Otherwise it
    /// reallocates, which often grows the buffer where it lies.
    pub(super) fn grow(&mut self, nodes: &[Node]) -> Vec<Node> {
        let len = self.nodes.len() + nodes.len();
        let here = this_heap();
        if len <= self.nodes.capacity() || here.is_none() || here == self.heap {
            self.nodes.reserve_exact(nodes.len());
            self.nodes.extend_from_slice(nodes);
            return Vec::new();
        }
        let mut grown = Vec::with_capacity(len);
        grown.extend_from_slice(&self.nodes);
        grown.extend_from_slice(nodes);
        self.heap = here;
        std::mem::replace(&mut self.nodes, grown)
    }

    pub(super) fn capacity_bytes(&self) -> usize {
        self.nodes.capacity() * std::mem::size_of::<Node>()
            + self.free_blocks.capacity() * std::mem::size_of::<u32>()
    }
}

/// The three lowest levels below one depth-18 node. `nodes[0..8]` are its children at
/// depth 19; their descendants' blocks follow.
pub(super) type Brick = Arena;

impl Octree {
    /// A slot for a new brick, still empty: pass 2 fills it (allocating there, in
    /// parallel).
    pub(super) fn new_brick(&mut self) -> u32 {
        match self.free_bricks.pop() {
            Some(b) => b,
            None => {
                self.bricks.push(Brick::default());
                (self.bricks.len() - 1) as u32
            }
        }
    }
}
