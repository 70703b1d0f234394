/*!
RMAP rectangle approximation (thesis §3.2 and chapter 4): environments as
axis-aligned boxes kept in an R-tree.

# Overview
* [`approximate3d`] — the density splitting of Fig. 3.5: a registered cloud
  becomes cuboids (plus a few *undefined* points), finer as ε rises.
* [`approximate_polygon`] — Fig. 4.1: a planar polygon becomes rectangles on
  its plane, finer as ζ rises, down to pieces of area γ.
* [`approximate_planar_points`] — section 4.2: a planar segment's points
  become rectangles by density, following non-convex shapes.
* [`segment_planes`] — RANSAC plane segmentation, so the planar modes run on
  a raw cloud; each [`Segment`] has its plane, points, convex hull and area.
* [`RectSet`] — the rectangles in an rstar R-tree: point-inside and box
  queries, the thesis's inflated obstacles, memory use.
* No files: the rectangle and polygon files are rmap-io's (`write_cuboids`,
  `write_planar_rects`, `load_polygons`, `load_rects`); this crate is the algorithms.

# Example
```
use rmap_approx::{approximate3d, Approx3dParams, RectSet};
use rmap_geom::Point3;

// A uniform 10×10×10 grid of points in the unit cube.
let pts: Vec<Point3> = (0..1000)
    .map(|i| Point3::new((i % 10) as f64 / 9.0, (i / 10 % 10) as f64 / 9.0, (i / 100) as f64 / 9.0))
    .collect();
let a = approximate3d(&pts, &Approx3dParams { epsilon: 0.0, ..Default::default() })?;
assert_eq!(a.cuboids.len(), 1); // ε = 0: the cloud's own box is dense enough
let set = RectSet::new(a.cuboids.iter().map(|c| c.bounds).collect());
assert!(set.is_inside(&Point3::new(0.5, 0.5, 0.5)));
assert!(!set.is_inside(&Point3::new(1.5, 0.5, 0.5)));
# Ok::<(), rmap_approx::Error>(())
```
*/
// A dependency no target uses is a warning (CI: an error); dev-dependencies that only the
// integration tests or benches use are named in `#[cfg(test)] use x as _;` below.
#![warn(unused_crate_dependencies)]
#![deny(missing_docs)]

// Used by the integration tests and benches only (see unused_crate_dependencies above).
#[cfg(test)]
use {criterion as _, proptest as _, rmap_io as _, rmap_testdata as _};

mod approx3d;
mod error;
mod geom2;
mod planar;
mod plane;
mod rectset;
mod segment;
mod split;

pub use approx3d::{Approx3dParams, Approximation3d, Cuboid, approximate3d, check_epsilon_omega};
pub use error::{Error, Result};
pub use geom2::{Point2, clip_to_rect, convex_hull, self_intersection, signed_area};
pub use planar::{
    DEFAULT_MAX_RECTS, PlanarApproximation, PlanarPolygon, PlanarRect, approximate_planar_points,
    approximate_polygon, approximate_polygon_bounded, check_zeta_gamma,
};
pub use plane::{Plane, Projection};
pub use rectset::RectSet;
pub use segment::{HULL_COVERAGE_WARN, Segment, SegmentParams, hull_coverage, segment_planes};
