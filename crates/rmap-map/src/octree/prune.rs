//! Pruning and expanding: what 8 siblings make of their parent (OctoMap's `pruneNode` and
//! `updateInnerOccupancy`), and a pruned node given children again.

use super::{Arena, NONE, Node, UNKNOWN};

/// What 8 siblings make of their parent.
#[derive(Debug, Clone, Copy)]
pub(super) enum Summary {
    /// All known, childless and equal: the parent becomes a leaf of this value.
    Pruned(f32),
    /// Otherwise the parent holds the maximum known value (NaN if none is known).
    Max(f32),
}

/// What 8 nodes make of their parent.
#[inline]
pub(super) fn summarize(kids: &[Node]) -> Summary {
    summarize_block(
        std::array::from_fn(|k| kids[k].value),
        std::array::from_fn(|k| kids[k].children),
    )
}

/// What a block of 8 leaves makes of its parent.
#[inline]
pub(super) fn summarize_leaves(values: [f32; 8]) -> Summary {
    summarize_block(values, [NONE; 8])
}

/// What 8 siblings with `values` and `children` make of their parent.
#[inline]
pub(super) fn summarize_block(values: [f32; 8], children: [u32; 8]) -> Summary {
    let first = values[0];
    // One pass of selects, not branches: which child breaks a prune or holds the maximum
    // follows the cells, which no predictor learns.
    let mut pruned = !first.is_nan();
    let mut max = UNKNOWN;
    for k in 0..8 {
        let v = values[k];
        pruned &= (children[k] == NONE) & (v == first);
        // NaN (unknown) never wins a comparison and is replaced by any known value.
        let take = ((v > max) | max.is_nan()) & !v.is_nan();
        max = if take { v } else { max };
    }
    if pruned { Summary::Pruned(first) } else { Summary::Max(max) }
}

impl Arena {
    /// Give node `i` children, unless it has them: 8 unknown ones below an unknown node,
    /// 8 copies of a pruned node's value — the latter only if `would_change(value)`.
    /// Returns the children's first index, or `None` for a pruned node left as is.
    #[inline]
    pub(super) fn children_for_update(
        &mut self,
        i: usize,
        would_change: impl Fn(f32) -> bool,
    ) -> Option<u32> {
        let n = self.nodes[i];
        if n.children != NONE {
            return Some(n.children);
        }
        let fill = match n.known() {
            Some(v) if !would_change(v) => return None,
            Some(v) => Node { value: v, children: NONE },
            None => Node::EMPTY,
        };
        let b = self.alloc_block(fill);
        self.nodes[i].children = b;
        Some(b)
    }

    /// Recompute inner node `i` from its children: prune 8 equal known leaves, else take
    /// the maximum of the known children. A childless node is left alone.
    #[inline]
    pub(super) fn recompute(&mut self, i: usize) {
        let c = self.nodes[i].children as usize;
        if c == NONE as usize {
            return;
        }
        match summarize(&self.nodes[c..c + 8]) {
            Summary::Pruned(v) => {
                self.nodes[i] = Node { value: v, children: NONE };
                self.free_blocks.push(c as u32);
            }
            Summary::Max(v) => self.nodes[i].value = v,
        }
    }
}
