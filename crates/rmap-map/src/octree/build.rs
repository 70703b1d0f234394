//! Loading blocks into an empty tree bottom-up (a map file's load).
//!
//! The change path a scan takes ([`Octree::apply_changes`]) descends to every block, gives
//! each node 8 children on the way and prunes them again in a last pass. A map file's blocks
//! come in Morton order, each once, so the tree can instead be built from the leaves up: each
//! brick on its own (in parallel), then the top arena in one pass that closes a node's 8
//! children when the walk leaves it, allocating them only if they do not prune. Every node is
//! summarized exactly as a recompute would ([`summarize`]), so the tree is the one the change
//! path builds, node for node, without the released blocks.

use rayon::prelude::*;

use rmap_geom::block::BLOCK_WORDS;

use super::brick::Unit;
use super::prune::{Summary, summarize, summarize_leaves};
use super::{BRICK_DEPTH, BlockMask, Brick, NONE, Node, Octree, UNKNOWN};
use crate::store::CellBlock;

/// Set bits of each byte: the default x86-64 target has no `popcnt`, and `count_ones`
/// of a mask byte is in the build's inner loop.
const BYTE_ONES: [u8; 256] = {
    let mut t = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        t[i] = (i as u32).count_ones() as u8;
        i += 1;
    }
    t
};

/// Each byte as 8 lanes, all ones where its bit is set.
static LANES: [[u32; 8]; 256] = {
    let mut t = [[0u32; 8]; 256];
    let mut i = 0;
    while i < 256 {
        let mut k = 0;
        while k < 8 {
            t[i][k] = 0u32.wrapping_sub((i as u32 >> k) & 1);
            k += 1;
        }
        i += 1;
    }
    t
};

/// Stands in for a child index until the children are placed: any value but `NONE`, so that
/// [`summarize`] sees an inner node.
const PENDING: u32 = u32::MAX;

/// The 8 leaves (depth 21) below the depth-20 node `byte` of a block's mask: bit `k` set is a
/// known leaf of `values[rank + its rank in byte]`.
#[inline]
fn leaves(byte: u64, values: &[f32], rank: usize) -> [f32; 8] {
    if byte == 0xff
        && let Some(v) = values.get(rank..rank + 8)
    {
        return std::array::from_fn(|k| v[k]);
    }
    let mut out = [UNKNOWN; 8];
    let mut b = byte;
    let mut r = rank;
    while b != 0 {
        let k = b.trailing_zeros() as usize;
        b &= b - 1;
        // A missing value is an unknown leaf, as the change path sets it.
        out[k] = values.get(r).copied().unwrap_or(UNKNOWN);
        r += 1;
    }
    out
}

/// A node from its children's summary: a pruned leaf, or an inner node whose children are
/// placed later.
#[inline]
fn parent(summary: Summary) -> Node {
    match summary {
        Summary::Pruned(v) => Node { value: v, children: NONE },
        Summary::Max(v) => Node { value: v, children: PENDING },
    }
}

/// One block built: its depth-18 node's summary, its brick unless that pruned, and the
/// counts for the running totals.
pub(super) struct BuiltBlock {
    pub(super) summary: Summary,
    pub(super) brick: Option<Brick>,
    pub(super) known: usize,
    pub(super) at_least: usize,
}

/// A block's depth-19 and depth-20 nodes, summarized, before its brick is laid out.
struct Levels {
    /// Word `w` of the mask is depth-19 node `w`, its byte `j` that node's child `j`.
    n19: [Node; BLOCK_WORDS],
    n20: [[Node; 8]; BLOCK_WORDS],
    /// Per word, the depth-20 nodes that keep their leaves; the rank of each depth-20 node's
    /// first cell among the block's values.
    inner20: [u8; BLOCK_WORDS],
    ranks: [[u16; 8]; BLOCK_WORDS],
}

