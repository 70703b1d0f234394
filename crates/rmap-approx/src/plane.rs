//! Planes and the projection along a plane's dominant normal axis.

use rmap_geom::{Point3, Vector3};

use crate::geom2::Point2;

/// A plane n·x = offset with a unit normal n.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// Unit normal.
    pub normal: Vector3,
    /// Signed distance of the plane from the origin along the normal.
    pub offset: f64,
}

impl Plane {
    /// The plane through `point` with normal `normal` (normalised here);
    /// `None` for a zero or non-finite normal.
    pub fn from_point_normal(point: &Point3, normal: &Vector3) -> Option<Plane> {
        let n = normal.try_normalize(f64::MIN_POSITIVE)?;
        if !n.iter().all(|c| c.is_finite()) {
            return None;
        }
        Some(Plane { normal: n, offset: n.dot(&point.coords) })
    }

    /// Signed distance of `p` from the plane.
    pub fn distance(&self, p: &Point3) -> f64 {
        self.normal.dot(&p.coords) - self.offset
    }
}

/// Projection of a plane onto the coordinate plane orthogonal to its dominant
/// normal axis `w`: a point keeps its coordinates `(u, v)` on the other two
/// axes, and `w` is recovered from the plane when lifting back. Areas shrink
/// by |n_w| in projection (see [`Projection::area_scale`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    /// The plane.
    pub plane: Plane,
    /// The dropped axis (0 = x, 1 = y, 2 = z): the normal's largest component.
    pub drop_axis: usize,
    /// The kept axes, in increasing order.
    pub kept: [usize; 2],
}

impl Projection {
    /// The projection of `plane` along its dominant axis (ties prefer z, then y).
    pub fn new(plane: Plane) -> Projection {
        let a = plane.normal.map(f64::abs);
        let drop_axis = if a.z >= a.x && a.z >= a.y {
            2
        } else if a.y >= a.x {
            1
        } else {
            0
        };
        let kept = match drop_axis {
            0 => [1, 2],
            1 => [0, 2],
            _ => [0, 1],
        };
        Projection { plane, drop_axis, kept }
    }

    /// The projected coordinates of `p`.
    pub fn project(&self, p: &Point3) -> Point2 {
        [p[self.kept[0]], p[self.kept[1]]]
    }

    /// The point of the plane over `q`.
    pub fn lift(&self, q: Point2) -> Point3 {
        let n = &self.plane.normal;
        let w = (self.plane.offset - n[self.kept[0]] * q[0] - n[self.kept[1]] * q[1])
            / n[self.drop_axis];
        let mut p = Point3::origin();
        p[self.kept[0]] = q[0];
        p[self.kept[1]] = q[1];
        p[self.drop_axis] = w;
        p
    }

    /// Factor from projected area to area on the plane: 1 / |n_w| (≤ √3).
    pub fn area_scale(&self) -> f64 {
        1.0 / self.plane.normal[self.drop_axis].abs()
    }
}
