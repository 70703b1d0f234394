//! The thesis's memory formulas (§2.3, §3.1), evaluated on a set of cells, for
//! reference beside what each structure really holds.
//!
//! They describe the thesis's own implementations (32/64-bit C structures), not
//! rmap's, so they are estimates of what those would need for the same cells.

use std::collections::HashSet;

/// Thesis formula: `24·x-nodes + 28·y-nodes + 8·z-nodes` (hash table of x,
/// vectors of y-nodes, vectors of z-nodes).
pub fn hash_table_bytes(cells: &[[i32; 3]]) -> u64 {
    let xs: HashSet<i32> = cells.iter().map(|c| c[0]).collect();
    let xys: HashSet<(i32, i32)> = cells.iter().map(|c| (c[0], c[1])).collect();
    24 * xs.len() as u64 + 28 * xys.len() as u64 + 8 * cells.len() as u64
}

/// Thesis formula: `64·nodes + 88` (one node per cell).
pub fn kd_tree_bytes(cells: usize) -> u64 {
    64 * cells as u64 + 88
}

/// Thesis formula: `80·inner + 8·leaves + 16`, for an unpruned octree whose root
/// cube just covers the cells (as the thesis's implementation sized its tree).
pub fn octree_bytes(cells: &[[i32; 3]]) -> u64 {
    let (inner, leaves) = octree_nodes(cells);
    80 * inner + 8 * leaves + 16
}

/// Levels of the unpruned octree over `cells` whose root cube just covers them
/// (`⌈log2 span⌉`, the longest axis's span in cells): the depth the thesis's tree had.
pub fn octree_fitted_depth(cells: &[[i32; 3]]) -> u64 {
    fitted(cells).map_or(0, |(_, depth)| u64::from(depth))
}

/// The minimum corner and the depth of the root cube fitted to `cells`.
fn fitted(cells: &[[i32; 3]]) -> Option<([i32; 3], u32)> {
    let first = cells.first()?;
    let mut lo = *first;
    let mut hi = *first;
    for c in cells {
        for a in 0..3 {
            lo[a] = lo[a].min(c[a]);
            hi[a] = hi[a].max(c[a]);
        }
    }
    let span = (0..3).map(|a| (i64::from(hi[a]) - i64::from(lo[a]) + 1) as u64).max().unwrap_or(1);
    Some((lo, 64 - (span - 1).leading_zeros().min(64))) // ⌈log2 span⌉
}

/// Inner and leaf nodes of the unpruned octree over `cells` (root cube fitted to them).
pub fn octree_nodes(cells: &[[i32; 3]]) -> (u64, u64) {
    let Some((lo, depth)) = fitted(cells) else { return (0, 0) };
    let mut keys: Vec<[u64; 3]> = cells
        .iter()
        .map(|c| [0, 1, 2].map(|a| (i64::from(c[a]) - i64::from(lo[a])) as u64))
        .collect();
    keys.sort_unstable();
    keys.dedup();
    let leaves = keys.len() as u64;
    let mut inner = 0;
    for _ in 0..depth {
        for k in keys.iter_mut() {
            *k = k.map(|v| v >> 1);
        }
        keys.sort_unstable();
        keys.dedup();
        inner += keys.len() as u64;
    }
    (inner, leaves)
}

/// Branches per R-tree node assumed by [`r_tree_bytes`] (rstar's default maximum).
pub const R_TREE_BRANCHES: u64 = 6;

/// Thesis formula: `inner·(18 + B·36) + leaves·(18 + B·28)`, with the node counts
/// of a fully packed tree of `B` branches per node over `cells` cuboids.
pub fn r_tree_bytes(cells: usize) -> u64 {
    let b = R_TREE_BRANCHES;
    let mut level = (cells as u64).div_ceil(b);
    let leaves = level;
    let mut inner = 0;
    while level > 1 {
        level = level.div_ceil(b);
        inner += level;
    }
    inner * (18 + b * 36) + leaves * (18 + b * 28)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formulas_on_built_cases() {
        // Two cells sharing x: 1 x-node, 2 y-nodes... no: same (x, y) → 1 y-node, 2 z-nodes.
        assert_eq!(hash_table_bytes(&[[0, 0, 0], [0, 0, 1]]), 24 + 28 + 16);
        assert_eq!(hash_table_bytes(&[[0, 0, 0], [1, 2, 3]]), 48 + 56 + 16);
        assert_eq!(kd_tree_bytes(10), 728);
        // 8 cells filling a 2×2×2 cube: one root over 8 leaves.
        let cube: Vec<[i32; 3]> = (0..8).map(|i| [i & 1, (i >> 1) & 1, (i >> 2) & 1]).collect();
        assert_eq!(octree_nodes(&cube), (1, 8));
        assert_eq!(octree_bytes(&cube), 80 + 64 + 16);
        // Two far-apart cells: a path of inner nodes to each below the common root.
        let (inner, leaves) = octree_nodes(&[[0, 0, 0], [7, 0, 0]]);
        assert_eq!((inner, leaves), (1 + 2 + 2, 2));
        assert_eq!(octree_fitted_depth(&cube), 1);
        assert_eq!(octree_fitted_depth(&[[0, 0, 0], [7, 0, 0]]), 3);
        assert_eq!(octree_fitted_depth(&[[5, 5, 5]]), 0);
        assert_eq!(octree_fitted_depth(&[]), 0);
        assert_eq!(r_tree_bytes(6), 18 + 6 * 28);
        assert_eq!(r_tree_bytes(7), (18 + 6 * 36) + 2 * (18 + 6 * 28));
    }
}