impl Levels {
    const EMPTY: Levels = Levels {
        n19: [Node::EMPTY; BLOCK_WORDS],
        n20: [[Node::EMPTY; 8]; BLOCK_WORDS],
        inner20: [0; BLOCK_WORDS],
        ranks: [[0; 8]; BLOCK_WORDS],
    };
}

/// Build one block's brick (`threshold` is the tracked one, NaN for none), in the compilation
/// for AVX2, BMI1 and `popcnt` where the CPU has them.
fn build_brick(known: &BlockMask, values: LoadedValues, threshold: f32) -> BuiltBlock {
    #[cfg(target_arch = "x86_64")]
    if let Some(v3) = super::kernel::V3::detect() {
        return v3.build(known, values, threshold);
    }
    build_loaded(known, values, threshold)
}

/// A map file's block as its load reads it for [`Octree::build_from_file`]: its code, mask,
/// and the one value that every known cell holds (`None`: its values are in the buffer).
type ReadBlock = (u64, BlockMask, Option<f32>);

/// A loaded block's values: each known cell's, or one that all of them hold.
#[derive(Clone, Copy)]
pub(super) enum LoadedValues<'a> {
    Each(&'a [f32]),
    One(f32),
}

/// [`build_cells`] or [`build_one`].
#[inline(always)]
pub(super) fn build_loaded(known: &BlockMask, values: LoadedValues, threshold: f32) -> BuiltBlock {
    match values {
        LoadedValues::Each(v) => build_cells(known, v, threshold),
        LoadedValues::One(v) => build_one(known, v, threshold),
    }
}

/// Build the brick of the cells `known` with `values` (in local Morton order; a missing or
/// NaN value is an unknown cell): also a scan's update of a block no brick held yet.
#[inline(always)]
pub(super) fn build_cells(known: &BlockMask, values: &[f32], threshold: f32) -> BuiltBlock {
    // A map file's blocks have one finite value per known cell (the parse checks it); the
    // leaves are then summarized from the mask and the values alone.
    if values.len() == known.count() && values.iter().all(|v| v.is_finite()) {
        if let Some(&v) = values.first()
            && values.iter().fold(true, |one, &x| one & (x.to_bits() == v.to_bits()))
        {
            return build_one(known, v, threshold);
        }
        build_brick_finite(known, values, threshold)
    } else {
        build_brick_nodes(known, values, threshold)
    }
}

/// Build the brick of the cells `known` that all hold `value` (finite): most of a map file's
/// blocks (see `file/values.rs`), built from the mask alone, as a fresh scan's block of free
/// cells is.
#[inline(always)]
pub(super) fn build_one(known: &BlockMask, value: f32, threshold: f32) -> BuiltBlock {
    // Any other finite value stands for the absent occupied cells.
    let other = if value == 0.0 { 1.0 } else { 0.0 };
    match build_fresh_scan(known, &BlockMask::EMPTY, other, value, threshold) {
        Some(built) => built,
        None => build_brick_nodes(known, &vec![value; known.count()], threshold),
    }
}

/// The depth-20 node over the known leaves `vals` (finite, in child order) of mask byte
/// `byte`: [`summarize`] of its 8 leaves, without making them. The maximum is the first
/// greatest value, as `summarize` takes it.
#[inline]
fn node20(byte: u64, vals: &[f32]) -> Node {
    if let Ok(all) = <&[f32; 8]>::try_from(vals) {
        // 8 known leaves: a loop of fixed length, unrolled.
        let first = all[0];
        let max = all.iter().fold(first, |m, &v| if v > m { v } else { m });
        let equal = all.iter().fold(true, |e, &v| e & (v == first));
        return if equal {
            Node { value: first, children: NONE }
        } else {
            Node { value: max, children: PENDING }
        };
    }
    let first = vals[0];
    let (mut max, mut equal) = (first, true);
    for &v in &vals[1..] {
        if v > max {
            max = v;
        }
        equal &= v == first;
    }
    if byte == 0xff && equal {
        Node { value: first, children: NONE }
    } else {
        Node { value: max, children: PENDING }
    }
}

