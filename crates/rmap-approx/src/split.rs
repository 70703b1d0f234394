//! The density splitting of the thesis's Fig. 3.5, generic over the dimension
//! (3 for clouds, 2 for points projected onto a plane, section 4.2).
//!
//! Points are partitioned in place inside one buffer; a node is a range of it.
//! Nodes are visited depth-first with an explicit stack, children in a fixed
//! order (axis 0 most significant: low-x children before high-x ones, then y,
//! then z), so the output order is fixed and independent of threads.

/// A stored box: lower and upper corner and the number of points inside.
pub(crate) type LeafBox<const D: usize> = ([f64; D], [f64; D], usize);

/// What the splitting produced, in depth-first order.
pub(crate) struct SplitOutput<const D: usize> {
    pub boxes: Vec<LeafBox<D>>,
    pub undefined: Vec<[f64; D]>,
    /// End offset in `undefined` of each undefined leaf's points.
    pub undefined_ends: Vec<usize>,
}

impl<const D: usize> SplitOutput<D> {
    fn push_undefined(&mut self, pts: &[[f64; D]]) {
        if pts.is_empty() {
            return;
        }
        self.undefined.extend_from_slice(pts);
        self.undefined_ends.push(self.undefined.len());
    }

    fn new() -> Self {
        SplitOutput { boxes: Vec::new(), undefined: Vec::new(), undefined_ends: Vec::new() }
    }

    #[cfg(feature = "parallel")]
    fn append(&mut self, mut other: SplitOutput<D>) {
        let base = self.undefined.len();
        self.undefined_ends.extend(other.undefined_ends.iter().map(|e| e + base));
        self.boxes.append(&mut other.boxes);
        self.undefined.append(&mut other.undefined);
    }
}

/// Thresholds of the splitting: density β (points per unit of measure) and
/// the minimum measure ω (volume in 3D, area in 2D).
#[derive(Clone, Copy)]
pub(crate) struct Thresholds {
    pub beta: f64,
    pub omega: f64,
}

