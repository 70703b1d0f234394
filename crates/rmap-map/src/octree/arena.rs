//! The arenas: nodes in blocks of 8 siblings, one for the top tier and one per brick.

use super::{Node, Octree};

/// Nodes in blocks of 8 siblings, with released blocks reused before the arena grows.
#[derive(Debug, Clone, Default)]
pub(super) struct Arena {
    pub(super) nodes: Vec<Node>,
    pub(super) free_blocks: Vec<u32>,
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

    /// Append `nodes` (whole blocks) with exactly the room they need. Short of room, the
    /// arena grows into a new buffer and returns the old one, for the caller to free later:
    /// a `realloc` in a parallel pass of a buffer another thread had allocated waited for
    /// that thread's heap (glibc's arena lock, a futex), and two threads barely beat one.
    pub(super) fn grow_into_new(&mut self, nodes: &[Node]) -> Vec<Node> {
        let len = self.nodes.len() + nodes.len();
        if len <= self.nodes.capacity() {
            self.nodes.extend_from_slice(nodes);
            return Vec::new();
        }
        let mut grown = Vec::with_capacity(len);
        grown.extend_from_slice(&self.nodes);
        grown.extend_from_slice(nodes);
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
