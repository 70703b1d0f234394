//! The tree's blocks in runs that can be visited apart (a map file's save, in parallel):
//! one walk of the top arena lists where each block comes from, in code order, then each
//! run of consecutive blocks is read from its bricks on its own.

use super::{BLOCK_CELLS, BRICK_DEPTH, BlockMask, Brick, NONE, Octree};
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
    /// The tree's blocks in runs (see [`crate::store::OccupancyStore::block_runs`]).
    pub(super) fn runs(&self) -> OctreeRuns<'_> {
        self.runs_of(RUN_BLOCKS)
    }

    /// The tree's blocks in runs of at most `run_blocks` blocks.
    fn runs_of(&self, run_blocks: u64) -> OctreeRuns<'_> {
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
                        let take = (blocks - at).min(run_blocks);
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
            if in_run + piece.blocks > run_blocks {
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
                    let (known, n) = brick_block(&self.tree.bricks[b as usize], &mut values);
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
/// `values[..n]`, in bit order; in the compilation for AVX2 where the CPU has it.
pub(super) fn brick_block(brick: &Brick, values: &mut [f32; BLOCK_CELLS]) -> (BlockMask, usize) {
    #[cfg(target_arch = "x86_64")]
    if let Some(v3) = super::kernel::V3::detect() {
        return v3.brick_block(brick, values);
    }
    brick_block_with(brick, values, compact_leaves)
}

/// 8 leaves' known ones (not NaN) into `values[n..]`, in order: their mask byte and count.
/// Branch-free: every leaf is stored, and kept (`n` moves on) if known. `n` is at most
/// [`BLOCK_CELLS`] − 8 here (it counts the cells before these 8), so the mask only spares
/// the bounds check.
#[inline(always)]
pub(super) fn compact_leaves(
    leaves: [f32; 8],
    values: &mut [f32; BLOCK_CELLS],
    n: usize,
) -> (u64, usize) {
    let (mut byte, mut m) = (0u64, n);
    for (k, v) in leaves.into_iter().enumerate() {
        let known = !v.is_nan();
        values[m & (BLOCK_CELLS - 1)] = v;
        byte |= (known as u64) << k;
        m += known as usize;
    }
    (byte, m - n)
}

/// [`brick_block`] with `compact` gathering the known ones of 8 leaves (see
/// [`compact_leaves`]).
#[inline(always)]
pub(super) fn brick_block_with(
    brick: &Brick,
    values: &mut [f32; BLOCK_CELLS],
    compact: impl Fn([f32; 8], &mut [f32; BLOCK_CELLS], usize) -> (u64, usize),
) -> (BlockMask, usize) {
    let mut words = [0u64; BLOCK_CELLS / 64];
    let mut n = 0;
    if brick.units.is_empty() {
        return (BlockMask::EMPTY, 0);
    }
    let (v19, c19) = brick.nodes(0);
    for (w, word) in words.iter_mut().enumerate() {
        if c19[w] == NONE {
            if !v19[w].is_nan() {
                *word = u64::MAX;
                values[n..n + 64].fill(v19[w]);
                n += 64;
            }
            continue;
        }
        let (v20, c20) = brick.nodes(c19[w]);
        for j in 0..8 {
            if c20[j] == NONE {
                if !v20[j].is_nan() {
                    *word |= 0xff << (8 * j);
                    values[n..n + 8].fill(v20[j]);
                    n += 8;
                }
                continue;
            }
            let (byte, known) = compact(brick.leaves(c20[j]), values, n);
            n += known;
            *word |= byte << (8 * j);
        }
    }
    (BlockMask::from_words(words), n)
}

#[cfg(test)]
mod tests {
    use rmap_geom::CellKey;

    use super::*;
    use crate::model::SensorModel;
    use crate::scan::ScanUpdate;
    use crate::store::OccupancyStore;
    use crate::store::for_each_block_sorted;

    type Blocks = Vec<(u64, BlockMask, Vec<f32>)>;

    fn blocks_of_runs(runs: &OctreeRuns) -> Vec<Blocks> {
        (0..runs.len())
            .map(|r| {
                let mut out = Vec::new();
                runs.visit(r, &mut |c, k, v| out.push((c, *k, v.to_vec())));
                out
            })
            .collect()
    }

    #[test]
    fn runs_are_the_blocks_of_the_cells_cut_anywhere() {
        let m = SensorModel::default();
        let mut t = Octree::new();
        // Two 8-block groups saturated (pruned at depth 17), a lone cell, a block full of
        // one value, and a random scan's mixed blocks.
        let group = |x0: i32| -> Vec<CellKey> {
            (0..4096).map(|i| CellKey::new(x0 + (i & 15), i >> 4 & 15, 16 + (i >> 8))).collect()
        };
        let full: Vec<CellKey> = group(0).into_iter().chain(group(32)).collect();
        for _ in 0..12 {
            t.apply_scan(&ScanUpdate::from_keys(&full, &[]), &m.hit(), &m.miss());
        }
        t.set(CellKey::new(-50, 3, 1), 0.25);
        let mut rng = crate::testkit::Rng::new(3);
        let scan = crate::testkit::random_scan(&mut rng, CellKey::new(5, -5, 0), 25);
        t.apply_scan(&scan, &m.hit(), &m.miss());
        assert!(
            shape_has_pruned_above_bricks(&t),
            "a node above depth 18 is pruned, so a piece holds many blocks"
        );
        // What the store's default visit gives: the cells sorted and grouped.
        let mut cells: Vec<(u64, f32)> = Vec::new();
        t.for_each_cell(&mut |k, v| cells.push((k.morton(), v)));
        cells.sort_unstable_by_key(|c| c.0);
        let mut want = Vec::new();
        for_each_block_sorted(cells.into_iter(), &mut |c, k, v| want.push((c, *k, v.to_vec())));
        for run_blocks in [1, 3, 5, 8, 13, RUN_BLOCKS] {
            let runs = t.runs_of(run_blocks);
            let got = blocks_of_runs(&runs);
            assert!(got.iter().all(|r| !r.is_empty() && r.len() as u64 <= run_blocks));
            assert_eq!(got.concat(), want, "runs of {run_blocks}");
        }
        assert!(Octree::new().runs().is_empty());
    }

    /// The CPU's compilation of a brick's gathering (AVX2 where it has it) is the portable
    /// one, on every brick of a random scan's tree.
    #[test]
    fn the_gatherings_compilations_agree() {
        let m = SensorModel::default();
        let mut t = Octree::new();
        let mut rng = crate::testkit::Rng::new(11);
        for i in 0..4 {
            let scan = crate::testkit::random_scan(&mut rng, CellKey::new(3 * i, -5, i), 30);
            t.apply_scan(&scan, &m.hit(), &m.miss());
        }
        assert!(t.bricks.len() > 20);
        for brick in &t.bricks {
            let (mut a, mut b) = ([0.0f32; BLOCK_CELLS], [0.0f32; BLOCK_CELLS]);
            let portable = brick_block_with(brick, &mut a, compact_leaves);
            let fast = brick_block(brick, &mut b);
            assert_eq!(portable, fast);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&a[..portable.1]), bits(&b[..fast.1]));
        }
    }

    fn shape_has_pruned_above_bricks(t: &Octree) -> bool {
        let mut found = false;
        t.visit_nodes(super::super::ROOT, 0, &mut |n, d| {
            found |= d < BRICK_DEPTH && n.children == NONE && n.known().is_some()
        });
        found
    }
}
