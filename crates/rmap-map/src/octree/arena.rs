//! The top arena: the nodes of depths 0–18, in blocks of 8 siblings.

use super::brick::Brick;
use super::{Node, Octree};

/// Nodes in blocks of 8 siblings, with released blocks reused before the arena grows.
#[derive(Debug, Default, Clone)]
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

    pub(super) fn capacity_bytes(&self) -> usize {
        self.nodes.capacity() * std::mem::size_of::<Node>()
            + self.free_blocks.capacity() * std::mem::size_of::<u32>()
    }
}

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
