//! Chapter 4: rectangles on planes — convex polygon splitting (Fig. 4.1) and
//! the 2D density approximation of planar segments (section 4.2).

use rmap_geom::{Aabb3, Point3, Vector3};

use crate::error::{Error, Result, check_finite};
use crate::geom2::{self, Point2};
use crate::plane::{Plane, Projection};
use crate::split::{Thresholds, bounds, density_split, measure};

/// A rectangle on a plane, stored as the axis-aligned cuboid around it.
///
/// The rectangle is axis-aligned in the projection along the plane's dominant
/// normal axis; its four corners lie on the plane. `bounds` is the box of the
/// corners: flat along the dropped axis when the plane is orthogonal to a
/// coordinate axis, otherwise as thick as the plane's tilt over the rectangle
/// (so it always holds the planar patch and can serve collision checks).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarRect {
    /// The cuboid holding the rectangle.
    pub bounds: Aabb3,
    /// The corners on the plane (counter-clockwise in the projection).
    pub corners: [Point3; 4],
    /// Index of the polygon or segment it came from.
    pub source: usize,
    /// The plane of that polygon or segment.
    pub plane: Plane,
    /// The projection's dropped axis (0 = x, 1 = y, 2 = z).
    pub axis: usize,
    /// Area of the rectangle on its plane, m².
    pub area: f64,
    /// Points inside (density mode; 0 in polygon mode).
    pub points: usize,
}

/// The rectangles of one or more planar shapes and their areas (m², on the planes).
#[derive(Debug, Clone, Default)]
pub struct PlanarApproximation {
    /// The rectangles, shape by shape, each shape's in depth-first order.
    pub rects: Vec<PlanarRect>,
    /// Area of the shapes (polygon mode: the polygons; density mode: not
    /// known, the sum of the convex hulls is the usual over-estimate).
    pub shape_area: f64,
    /// Area of the convex hulls of the shapes.
    pub hull_area: f64,
    /// Area of the rectangles.
    pub rect_area: f64,
    /// Polygon mode: area of the pieces dropped for being smaller than γ.
    pub dropped_area: f64,
    /// Density mode: points of nodes with ≤ 3 points.
    pub undefined: Vec<Point3>,
    /// Density mode: number of input points.
    pub input_points: usize,
}

impl PlanarApproximation {
    /// Append another shape's approximation.
    pub fn append(&mut self, mut other: PlanarApproximation) {
        self.rects.append(&mut other.rects);
        self.shape_area += other.shape_area;
        self.hull_area += other.hull_area;
        self.rect_area += other.rect_area;
        self.dropped_area += other.dropped_area;
        self.undefined.append(&mut other.undefined);
        self.input_points += other.input_points;
    }
}

fn rect_on_plane(
    proj: &Projection,
    lo: Point2,
    hi: Point2,
    source: usize,
    points: usize,
) -> PlanarRect {
    let corners = [lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]].map(|q| proj.lift(q));
    PlanarRect {
        bounds: Aabb3::from_points(corners.iter()),
        corners,
        source,
        plane: proj.plane,
        axis: proj.drop_axis,
        area: measure(&lo, &hi) * proj.area_scale(),
        points,
    }
}

/// A validated planar polygon: its plane, projection and projected vertices.
#[derive(Debug, Clone)]
pub struct PlanarPolygon {
    /// Index of the polygon in its input.
    pub index: usize,
    /// The plane and its projection.
    pub projection: Projection,
    /// The vertices in projected coordinates.
    pub vertices: Vec<Point2>,
    /// The polygon's area on its plane, m².
    pub area: f64,
}

