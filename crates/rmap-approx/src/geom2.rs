//! Plane-side 2D geometry: signed area, convex hull, clipping to an
//! axis-aligned rectangle, simplicity test.

/// A 2D point (projected coordinates).
pub type Point2 = [f64; 2];

/// Signed area (shoelace): positive for counter-clockwise vertices.
pub fn signed_area(poly: &[Point2]) -> f64 {
    let n = poly.len();
    if n < 3 {
        return 0.0;
    }
    let mut s = 0.0;
    for i in 0..n {
        let a = poly[i];
        let b = poly[(i + 1) % n];
        s += a[0] * b[1] - b[0] * a[1];
    }
    0.5 * s
}

/// Bounding rectangle of a non-empty polygon: (lower, upper).
pub fn bounding_rect(poly: &[Point2]) -> (Point2, Point2) {
    crate::split::bounds(poly)
}

fn cross(o: Point2, a: Point2, b: Point2) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// Convex hull by Andrew's monotone chain, counter-clockwise, without
/// collinear vertices. Fewer than 3 distinct points give what there is.
pub fn convex_hull(points: &[Point2]) -> Vec<Point2> {
    let mut p: Vec<Point2> = points.to_vec();
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let mut hull: Vec<Point2> = Vec::with_capacity(2 * p.len());
    for &q in &p {
        while hull.len() >= 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0 {
            hull.pop();
        }
        hull.push(q);
    }
    let lower_len = hull.len() + 1;
    for &q in p.iter().rev().skip(1) {
        while hull.len() >= lower_len && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0
        {
            hull.pop();
        }
        hull.push(q);
    }
    hull.pop();
    hull
}

/// Clip `poly` to the rectangle `[lo, hi]` (Sutherland–Hodgman against its
/// four edges). Exact for a convex polygon; for a simple non-convex one the
/// result may carry zero-width bridges along the rectangle's edges, which
/// change neither its area nor its bounding rectangle.
pub fn clip_to_rect(poly: &[Point2], lo: Point2, hi: Point2) -> Vec<Point2> {
    let mut out = poly.to_vec();
    // (axis, bound, keep the side ≥ bound?)
    for (axis, bound, keep_above) in
        [(0, lo[0], true), (0, hi[0], false), (1, lo[1], true), (1, hi[1], false)]
    {
        if out.is_empty() {
            break;
        }
        let inside = |p: &Point2| if keep_above { p[axis] >= bound } else { p[axis] <= bound };
        let input = std::mem::take(&mut out);
        let n = input.len();
        for i in 0..n {
            let cur = input[i];
            let prev = input[(i + n - 1) % n];
            let (cin, pin) = (inside(&cur), inside(&prev));
            if cin != pin {
                // The crossing with the line p[axis] = bound, the bound kept exact.
                let t = (bound - prev[axis]) / (cur[axis] - prev[axis]);
                let mut x = [prev[0] + t * (cur[0] - prev[0]), prev[1] + t * (cur[1] - prev[1])];
                x[axis] = bound;
                let o = 1 - axis;
                x[o] = x[o].clamp(prev[o].min(cur[o]), prev[o].max(cur[o]));
                out.push(x);
            }
            if cin {
                out.push(cur);
            }
        }
    }
    out
}

fn orient(a: Point2, b: Point2, c: Point2) -> i8 {
    let v = cross(a, b, c);
    if v > 0.0 {
        1
    } else if v < 0.0 {
        -1
    } else {
        0
    }
}

fn on_segment(a: Point2, b: Point2, p: Point2) -> bool {
    p[0] >= a[0].min(b[0])
        && p[0] <= a[0].max(b[0])
        && p[1] >= a[1].min(b[1])
        && p[1] <= a[1].max(b[1])
}

/// True when the closed segments ab and cd share a point.
fn segments_touch(a: Point2, b: Point2, c: Point2, d: Point2) -> bool {
    let (o1, o2, o3, o4) = (orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b));
    if o1 != o2 && o3 != o4 && o1 != 0 && o2 != 0 && o3 != 0 && o4 != 0 {
        return true;
    }
    (o1 == 0 && on_segment(a, b, c))
        || (o2 == 0 && on_segment(a, b, d))
        || (o3 == 0 && on_segment(c, d, a))
        || (o4 == 0 && on_segment(c, d, b))
}

/// The first pair of edges (i, j) that touch although they are not
/// neighbours, or `None` for a simple polygon. O(n²): polygons are small.
pub fn self_intersection(poly: &[Point2]) -> Option<(usize, usize)> {
    let n = poly.len();
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        for j in i + 1..n {
            // Neighbouring edges share a vertex by construction.
            if j == i + 1 || (i == 0 && j == n - 1) {
                continue;
            }
            let (c, d) = (poly[j], poly[(j + 1) % n]);
            if segments_touch(a, b, c, d) {
                return Some((i, j));
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hull_of_square_with_inner_points() {
        let pts = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.5], [0.5, 0.0]];
        let h = convex_hull(&pts);
        assert_eq!(h.len(), 4);
        assert_eq!(signed_area(&h), 1.0);
    }

    #[test]
    fn clipping_a_triangle_to_quadrants_keeps_its_area() {
        let tri = [[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]];
        let total: f64 = [
            ([0.0, 0.0], [1.0, 1.0]),
            ([1.0, 0.0], [2.0, 1.0]),
            ([0.0, 1.0], [1.0, 2.0]),
            ([1.0, 1.0], [2.0, 2.0]),
        ]
        .iter()
        .map(|&(lo, hi)| signed_area(&clip_to_rect(&tri, lo, hi)))
        .sum();
        assert!((total - 2.0).abs() < 1e-12, "{total}");
        assert_eq!(signed_area(&clip_to_rect(&tri, [1.0, 1.0], [2.0, 2.0])), 0.0);
    }

    #[test]
    fn bow_tie_is_self_intersecting() {
        let bow = [[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]];
        assert!(self_intersection(&bow).is_some());
        assert!(self_intersection(&[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]).is_none());
        // A vertex touching a non-adjacent edge.
        assert!(self_intersection(&[[0.0, 0.0], [2.0, 0.0], [1.0, 0.0], [1.0, 1.0]]).is_some());
    }
}