/// Bounding box of a non-empty slice.
#[inline]
pub(crate) fn bounds<const D: usize>(pts: &[[f64; D]]) -> ([f64; D], [f64; D]) {
    let mut lo = [f64::INFINITY; D];
    let mut hi = [f64::NEG_INFINITY; D];
    for p in pts {
        for k in 0..D {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (lo, hi)
}

/// Product of the edge lengths (volume in 3D, area in 2D).
#[inline]
pub(crate) fn measure<const D: usize>(lo: &[f64; D], hi: &[f64; D]) -> f64 {
    (0..D).map(|k| hi[k] - lo[k]).product()
}

/// What to do with one node.
enum Decision<const D: usize> {
    Undefined,
    Store([f64; D], [f64; D]),
    Split([f64; D], [f64; D]),
}

#[inline]
fn decide<const D: usize>(pts: &[[f64; D]], t: Thresholds) -> Decision<D> {
    if pts.len() <= 3 {
        return Decision::Undefined;
    }
    let (lo, hi) = bounds(pts);
    let v = measure(&lo, &hi);
    // A flat, linear or single-point box has measure 0 ≤ ω: it is stored, so
    // duplicates and degenerate boxes never recurse. Otherwise v > ω ≥ 0 and
    // the density is a finite division.
    if v <= t.omega || pts.len() as f64 / v >= t.beta {
        Decision::Store(lo, hi)
    } else {
        Decision::Split(lo, hi)
    }
}

/// Move the points with `p[axis]` on the upper side of `c` to the end; return
/// the count of the lower side. Deterministic (a Hoare partition).
#[inline]
fn partition<const D: usize>(
    pts: &mut [[f64; D]],
    axis: usize,
    c: f64,
    upper_inclusive: bool,
) -> usize {
    let is_upper = |p: &[f64; D]| if upper_inclusive { p[axis] >= c } else { p[axis] > c };
    let mut i = 0;
    let mut j = pts.len();
    loop {
        while i < j && !is_upper(&pts[i]) {
            i += 1;
        }
        while i < j && is_upper(&pts[j - 1]) {
            j -= 1;
        }
        if i + 1 >= j {
            return i;
        }
        pts.swap(i, j - 1);
        i += 1;
        j -= 1;
    }
}

/// Split a node's points into its 2^D children about the centre of its box
/// `[lo, hi]` (which has positive extent on every axis); returns the child
/// ranges, relative to `pts`, in the fixed child order.
///
/// The split value of an axis is the centre; a point goes up when it is
/// above it, or at it when rounding put the centre onto the upper bound (an
/// extent of one ulp). Either way the lowest point goes down and the highest
/// up, so every child has fewer points than its parent: the recursion ends
/// after at most n levels, whatever the input.
fn split_children<const D: usize>(pts: &mut [[f64; D]], lo: &[f64; D], hi: &[f64; D]) -> Children {
    debug_assert!(D <= 3);
    let mut ranges = [(0usize, 0usize); 8];
    ranges[0] = (0, pts.len());
    let mut len = 1;
    for k in 0..D {
        let c = lo[k] + (hi[k] - lo[k]) * 0.5;
        let upper_inclusive = c >= hi[k];
        // Expand in place from the back: range i becomes ranges 2i and 2i+1.
        for i in (0..len).rev() {
            let (s, e) = ranges[i];
            let m = s + partition(&mut pts[s..e], k, c, upper_inclusive);
            ranges[2 * i] = (s, m);
            ranges[2 * i + 1] = (m, e);
        }
        len *= 2;
    }
    Children { ranges, len }
}

/// The child ranges of a node (2^D of them, D ≤ 3), without allocating.
struct Children {
    ranges: [(usize, usize); 8],
    len: usize,
}

impl Children {
    fn as_slice(&self) -> &[(usize, usize)] {
        &self.ranges[..self.len]
    }
}

/// Approximate `pts` (reordered in place) sequentially, appending to `out`.
fn run_sequential<const D: usize>(pts: &mut [[f64; D]], t: Thresholds, out: &mut SplitOutput<D>) {
    let mut stack: Vec<(usize, usize)> = vec![(0, pts.len())];
    while let Some((s, e)) = stack.pop() {
        let node = &mut pts[s..e];
        match decide(node, t) {
            Decision::Undefined => out.push_undefined(node),
            Decision::Store(lo, hi) => out.boxes.push((lo, hi, node.len())),
            Decision::Split(lo, hi) => {
                let children = split_children(node, &lo, &hi);
                // Reverse, so the first child is popped (visited) first.
                for &(cs, ce) in children.as_slice().iter().rev() {
                    if ce > cs {
                        stack.push((s + cs, s + ce));
                    }
                }
            }
        }
    }
}

/// Nodes with fewer points than this are not worth a task of their own.
#[cfg(feature = "parallel")]
const PARALLEL_MIN_POINTS: usize = 32_768;

#[cfg(feature = "parallel")]
fn run_parallel<const D: usize>(pts: &mut [[f64; D]], t: Thresholds) -> SplitOutput<D> {
    use rayon::prelude::*;
    let mut out = SplitOutput::new();
    if pts.len() < PARALLEL_MIN_POINTS {
        run_sequential(pts, t, &mut out);
        return out;
    }
    match decide(pts, t) {
        Decision::Undefined => out.push_undefined(pts),
        Decision::Store(lo, hi) => out.boxes.push((lo, hi, pts.len())),
        Decision::Split(lo, hi) => {
            let children = split_children(pts, &lo, &hi);
            // Cut the buffer into the children's disjoint slices, in order.
            let mut slices = Vec::with_capacity(children.len);
            let mut rest = pts;
            let mut offset = 0;
            for &(s, e) in children.as_slice() {
                let (_, tail) = rest.split_at_mut(s - offset);
                let (child, tail) = tail.split_at_mut(e - s);
                slices.push(child);
                rest = tail;
                offset = e;
            }
            // Each subtree's depth-first output is contiguous in the
            // sequential order: concatenating in child order reproduces it.
            let parts: Vec<SplitOutput<D>> =
                slices.into_par_iter().map(|c| run_parallel(c, t)).collect();
            for p in parts {
                out.append(p);
            }
        }
    }
    out
}

/// Run the splitting on `pts` (reordered in place).
pub(crate) fn density_split<const D: usize>(
    pts: &mut [[f64; D]],
    t: Thresholds,
    parallel: bool,
) -> SplitOutput<D> {
    #[cfg(feature = "parallel")]
    if parallel {
        return run_parallel(pts, t);
    }
    let _ = parallel;
    let mut out = SplitOutput::new();
    run_sequential(pts, t, &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partition_puts_upper_points_last() {
        let mut p = [[3.0], [0.0], [2.0], [1.0], [5.0]];
        let m = partition(&mut p, 0, 1.5, false);
        assert_eq!(m, 2);
        assert!(p[..m].iter().all(|q| q[0] <= 1.5));
        assert!(p[m..].iter().all(|q| q[0] > 1.5));
    }

    #[test]
    fn a_point_at_the_centre_goes_to_the_lower_half() {
        // Box [0, 2] x [0, 2]: the centre (1, 1) itself is in the lower-left child, the points
        // one ulp above it on an axis in the child that is upper on that axis.
        let up = f64::from_bits(1.0f64.to_bits() + 1);
        let mut p = [[1.0, 1.0], [0.0, 0.0], [2.0, 2.0], [up, 1.0], [1.0, up]];
        let ch = split_children(&mut p, &[0.0, 0.0], &[2.0, 2.0]);
        let child_of = |q: [f64; 2]| {
            let i = p.iter().position(|x| *x == q).unwrap();
            ch.as_slice().iter().position(|&(s, e)| (s..e).contains(&i)).unwrap()
        };
        // Child order: x splits first, so child 2 = upper on x, child 1 = upper on y.
        assert_eq!(child_of([1.0, 1.0]), 0);
        assert_eq!(child_of([0.0, 0.0]), 0);
        assert_eq!(child_of([up, 1.0]), 2);
        assert_eq!(child_of([1.0, up]), 1);
        assert_eq!(child_of([2.0, 2.0]), 3);
    }

    #[test]
    fn one_ulp_extent_still_splits() {
        let a = 1.0f64;
        let b = f64::from_bits(a.to_bits() + 1);
        let mut p = [[a, a], [b, b], [a, b], [b, a]];
        let (lo, hi) = bounds(&p);
        let ch = split_children(&mut p, &lo, &hi);
        assert!(ch.as_slice().iter().all(|&(s, e)| e - s == 1), "{:?}", ch.as_slice());
    }
}
