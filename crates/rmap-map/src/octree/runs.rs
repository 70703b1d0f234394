//! The tree's blocks in runs that can be visited apart (a map file's save, in parallel):
//! one walk of the top arena lists where each block comes from, in code order, then each
//! run of consecutive blocks is read from its bricks on its own.

use super::*;
use crate::store::BlockRuns;

/// Blocks per run: about half a megabyte of map file at 0.05 m, and enough runs (hundreds)
/// to share among threads.
const RUN_BLOCKS: u64 = 1024;

/// Where consecutive blocks come from.
#[derive(Debug, Clone, Copy)]
enum Source {
    /// One block, the brick with this index.
    Brick(u32),
    /// Blocks full of one value: a pruned node.
    Full(f32),
}

/// `blocks` consecutive blocks from code `code` on, from one source.
#[derive(Debug, Clone, Copy)]
struct Piece {
    code: u64,
    blocks: u64,
    source: Source,
}

/// An octree's blocks as [`BlockRuns`].
pub(super) struct OctreeRuns<'a> {
    tree: &'a Octree,
    pieces: Vec<Piece>,
    /// Run `r` is `pieces[starts[r]..starts[r + 1]]`.
    starts: Vec<usize>,
}

impl Octree {
    /// The tree's blocks in runs (see [`OccupancyStore::block_runs`]).
    pub(super) fn runs(&self) -> OctreeRuns<'_> {
        let mut pieces = Vec::with_capacity(self.bricks.len() + 1);
        // Depth first, children pushed last first so that they pop in code order.
        let mut stack: Vec<(u32, usize, u64)> = vec![(0, 0, 0)];
        while let Some((i, depth, p)) = stack.pop() {
            let n = self.top.nodes[i as usize];
            if n.children == NONE {
                if let Some(v) = n.known() {
                    // A pruned node: its blocks, cut to runs' length.
                    let k = 3 * (BRICK_DEPTH - depth);
                    let (first, blocks) = (p << k, 1u64 << k);
                    let mut at = 0;
                    while at < blocks {
                        let take = (blocks - at).min(RUN_BLOCKS);
                        pieces.push(Piece {
                            code: first + at,
                            blocks: take,
                            source: Source::Full(v),
                        });
                        at += take;
                    }
                }
                continue;
            }
            if depth == BRICK_DEPTH {
                pieces.push(Piece { code: p, blocks: 1, source: Source::Brick(n.children - 1) });
                continue;
            }
            for c in (0..8u32).rev() {
                stack.push((n.children + c, depth + 1, p << 3 | c as u64));
            }
        }
        let mut starts = vec![0];
        let mut in_run = 0;
        for (i, piece) in pieces.iter().enumerate() {
            if in_run + piece.blocks > RUN_BLOCKS {
                starts.push(i);
                in_run = 0;
            }
            in_run += piece.blocks;
        }
        starts.push(pieces.len());
        // A first piece longer than a run cannot happen (pieces are cut), so no run is empty
        // but when there are no pieces at all.
        starts.dedup();
        OctreeRuns { tree: self, pieces, starts }
    }
}

impl BlockRuns for OctreeRuns<'_> {
    fn len(&self) -> usize {
        self.starts.len() - 1
    }

    fn visit(&self, run: usize, visit: &mut dyn FnMut(u64, &BlockMask, &[f32])) {
        let mut values = [0f32; BLOCK_CELLS];
        for piece in &self.pieces[self.starts[run]..self.starts[run + 1]] {
            match piece.source {
                Source::Brick(b) => {
                    let (known, n) = brick_block(&self.tree.bricks[b as usize].nodes, &mut values);
                    if n > 0 {
                        visit(piece.code, &known, &values[..n]);
                    }
                }
                Source::Full(v) => {
                    values.fill(v);
                    for off in 0..piece.blocks {
                        visit(piece.code + off, &BlockMask::FULL, &values);
                    }
                }
            }
        }
    }
}

/// The known cells of one brick: their mask, and their count `n` with their values in
/// `values[..n]`, in bit order.
pub(super) fn brick_block(brick: &[Node], values: &mut [f32; BLOCK_CELLS]) -> (BlockMask, usize) {
    let mut words = [0u64; BLOCK_CELLS / 64];
    let mut n = 0;
    for (w, word) in words.iter_mut().enumerate().take(brick.len().min(8)) {
        let n19 = brick[w];
        if n19.children == NONE {
            if let Some(v) = n19.known() {
                *word = u64::MAX;
                values[n..n + 64].fill(v);
                n += 64;
            }
            continue;
        }
        let Some(kids) = brick.get(n19.children as usize..n19.children as usize + 8) else {
            continue;
        };
        for (j, n20) in kids.iter().enumerate() {
            if n20.children == NONE {
                if let Some(v) = n20.known() {
                    *word |= 0xff << (8 * j);
                    values[n..n + 8].fill(v);
                    n += 8;
                }
                continue;
            }
            let Some(leaves) = brick.get(n20.children as usize..n20.children as usize + 8) else {
                continue;
            };
            // Branch-free: every leaf's value is stored, and kept (`n` moves on) if known.
            // `n` is below BLOCK_CELLS here (it counts cells before this one), so the mask
            // only spares the bounds check.
            let mut byte = 0u64;
            for (k, leaf) in leaves.iter().enumerate() {
                let known = !leaf.value.is_nan();
                values[n & (BLOCK_CELLS - 1)] = leaf.value;
                byte |= (known as u64) << k;
                n += known as usize;
            }
            *word |= byte << (8 * j);
        }
    }
    (BlockMask::from_words(words), n)
}