/// [`build_brick`] of a block whose values are finite, one per known cell.
#[inline(always)]
fn build_brick_finite(known: &BlockMask, values: &[f32], threshold: f32) -> BuiltBlock {
    let known_mask = known.words();
    let mut l = Levels::EMPTY;
    let mut rank = 0;
    for w in 0..BLOCK_WORDS {
        let t = known_mask[w];
        if t == 0 {
            continue;
        }
        for j in 0..8 {
            let byte = (t >> (8 * j)) & 0xff;
            if byte == 0 {
                continue;
            }
            l.ranks[w][j] = rank as u16;
            let c = BYTE_ONES[byte as usize] as usize;
            let node = node20(byte, &values[rank..rank + c]);
            rank += c;
            l.inner20[w] |= ((node.children != NONE) as u8) << j;
            l.n20[w][j] = node;
        }
        l.n19[w] = parent(summarize(&l.n20[w]));
    }
    let at_least = values.iter().filter(|&&v| v >= threshold).count();
    finish_brick(&l, values.len(), at_least, |w, j| {
        Unit::from_values(leaves((known_mask[w] >> (8 * j)) & 0xff, values, l.ranks[w][j] as usize))
    })
}

/// [`build_brick`] of any block, leaves made as nodes: a missing value is an unknown leaf.
fn build_brick_nodes(mask: &BlockMask, values: &[f32], threshold: f32) -> BuiltBlock {
    let known_mask = mask.words();
    let mut l = Levels::EMPTY;
    let (mut known, mut at_least, mut rank) = (0, 0, 0);
    for w in 0..BLOCK_WORDS {
        let t = known_mask[w];
        if t == 0 {
            continue;
        }
        for j in 0..8 {
            let byte = (t >> (8 * j)) & 0xff;
            if byte == 0 {
                continue;
            }
            l.ranks[w][j] = rank as u16;
            let kids = leaves(byte, values, rank);
            for v in kids.into_iter().filter(|v| !v.is_nan()) {
                known += 1;
                at_least += (v >= threshold) as usize;
            }
            rank += BYTE_ONES[byte as usize] as usize;
            l.n20[w][j] = parent(summarize_leaves(kids));
            if l.n20[w][j].children != NONE {
                l.inner20[w] |= 1 << j;
            }
        }
        l.n19[w] = parent(summarize(&l.n20[w]));
    }
    finish_brick(&l, known, at_least, |w, j| {
        Unit::from_values(leaves((known_mask[w] >> (8 * j)) & 0xff, values, l.ranks[w][j] as usize))
    })
}