impl PlanarPolygon {
    /// Check and project a polygon given by its 3D vertices in order (a
    /// closing copy of the first vertex and repeated vertices are dropped).
    ///
    /// Errors: fewer than 3 distinct vertices, a non-finite coordinate,
    /// collinear vertices, a vertex farther than `planarity_tolerance` (m)
    /// from the best plane, or crossing or touching edges.
    pub fn new(
        index: usize,
        vertices: &[Point3],
        planarity_tolerance: f64,
    ) -> Result<PlanarPolygon> {
        let bad = |reason: String| Error::InvalidPolygon { index, reason };
        if let Some(k) = vertices.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(bad(format!("vertex {k} has a non-finite coordinate")));
        }
        let mut v: Vec<Point3> = Vec::with_capacity(vertices.len());
        for p in vertices {
            if v.last() != Some(p) {
                v.push(*p);
            }
        }
        while v.len() > 1 && v.first() == v.last() {
            v.pop();
        }
        if v.len() < 3 {
            return Err(bad(format!("{} distinct vertices; a polygon needs at least 3", v.len())));
        }
        // The least-squares plane of the vertices (not Newell's normal, which
        // vanishes for a bow tie that should be reported as self-intersecting).
        let centroid = Point3::from(v.iter().map(|p| p.coords).sum::<Vector3>() / v.len() as f64);
        let mut cov = rmap_geom::Matrix3::zeros();
        for p in &v {
            let d = p - centroid;
            cov += d * d.transpose();
        }
        let eig = cov.symmetric_eigen();
        let normal = eig.eigenvectors.column(eig.eigenvalues.imin()).into_owned();
        let plane = Plane::from_point_normal(&centroid, &normal)
            .ok_or_else(|| bad("degenerate: no plane fits its vertices".into()))?;
        for (k, p) in v.iter().enumerate() {
            let d = plane.distance(p).abs();
            if d > planarity_tolerance {
                return Err(bad(format!(
                    "not planar: vertex {k} is {d:.3e} m off the polygon's plane (tolerance {planarity_tolerance:e} m)"
                )));
            }
        }
        let projection = Projection::new(plane);
        let vertices: Vec<Point2> = v.iter().map(|p| projection.project(p)).collect();
        if let Some((i, j)) = geom2::self_intersection(&vertices) {
            return Err(bad(format!("self-intersecting: edges {i} and {j} cross or touch")));
        }
        let area = geom2::signed_area(&vertices).abs() * projection.area_scale();
        if area <= 0.0 {
            return Err(bad("degenerate: its vertices are collinear (zero area)".into()));
        }
        Ok(PlanarPolygon { index, projection, vertices, area })
    }
}

/// Check ζ ∈ [0, 1] and γ > 0.
pub fn check_zeta_gamma(zeta: f64, gamma: f64) -> Result<()> {
    check_finite("zeta", zeta)?;
    check_finite("gamma", gamma)?;
    if !(0.0..=1.0).contains(&zeta) {
        return Err(Error::InvalidParameter {
            name: "zeta",
            value: zeta,
            reason: "must lie in [0, 1]",
        });
    }
    if gamma <= 0.0 {
        return Err(Error::InvalidParameter { name: "gamma", value: gamma, reason: "must be > 0" });
    }
    Ok(())
}

/// Approximate a polygon by rectangles (Fig. 4.1).
///
/// With b the bounding rectangle of a piece p (the whole polygon first): if
/// area(p) ≥ γ then, if area(p)/area(b) ≥ ζ, b is stored, else p is clipped
/// into the four quadrants about the centre of b, approximated in turn;
/// a piece smaller than γ is dropped (its area is reported). Areas are on
/// the plane (m²). Clipping is exact for convex polygons and keeps area and
/// bounding rectangle for simple non-convex ones. Each level quarters the
/// bounding rectangle, so the depth is at most log₄(area(b)/γ); a rectangle
/// too thin to halve in floating point is stored as it is.
pub fn approximate_polygon(
    poly: &PlanarPolygon,
    zeta: f64,
    gamma: f64,
) -> Result<PlanarApproximation> {
    approximate_polygon_bounded(poly, zeta, gamma, usize::MAX)
}

/// The most rectangles `rmap approximate-poly` makes by default (`--max-rects`): about
/// 200 MB of rectangles in memory and 150 MB of CSV.
pub const DEFAULT_MAX_RECTS: usize = 1_000_000;

