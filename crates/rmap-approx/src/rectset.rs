//! A set of axis-aligned cuboids in an R-tree (rstar), for collision checks.

use rmap_geom::{Aabb3, Point3};
use rstar::primitives::{GeomWithData, Rectangle};
use rstar::{AABB, RTree, RTreeNode};

use crate::error::{Error, Result, check_finite};

type Entry = GeomWithData<Rectangle<[f64; 3]>, usize>;

/// Axis-aligned cuboids (closed boxes) indexed by an R-tree. Rectangles keep
/// the indices they were given in; queries answer indices in increasing order.
#[derive(Debug, Clone)]
pub struct RectSet {
    rects: Vec<Aabb3>,
    tree: RTree<Entry>,
}

fn corners(b: &Aabb3) -> ([f64; 3], [f64; 3]) {
    ([b.min.x, b.min.y, b.min.z], [b.max.x, b.max.y, b.max.z])
}

fn envelope(b: &Aabb3) -> AABB<[f64; 3]> {
    let (lo, hi) = corners(b);
    AABB::from_corners(lo, hi)
}

impl RectSet {
    /// Index `rects` (bulk-loaded). Empty boxes are kept in the list but
    /// never found by a query.
    pub fn new(rects: Vec<Aabb3>) -> RectSet {
        let entries = rects
            .iter()
            .enumerate()
            .filter(|(_, b)| !b.is_empty())
            .map(|(i, b)| {
                let (lo, hi) = corners(b);
                GeomWithData::new(Rectangle::from_corners(lo, hi), i)
            })
            .collect();
        RectSet { rects, tree: RTree::bulk_load(entries) }
    }

    /// Number of rectangles.
    pub fn len(&self) -> usize {
        self.rects.len()
    }

    /// True when there is no rectangle.
    pub fn is_empty(&self) -> bool {
        self.rects.is_empty()
    }

    /// The rectangles, by index.
    pub fn rects(&self) -> &[Aabb3] {
        &self.rects
    }

    /// Indices of the rectangles holding `p` (boundary included), increasing.
    pub fn containing(&self, p: &Point3) -> Vec<usize> {
        self.intersecting(&Aabb3::new(*p, *p))
    }

    /// The lowest index of a rectangle holding `p`, if any.
    pub fn first_containing(&self, p: &Point3) -> Option<usize> {
        self.containing(p).first().copied()
    }

    /// True when some rectangle holds `p`.
    pub fn is_inside(&self, p: &Point3) -> bool {
        self.tree.locate_in_envelope_intersecting(envelope(&Aabb3::new(*p, *p))).next().is_some()
    }

    /// Indices of the rectangles sharing a point with `b`, increasing.
    pub fn intersecting(&self, b: &Aabb3) -> Vec<usize> {
        let mut v: Vec<usize> =
            self.tree.locate_in_envelope_intersecting(envelope(b)).map(|e| e.data).collect();
        v.sort_unstable();
        v
    }

    /// The thesis's inflated obstacles: every rectangle grown by `d` m on
    /// every side (d ≥ 0), indices kept.
    pub fn inflate(&self, d: f64) -> Result<RectSet> {
        check_finite("inflate", d)?;
        if d < 0.0 {
            return Err(Error::InvalidParameter {
                name: "inflate",
                value: d,
                reason: "must be ≥ 0",
            });
        }
        Ok(RectSet::new(
            self.rects.iter().map(|b| if b.is_empty() { *b } else { b.inflated(d) }).collect(),
        ))
    }

    /// Heap and inline bytes of the set: the R-tree's nodes (each parent's
    /// child array counted at its length — rstar does not expose capacities,
    /// so this is a lower bound for its buffers) plus the rectangle list.
    pub fn memory_bytes(&self) -> usize {
        fn node_bytes(children: &[RTreeNode<Entry>]) -> usize {
            let mut n = std::mem::size_of_val(children);
            for c in children {
                if let RTreeNode::Parent(p) = c {
                    n += node_bytes(p.children());
                }
            }
            n
        }
        std::mem::size_of::<Self>()
            + node_bytes(self.tree.root().children())
            + self.rects.capacity() * std::mem::size_of::<Aabb3>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn b(lo: [f64; 3], hi: [f64; 3]) -> Aabb3 {
        Aabb3::new(Point3::from(lo), Point3::from(hi))
    }

    #[test]
    fn queries_find_the_right_boxes() {
        let s = RectSet::new(vec![
            b([0.0; 3], [1.0; 3]),
            b([2.0, 0.0, 0.0], [3.0, 1.0, 1.0]),
            b([0.5; 3], [2.5; 3]),
        ]);
        assert_eq!(s.containing(&Point3::new(0.75, 0.75, 0.75)), vec![0, 2]);
        assert_eq!(s.containing(&Point3::new(1.0, 1.0, 1.0)), vec![0, 2]);
        assert_eq!(s.first_containing(&Point3::new(2.9, 0.1, 0.1)), Some(1));
        assert!(!s.is_inside(&Point3::new(1.5, 0.1, 0.1)));
        assert_eq!(s.intersecting(&b([1.2, 0.0, 0.0], [1.9, 0.4, 0.4])), Vec::<usize>::new());
        let fat = s.inflate(0.2).unwrap();
        assert_eq!(fat.containing(&Point3::new(1.1, 0.1, 0.1)), vec![0]);
        assert!(s.inflate(-1.0).is_err());
        assert!(s.memory_bytes() > 3 * std::mem::size_of::<Aabb3>());
    }
}