/// The brick of a scan's update of a block whose cells were all unknown: occupied cells
/// become `hit`, free ones `miss`. Built from the two masks alone, without a value per cell;
/// `None` when `hit` and `miss` are not two distinct finite values (then [`build_cells`]).
#[inline(always)]
pub(super) fn build_fresh_scan(
    free: &BlockMask,
    occupied: &BlockMask,
    hit: f32,
    miss: f32,
    threshold: f32,
) -> Option<BuiltBlock> {
    if !(hit.is_finite() && miss.is_finite() && hit != miss) {
        return None;
    }
    let (free, occupied) = (free.words(), occupied.words());
    // With two distinct values the maximum of a mix is the greater, whichever comes first.
    let mixed = if hit > miss { hit } else { miss };
    let mut l = Levels::EMPTY;
    let (mut n_free, mut n_occupied) = (0, 0);
    for w in 0..BLOCK_WORDS {
        let (f, o) = (free[w], occupied[w]);
        if f | o == 0 {
            continue;
        }
        n_free += f.count_ones() as usize;
        n_occupied += o.count_ones() as usize;
        for j in 0..8 {
            let (fb, ob) = ((f >> (8 * j)) & 0xff, (o >> (8 * j)) & 0xff);
            if fb | ob == 0 {
                continue;
            }
            // Selects, not branches: the patterns of a scan's cells are not predictable.
            let value = if ob == 0 {
                miss
            } else if fb == 0 {
                hit
            } else {
                mixed
            };
            let pruned = (fb | ob == 0xff) & ((fb == 0) | (ob == 0));
            let node = Node { value, children: if pruned { NONE } else { PENDING } };
            l.inner20[w] |= ((node.children != NONE) as u8) << j;
            l.n20[w][j] = node;
        }
        // `summarize` of the 8 nodes above, from the masks: 64 free or 64 occupied cells
        // prune, else the greater value present is the maximum.
        let pruned = (f == u64::MAX) | (o == u64::MAX);
        let value = if hit > miss {
            if o != 0 { hit } else { miss }
        } else if f != 0 {
            miss
        } else {
            hit
        };
        l.n19[w] = Node { value, children: if pruned { NONE } else { PENDING } };
    }
    let at_least = n_free * (miss >= threshold) as usize + n_occupied * (hit >= threshold) as usize;
    Some(finish_brick(&l, n_free + n_occupied, at_least, |w, j| {
        let (fb, ob) = ((free[w] >> (8 * j)) as u32 & 0xff, (occupied[w] >> (8 * j)) as u32 & 0xff);
        // Lane masks from a table, not branches (as above): 8 lanes the compiler vectorizes.
        let (o, f) = (&LANES[ob as usize], &LANES[fb as usize]);
        let (h, m, u) = (hit.to_bits(), miss.to_bits(), UNKNOWN.to_bits());
        Unit(std::array::from_fn(|k| u ^ (o[k] & (h ^ u)) ^ (f[k] & (m ^ u))))
    }))
}

/// The block's brick from its summarized levels, unless its depth-18 node prunes.
/// `leaves_of(w, j)` makes the 8 leaves below depth-20 node `j` of depth-19 node `w`.
#[inline(always)]
fn finish_brick(
    l: &Levels,
    known: usize,
    at_least: usize,
    leaves_of: impl Fn(usize, usize) -> Unit,
) -> BuiltBlock {
    let Levels { n19, n20, inner20, .. } = l;
    let summary = summarize(n19);
    if let Summary::Pruned(_) = summary {
        // Eight equal leaves at depth 19: the depth-18 node is a leaf, no brick.
        return BuiltBlock { summary, brick: None, known, at_least };
    }
    let len = 2
        + (0..BLOCK_WORDS)
            .filter(|&w| n19[w].children != NONE)
            .map(|w| 2 + inner20[w].count_ones() as usize)
            .sum::<usize>();
    let mut units = Vec::with_capacity(len);
    let values = |nodes: &[Node; 8]| Unit(nodes.map(|n| n.value.to_bits()));
    units.extend_from_slice(&[values(n19), Unit::CHILDLESS]);
    // The layout the change path makes: a depth-19 node's children, then their leaves.
    for w in 0..BLOCK_WORDS {
        if n19[w].children == NONE {
            continue;
        }
        let c19 = units.len();
        units[1].0[w] = c19 as u32;
        units.extend_from_slice(&[values(&n20[w]), Unit::CHILDLESS]);
        for j in 0..8 {
            if inner20[w] >> j & 1 == 0 {
                continue;
            }
            units[c19 + 1].0[j] = units.len() as u32;
            units.push(leaves_of(w, j));
        }
    }
    debug_assert_eq!(units.len(), len);
    BuiltBlock { summary, brick: Some(Brick::from_units(units)), known, at_least }
}

/// The digit of the depth-`d` node (1..=18) on the path to the depth-18 node `code`.
#[inline]
fn digit18(code: u64, d: usize) -> usize {
    ((code >> (3 * (BRICK_DEPTH - d))) & 7) as usize
}

impl Octree {
    /// Whether the tree holds nothing: just an unknown root.
    pub(super) fn is_bare(&self) -> bool {
        self.top.nodes.len() == 1 && self.top.nodes[0].children == NONE && self.bricks.is_empty()
    }

