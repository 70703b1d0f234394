use crate::{Point3, Vector3};

/// An axis-aligned box with inclusive bounds `min ≤ p ≤ max`.
///
/// An *empty* box has `min > max` on every axis, so extending it by the first
/// point gives the degenerate box of that point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb3 {
    /// Lower corner.
    pub min: Point3,
    /// Upper corner.
    pub max: Point3,
}

impl Aabb3 {
    /// A box from its two corners (not reordered).
    pub fn new(min: Point3, max: Point3) -> Self {
        Aabb3 { min, max }
    }

    /// The empty box (contains nothing; the identity for [`Aabb3::extend`]).
    pub fn empty() -> Self {
        let inf = f64::INFINITY;
        Aabb3 { min: Point3::new(inf, inf, inf), max: Point3::new(-inf, -inf, -inf) }
    }

    /// The smallest box holding every point (empty for no points).
    pub fn from_points<'a>(points: impl IntoIterator<Item = &'a Point3>) -> Self {
        let mut b = Self::empty();
        for p in points {
            b.extend(p);
        }
        b
    }

    /// True when the box holds no point.
    pub fn is_empty(&self) -> bool {
        self.min.x > self.max.x || self.min.y > self.max.y || self.min.z > self.max.z
    }

    /// Grow the box to hold `p`.
    #[inline]
    pub fn extend(&mut self, p: &Point3) {
        self.min = self.min.inf(p);
        self.max = self.max.sup(p);
    }

    /// Grow the box to hold `other`.
    pub fn merge(&mut self, other: &Aabb3) {
        if !other.is_empty() {
            self.min = self.min.inf(&other.min);
            self.max = self.max.sup(&other.max);
        }
    }

    /// Edge lengths (zero for an empty box).
    pub fn extent(&self) -> Vector3 {
        if self.is_empty() { Vector3::zeros() } else { self.max - self.min }
    }

    /// Volume in m³ (zero for an empty or flat box).
    pub fn volume(&self) -> f64 {
        let e = self.extent();
        e.x * e.y * e.z
    }

    /// Centre of the box.
    pub fn center(&self) -> Point3 {
        nalgebra::center(&self.min, &self.max)
    }

    /// True when `p` lies inside or on the boundary.
    #[inline]
    pub fn contains(&self, p: &Point3) -> bool {
        p.x >= self.min.x
            && p.x <= self.max.x
            && p.y >= self.min.y
            && p.y <= self.max.y
            && p.z >= self.min.z
            && p.z <= self.max.z
    }

    /// True when the two boxes share at least one point.
    pub fn intersects(&self, o: &Aabb3) -> bool {
        self.min.x <= o.max.x
            && o.min.x <= self.max.x
            && self.min.y <= o.max.y
            && o.min.y <= self.max.y
            && self.min.z <= o.max.z
            && o.min.z <= self.max.z
    }

    /// The box grown by `d` on every side.
    pub fn inflated(&self, d: f64) -> Aabb3 {
        let v = Vector3::new(d, d, d);
        Aabb3 { min: self.min - v, max: self.max + v }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_box_grows_to_its_points() {
        let mut b = Aabb3::empty();
        assert!(b.is_empty());
        assert_eq!(b.volume(), 0.0);
        b.extend(&Point3::new(1.0, -1.0, 2.0));
        assert!(!b.is_empty());
        assert_eq!(b.volume(), 0.0);
        b.extend(&Point3::new(3.0, 1.0, 3.0));
        assert_eq!(b.extent(), Vector3::new(2.0, 2.0, 1.0));
        assert_eq!(b.center(), Point3::new(2.0, 0.0, 2.5));
    }

    #[test]
    fn intersection_is_inclusive() {
        let a = Aabb3::new(Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 1.0, 1.0));
        let b = Aabb3::new(Point3::new(1.0, 1.0, 1.0), Point3::new(2.0, 2.0, 2.0));
        let c = Aabb3::new(Point3::new(1.5, 0.0, 0.0), Point3::new(2.0, 1.0, 1.0));
        assert!(a.intersects(&b));
        assert!(!a.intersects(&c));
        assert!(a.inflated(0.5).intersects(&c));
    }
}