/// [`approximate_polygon`] that stops with [`Error::TooManyRects`] as soon as it would
/// store more than `max_rects` rectangles, so memory stays bounded by `max_rects`
/// whatever the polygon's area over γ. (Stored pieces are disjoint and each at least γ,
/// so area(p)/γ bounds the count: below `max_rects` the bound cannot be hit.)
pub fn approximate_polygon_bounded(
    poly: &PlanarPolygon,
    zeta: f64,
    gamma: f64,
    max_rects: usize,
) -> Result<PlanarApproximation> {
    check_zeta_gamma(zeta, gamma)?;
    let proj = &poly.projection;
    let scale = proj.area_scale();
    let mut out = PlanarApproximation {
        shape_area: poly.area,
        hull_area: geom2::signed_area(&geom2::convex_hull(&poly.vertices)).abs() * scale,
        ..Default::default()
    };
    let mut stack: Vec<Vec<Point2>> = vec![poly.vertices.clone()];
    while let Some(piece) = stack.pop() {
        let area = geom2::signed_area(&piece).abs() * scale;
        if piece.len() < 3 || area <= 0.0 {
            continue;
        }
        if area < gamma {
            out.dropped_area += area;
            continue;
        }
        let (lo, hi) = geom2::bounding_rect(&piece);
        let rect_area = measure(&lo, &hi) * scale;
        let c = [lo[0] + (hi[0] - lo[0]) * 0.5, lo[1] + (hi[1] - lo[1]) * 0.5];
        let cannot_halve = (0..2).any(|k| c[k] <= lo[k] || c[k] >= hi[k]);
        if area / rect_area >= zeta || cannot_halve {
            if out.rects.len() >= max_rects {
                return Err(Error::TooManyRects {
                    index: poly.index,
                    max: max_rects,
                    bound: poly.area / gamma,
                });
            }
            let r = rect_on_plane(proj, lo, hi, poly.index, 0);
            out.rect_area += r.area;
            out.rects.push(r);
            continue;
        }
        // Quadrants low-u/low-v, low-u/high-v, high-u/low-v, high-u/high-v
        // (u major, as the octants of approximate3d); pushed reversed so the
        // first is visited first.
        let quads =
            [(lo, c), ([lo[0], c[1]], [c[0], hi[1]]), ([c[0], lo[1]], [hi[0], c[1]]), (c, hi)];
        for (qlo, qhi) in quads.into_iter().rev() {
            stack.push(geom2::clip_to_rect(&piece, qlo, qhi));
        }
    }
    Ok(out)
}

/// Approximate a planar segment's points by rectangles on `plane` by density
/// (section 4.2): the 2D form of [`crate::approximate3d`], with area for
/// volume. Points are projected along the plane's dominant axis; β is the
/// initial density (points per m² of the projected bounding rectangle) over
/// 1 − ε; `omega` is the minimum area in m² on the plane. Degenerate cases as
/// in 3D: a zero-area rectangle (collinear or repeated points) is stored.
pub fn approximate_planar_points(
    points: &[Point3],
    plane: &Plane,
    epsilon: f64,
    omega: f64,
    source: usize,
) -> Result<PlanarApproximation> {
    crate::approx3d::check_epsilon_omega(epsilon, omega)?;
    if points.is_empty() {
        return Err(Error::EmptyCloud);
    }
    let proj = Projection::new(*plane);
    let scale = proj.area_scale();
    let mut buf: Vec<Point2> = Vec::with_capacity(points.len());
    for (index, p) in points.iter().enumerate() {
        if !p.iter().all(|c| c.is_finite()) {
            return Err(Error::NonFinitePoint { index });
        }
        buf.push(proj.project(p));
    }
    let hull_area = geom2::signed_area(&geom2::convex_hull(&buf)).abs() * scale;
    let (lo, hi) = bounds(&buf);
    let a = measure(&lo, &hi);
    let initial_density = if a > 0.0 { buf.len() as f64 / a } else { f64::INFINITY };
    let t = Thresholds { beta: initial_density / (1.0 - epsilon), omega: omega / scale };
    let split = density_split(&mut buf, t, false);
    let mut out = PlanarApproximation {
        hull_area,
        shape_area: hull_area,
        input_points: points.len(),
        ..Default::default()
    };
    for (lo, hi, n) in split.boxes {
        let r = rect_on_plane(&proj, lo, hi, source, n);
        out.rect_area += r.area;
        out.rects.push(r);
    }
    out.undefined = split.undefined.into_iter().map(|q| proj.lift(q)).collect();
    Ok(out)
}