    /// Build the empty tree from `blocks` (strictly increasing codes), bottom-up: the tree
    /// [`Octree::apply_changes`] would build from the same blocks, node for node.
    pub(super) fn build_from_blocks(&mut self, blocks: Vec<CellBlock>) {
        debug_assert!(self.is_bare());
        let threshold = self.threshold();
        // Each block is dropped by the task that built it, not all by this thread after.
        let built: Vec<(u64, BuiltBlock)> = blocks
            .into_par_iter()
            .map(|b| (b.code, build_brick(&b.known, LoadedValues::Each(&b.values), threshold)))
            .collect();
        let with_brick = built.iter().filter(|b| b.1.brick.is_some()).count();
        self.place(built.into_iter(), with_brick);
    }

    /// [`Octree::build_from_blocks`] of a map file's `n` blocks read by `block(i, values)`:
    /// block `i`'s code, mask, and one value that every known cell holds, or `None` with
    /// the values decoded into `values` (a buffer per thread: no block's values outlive its
    /// build, and a block of one value is never spread into one per cell). Codes strictly
    /// increase and lie in the key range. `Err(i)`: block `i` is the first whose read
    /// failed, and the tree is left bare.
    pub(crate) fn build_from_file(
        &mut self,
        n: usize,
        block: &(dyn Fn(usize, &mut Vec<f32>) -> Option<ReadBlock> + Sync),
    ) -> Result<(), usize> {
        debug_assert!(self.is_bare());
        let threshold = self.threshold();
        let built: Vec<Option<(u64, BuiltBlock)>> = (0..n)
            .into_par_iter()
            .map_init(Vec::new, |values, i| {
                let (code, known, one) = block(i, values)?;
                let loaded = match one {
                    Some(v) => LoadedValues::One(v),
                    None => LoadedValues::Each(values),
                };
                Some((code, build_brick(&known, loaded, threshold)))
            })
            .collect();
        if let Some(i) = built.iter().position(Option::is_none) {
            return Err(i);
        }
        let with_brick = built.iter().flatten().filter(|b| b.1.brick.is_some()).count();
        self.place(built.into_iter().flatten(), with_brick);
        Ok(())
    }

    /// Place the built blocks (strictly increasing codes; `with_brick` of them did not prune)
    /// into the bare tree: the bricks, and the top arena in one pass that closes a node's 8
    /// children when the walk leaves it.
    fn place(&mut self, built: impl Iterator<Item = (u64, BuiltBlock)>, with_brick: usize) {
        self.bricks.reserve_exact(with_brick);
        // The open group of 8 children at each depth 1..=18 (index 0 unused).
        let mut groups = [[Node::EMPTY; 8]; BRICK_DEPTH + 1];
        let (mut known, mut at_least) = (0usize, 0usize);
        let mut prev: Option<u64> = None;
        for (code, b) in built {
            if let Some(p) = prev {
                // Close every group whose parent the walk leaves (deeper than the depth the
                // two blocks share).
                let shared = BRICK_DEPTH - 1 - ((63 - (p ^ code).leading_zeros()) / 3) as usize;
                for d in (shared + 2..=BRICK_DEPTH).rev() {
                    let node = self.close(&mut groups[d]);
                    groups[d - 1][digit18(p, d - 1)] = node;
                }
            }
            known += b.known;
            at_least += b.at_least;
            let node = match b.brick {
                Some(brick) => {
                    self.brick_bytes += brick.capacity_bytes();
                    self.bricks.push(brick);
                    // A depth-18 node holds 1 + its brick's index.
                    Node { value: parent(b.summary).value, children: self.bricks.len() as u32 }
                }
                None => parent(b.summary),
            };
            groups[BRICK_DEPTH][digit18(code, BRICK_DEPTH)] = node;
            prev = Some(code);
        }
        if let Some(p) = prev {
            for d in (2..=BRICK_DEPTH).rev() {
                let node = self.close(&mut groups[d]);
                groups[d - 1][digit18(p, d - 1)] = node;
            }
            self.top.nodes[0] = self.close(&mut groups[1]);
        }
        self.len = known;
        if let Some(t) = &mut self.tracked {
            t.at_least = at_least;
        }
    }

    /// The parent of the 8 nodes of `group`, which is left empty: a pruned leaf, or an inner
    /// node whose children are copied to the top arena.
    fn close(&mut self, group: &mut [Node; 8]) -> Node {
        let mut node = parent(summarize(group));
        if node.children != NONE {
            node.children = self.top.nodes.len() as u32;
            self.top.nodes.extend_from_slice(group);
        }
        *group = [Node::EMPTY; 8];
        node
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;
    use rmap_geom::{CellKey, Grid};

    use super::super::{NONE, ROOT, SetChange};
    use super::*;
    use crate::model::SensorModel;
    use crate::scan::{BLOCK_CELLS, BlockMask, InsertOptions, compute_scan_update};
    use crate::store::OccupancyStore;

    /// Every node depth first: its depth, its value (`None` when unknown), whether it has
    /// children. Two trees with the same shape are the same tree but for arena indices.
    fn shape(t: &Octree) -> Vec<(usize, Option<u32>, bool)> {
        let mut out = Vec::new();
        t.visit_nodes(ROOT, 0, &mut |n, d| {
            out.push((d, n.known().map(f32::to_bits), n.children != NONE))
        });
        out
    }

    /// The blocks a map file holds of `t`.
    fn blocks_of(t: &Octree) -> Vec<CellBlock> {
        let mut blocks = Vec::new();
        t.for_each_block(&mut |code, known, values| {
            blocks.push(CellBlock { code, known: *known, values: values.to_vec() })
        });
        blocks
    }

    /// The tree the change path builds from `blocks` (how `set_blocks` loaded before).
    fn by_changes(blocks: &[CellBlock], threshold: f32) -> Octree {
        let mut t = Octree::new();
        t.track_threshold(threshold);
        let changes: Vec<SetChange> = blocks
            .iter()
            .map(|b| SetChange { code: b.code, touched: b.known, values: &b.values })
            .collect();
        t.apply_changes(&changes);
        t
    }

    /// A map file's load: `blocks` into an empty tree tracking `threshold`.
    fn loaded(blocks: Vec<CellBlock>, threshold: f32) -> Octree {
        let mut t = Octree::new();
        t.track_threshold(threshold);
        t.set_blocks(blocks);
        t
    }

    /// The tree a map file's load builds from `blocks` ([`Octree::build_from_file`]): a
    /// block of one value handed over as that value, the others' values decoded.
    fn loaded_from_file(blocks: &[CellBlock], threshold: f32) -> Octree {
        let mut t = Octree::new();
        t.track_threshold(threshold);
        let read = |i: usize, values: &mut Vec<f32>| {
            let b: &CellBlock = &blocks[i];
            if b.values.iter().all(|v| v.to_bits() == b.values[0].to_bits()) {
                return Some((b.code, b.known, Some(b.values[0])));
            }
            values.clear();
            values.extend_from_slice(&b.values);
            Some((b.code, b.known, None))
        };
        t.build_from_file(blocks.len(), &read).unwrap();
        t
    }

    /// `got`, built bottom-up, is `want` node for node, with the same running totals, its
    /// byte count true, and no released block or brick (the change path's would show).
    fn assert_same_tree(got: &Octree, want: &Octree, threshold: f32) {
        assert_eq!(shape(got), shape(want));
        assert_eq!(got.len(), want.len());
        assert_eq!(got.count_split(threshold), want.count_split(threshold));
        assert_eq!(got.count_split(threshold), got.count_walked(threshold));
        let bytes: usize = got.bricks.iter().map(Brick::capacity_bytes).sum();
        assert_eq!(got.brick_bytes, bytes);
        assert!(got.top.free_blocks.is_empty() && got.free_bricks.is_empty());
    }

    #[test]
    fn a_loaded_map_is_the_inserted_tree_on_real_scans() {
        let Some(data) = rmap_testdata::data_dir() else { return };
        let model = SensorModel::default();
        let threshold = model.threshold_log();
        // Coarse cells, short rays and every third point, to keep the test quick.
        let cases = [("lidar/kitti_velodyne_000000.bin", 0.2, 12.0), ("uos_3dtk", 0.2, 10.0)];
        let mut whole_block = false;
        for (rel, res, range) in cases {
            let scans = rmap_io::read_all(data.join(rel), &rmap_io::ReadOptions::default())
                .unwrap_or_else(|e| panic!("{e}"));
            let grid = Grid::cubic(res).unwrap();
            let options = InsertOptions { max_range: Some(range), ..InsertOptions::default() };
            let mut inserted = Octree::new();
            inserted.track_threshold(threshold);
            for s in &scans {
                let points: Vec<_> = s.points.iter().step_by(2).copied().collect();
                let scan = compute_scan_update(&grid, &s.info.origin, &points, &options).unwrap();
                inserted.apply_scan(&scan, &model.hit(), &model.miss());
            }
            // Pruned nodes (a whole block in the KITTI frame; the proptest below prunes above
            // the blocks too).
            assert!(inserted.leaf_count() < inserted.len(), "{rel}");
            whole_block |=
                shape(&inserted).iter().any(|n| n.0 == BRICK_DEPTH && n.1.is_some() && !n.2);
            let blocks = blocks_of(&inserted);
            assert_same_tree(&loaded_from_file(&blocks, threshold), &inserted, threshold);
            assert_same_tree(&loaded(blocks, threshold), &inserted, threshold);
        }
        assert!(whole_block, "a whole block pruned");
    }

    const VALUES: [f32; 3] = [-0.4, 0.85, 2.0];

    /// Cells of 8 siblings (value indices into `VALUES`): none, all of one value, or any.
    fn eight() -> impl Strategy<Value = Vec<Option<u8>>> {
        prop_oneof![
            Just(vec![None; 8]),
            (0..3u8).prop_map(|v| vec![Some(v); 8]),
            prop::collection::vec(prop::option::of(0..3u8), 8),
        ]
    }

    /// A depth-19 node's 64 cells: none, all of one value, or 8 groups of 8.
    fn word() -> impl Strategy<Value = Vec<Option<u8>>> {
        prop_oneof![
            Just(vec![None; 64]),
            (0..3u8).prop_map(|v| vec![Some(v); 64]),
            prop::collection::vec(eight(), 8).prop_map(|g| g.concat()),
        ]
    }

    /// A block's 512 cells: all of one value, or 8 words, of any values or of one (most of
    /// a map file's blocks: the load builds them from the mask alone).
    fn block() -> impl Strategy<Value = Vec<Option<u8>>> {
        prop_oneof![
            (0..3u8).prop_map(|v| vec![Some(v); BLOCK_CELLS]),
            prop::collection::vec(word(), 8).prop_map(|w| w.concat()),
            (0..3u8, prop::collection::vec(word(), 8)).prop_map(|(v, w)| w
                .concat()
                .into_iter()
                .map(|c| c.map(|_| v))
                .collect()),
        ]
    }

    fn cell_block(code: u64, cells: &[Option<u8>]) -> Option<CellBlock> {
        let mut known = BlockMask::EMPTY;
        let mut values = Vec::new();
        for (bit, c) in cells.iter().enumerate() {
            if let Some(v) = c {
                known.set(bit);
                values.push(VALUES[*v as usize]);
            }
        }
        (!values.is_empty()).then_some(CellBlock { code, known, values })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]

        #[test]
        fn the_build_is_the_change_path_on_random_blocks(
            base in prop_oneof![
                Just(0u64),
                // Across the split of the root's children at the key origin.
                Just((CellKey::new(0, 0, 0).morton() >> 9) - 256),
                Just((1u64 << (3 * BRICK_DEPTH)) - 512),
            ],
            picked in prop::collection::btree_map(0u64..512, block(), 1..20),
            // 8 or 64 sibling blocks full of one value, pruned above the bricks.
            uniform in prop::option::of((0u64..8, prop_oneof![Just(8u64), Just(64)], 0..3u8)),
        ) {
            let mut cells = picked;
            if let Some((g, n, v)) = uniform {
                for c in g * n..(g + 1) * n {
                    cells.insert(c % 512, vec![Some(v); BLOCK_CELLS]);
                }
            }
            let blocks: Vec<CellBlock> =
                cells.iter().filter_map(|(c, cells)| cell_block(base + c, cells)).collect();
            let want = by_changes(&blocks, 0.0);
            assert_same_tree(&loaded_from_file(&blocks, 0.0), &want, 0.0);
            assert_same_tree(&loaded(blocks, 0.0), &want, 0.0);
        }

        /// The CPU's compilation of a block's build (x86-64-v3 where it has the features) is
        /// the portable one, unit for unit, for finite values and for NaN ones.
        #[test]
        fn the_builds_compilations_agree(cells in block(), nan_at in prop::option::of(0usize..BLOCK_CELLS)) {
            let Some(mut b) = cell_block(3, &cells) else { return Ok(()) };
            if let Some(at) = nan_at {
                let i = at % b.values.len();
                b.values[i] = f32::NAN;
            }
            let portable = build_cells(&b.known, &b.values, 0.5);
            let fast = build_brick(&b.known, LoadedValues::Each(&b.values), 0.5);
            let units = |x: &BuiltBlock| x.brick.as_ref().map(|b| b.units.clone());
            prop_assert_eq!(units(&portable), units(&fast));
            prop_assert_eq!((portable.known, portable.at_least), (fast.known, fast.at_least));
            let bits = |s: Summary| match s {
                Summary::Pruned(v) => (true, v.to_bits()),
                Summary::Max(v) => (false, v.to_bits()),
            };
            prop_assert_eq!(bits(portable.summary), bits(fast.summary));
        }

        /// Blocks that no map file holds (a value NaN, or values missing: unknown cells, as
        /// the change path sets them) take the general build, and still give its tree.
        #[test]
        fn the_build_is_the_change_path_on_blocks_with_unknown_values(
            picked in prop::collection::btree_map(0u64..64, block(), 1..8),
            holes in prop::collection::vec((0usize..BLOCK_CELLS, any::<bool>()), 8),
        ) {
            let mut blocks: Vec<CellBlock> =
                picked.iter().filter_map(|(c, cells)| cell_block(*c, cells)).collect();
            for (b, &(at, missing)) in blocks.iter_mut().zip(&holes) {
                if missing {
                    b.values.truncate(at.min(b.values.len() - 1));
                } else {
                    let i = at % b.values.len();
                    b.values[i] = f32::NAN;
                }
            }
            let want = by_changes(&blocks, 0.5);
            assert_same_tree(&loaded(blocks, 0.5), &want, 0.5);
        }
    }

    #[test]
    fn blocks_over_known_cells_take_the_change_path() {
        let mut t = Octree::new();
        t.set(CellKey::new(1, 2, 3), 0.5);
        t.set(CellKey::new(9, 2, 3), 0.5);
        let key = CellKey::new(1, 2, 3).morton();
        let known = BlockMask::single(key as usize & (BLOCK_CELLS - 1));
        t.set_blocks(vec![CellBlock { code: key >> 9, known, values: vec![-1.5] }]);
        assert_eq!(t.get(CellKey::new(1, 2, 3)), Some(-1.5));
        assert_eq!(t.get(CellKey::new(9, 2, 3)), Some(0.5));
        assert_eq!(t.len(), 2);
    }
}
