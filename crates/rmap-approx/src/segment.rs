//! Plane segmentation by RANSAC, so the planar modes work from a raw cloud.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rmap_geom::{Matrix3, Point3, Vector3};

use crate::error::{Error, Result, check_finite};
use crate::geom2;
use crate::plane::{Plane, Projection};

/// Parameters of [`segment_planes`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentParams {
    /// Inlier distance threshold to a plane, m.
    pub distance: f64,
    /// Smallest segment kept (points); extraction stops at the first plane with fewer.
    pub min_points: usize,
    /// At most this many segments.
    pub max_segments: usize,
    /// RANSAC hypotheses per plane at most (fewer when the adaptive bound
    /// for 99 % confidence is met first).
    pub iterations: usize,
    /// Seed of the random generator (ChaCha8): same seed, same segments.
    pub seed: u64,
}

impl Default for SegmentParams {
    /// 2 cm, 100 points, 16 segments, 1000 hypotheses, seed 0.
    fn default() -> Self {
        SegmentParams {
            distance: 0.02,
            min_points: 100,
            max_segments: 16,
            iterations: 1000,
            seed: 0,
        }
    }
}

/// A planar segment.
#[derive(Debug, Clone)]
pub struct Segment {
    /// The least-squares plane of its inliers.
    pub plane: Plane,
    /// Its points (inliers, as given).
    pub points: Vec<Point3>,
    /// Convex hull of the points projected onto the plane, lifted back onto
    /// it (counter-clockwise in the projection).
    pub hull: Vec<Point3>,
    /// Area of the hull on the plane, m².
    pub area: f64,
}

/// Points on which RANSAC hypotheses are scored.
const SCORE_SAMPLE: usize = 4096;

/// Least-squares plane (the eigenvector of the smallest eigenvalue of the covariance).
fn fit_plane(points: &[Point3], idx: &[usize]) -> Option<Plane> {
    let n = idx.len() as f64;
    let mean = idx.iter().map(|&i| points[i].coords).sum::<Vector3>() / n;
    let mut cov = Matrix3::zeros();
    for &i in idx {
        let d = points[i].coords - mean;
        cov += d * d.transpose();
    }
    let eig = cov.symmetric_eigen();
    let k = eig.eigenvalues.imin();
    Plane::from_point_normal(&Point3::from(mean), &eig.eigenvectors.column(k).into_owned())
}

/// Extract planes one after the other: RANSAC on the points left (each
/// hypothesis through 3 random points, scored on a random sample of 4096
/// of them), the best
/// hypothesis refitted by least squares to its inliers, its inliers (within
/// `distance` of the refitted plane) taken out as a segment. Stops after
/// `max_segments`, or when the best plane has fewer than `min_points`.
/// Deterministic for a seed.
pub fn segment_planes(points: &[Point3], params: &SegmentParams) -> Result<Vec<Segment>> {
    check_finite("distance", params.distance)?;
    if params.distance <= 0.0 {
        return Err(Error::InvalidParameter {
            name: "distance",
            value: params.distance,
            reason: "must be > 0",
        });
    }
    if points.is_empty() {
        return Err(Error::EmptyCloud);
    }
    if let Some(index) = points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(Error::NonFinitePoint { index });
    }
    let min_points = params.min_points.max(3);
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    let mut left: Vec<usize> = (0..points.len()).collect();
    let mut segments = Vec::new();
    let mut taken = vec![false; points.len()];
    while segments.len() < params.max_segments && left.len() >= min_points {
        // Hypotheses are scored on a fixed random sample of the points left
        // (at most SCORE_SAMPLE), so a hypothesis costs O(sample), not O(n).
        let sample: Vec<usize> = if left.len() <= SCORE_SAMPLE {
            left.clone()
        } else {
            (0..SCORE_SAMPLE).map(|_| left[rng.random_range(0..left.len())]).collect()
        };
        let mut best: Option<(Plane, usize)> = None;
        let mut needed = params.iterations;
        let mut it = 0;
        while it < needed.min(params.iterations) {
            it += 1;
            let a = points[left[rng.random_range(0..left.len())]];
            let b = points[left[rng.random_range(0..left.len())]];
            let c = points[left[rng.random_range(0..left.len())]];
            let Some(plane) = Plane::from_point_normal(&a, &(b - a).cross(&(c - a))) else {
                continue;
            };
            let count = sample
                .iter()
                .filter(|&&i| plane.distance(&points[i]).abs() <= params.distance)
                .count();
            if best.is_none_or(|(_, n)| count > n) {
                best = Some((plane, count));
                // Hypotheses for 99 % confidence of one all-inlier sample.
                let w = count as f64 / sample.len() as f64;
                let miss = 1.0 - w * w * w;
                if miss <= 0.0 {
                    needed = it;
                } else if miss < 1.0 {
                    needed = ((0.01f64).ln() / miss.ln()).ceil().min(usize::MAX as f64) as usize;
                }
            }
        }
        let Some((plane, _)) = best else { break };
        let count =
            left.iter().filter(|&&i| plane.distance(&points[i]).abs() <= params.distance).count();
        if count < min_points {
            break;
        }
        let inliers_of = |pl: &Plane| -> Vec<usize> {
            left.iter()
                .copied()
                .filter(|&i| pl.distance(&points[i]).abs() <= params.distance)
                .collect()
        };
        let mut inliers = inliers_of(&plane);
        let mut plane = plane;
        if let Some(refit) = fit_plane(points, &inliers) {
            let refit_inliers = inliers_of(&refit);
            if refit_inliers.len() >= inliers.len() {
                plane = refit;
                inliers = refit_inliers;
            }
        }
        let proj = Projection::new(plane);
        let projected: Vec<_> = inliers.iter().map(|&i| proj.project(&points[i])).collect();
        let hull2 = geom2::convex_hull(&projected);
        let area = geom2::signed_area(&hull2).abs() * proj.area_scale();
        let hull = hull2.iter().map(|&q| proj.lift(q)).collect();
        for &i in &inliers {
            taken[i] = true;
        }
        left.retain(|&i| !taken[i]);
        segments.push(Segment {
            plane,
            points: inliers.iter().map(|&i| points[i]).collect(),
            hull,
            area,
        });
    }
    Ok(segments)
}

/// Below this [`hull_coverage`] a segment is reported as no planar patch (`rmap
/// approximate-poly` warns).
pub const HULL_COVERAGE_WARN: f64 = 0.5;

/// The fraction of a segment's convex hull its points cover. The points are projected onto
/// the plane and binned in square cells of twice their median nearest-neighbour distance
/// (about four points a cell where they are evenly spread); the occupied cells' area over
/// the hull's, at most 1. A filled patch scores near 1 (a wall with a door cut out about
/// 0.8); the inliers of a plane cutting a hillside — bands along the contour lines, the
/// hull spanning the hill between them — score a few per cent, and so polygon mode's
/// rectangles, made from the hull, cover surface that is not there. (The points' distance to
/// the plane cannot show this: RANSAC keeps only inliers within `--distance`.)
pub fn hull_coverage(segment: &Segment) -> f64 {
    let n = segment.points.len();
    if n < 2 || segment.area.is_nan() || segment.area <= 0.0 {
        return 1.0;
    }
    let proj = Projection::new(segment.plane);
    let scale = proj.area_scale();
    let pts: Vec<[f64; 2]> = segment.points.iter().map(|p| proj.project(p)).collect();
    let tree = rstar::RTree::bulk_load(pts.clone());
    let mut nn: Vec<f64> = pts
        .iter()
        .map(|p| {
            // The nearest other point (duplicates count as distance 0).
            tree.nearest_neighbor_iter_with_distance_2(*p).nth(1).map_or(0.0, |(_, d2)| d2.sqrt())
        })
        .collect();
    nn.sort_unstable_by(f64::total_cmp);
    let cell = 2.0 * nn[n / 2];
    if !(cell.is_finite() && cell > 0.0) {
        return 1.0;
    }
    let mut cells: Vec<(i64, i64)> =
        pts.iter().map(|q| ((q[0] / cell).floor() as i64, (q[1] / cell).floor() as i64)).collect();
    cells.sort_unstable();
    cells.dedup();
    (cells.len() as f64 * cell * cell * scale / segment.area).min(1.0)
}

#[cfg(test)]
mod coverage_tests {
    use super::*;

    fn segment_of(points: Vec<Point3>) -> Segment {
        let plane = Plane::from_point_normal(&points[0], &Vector3::z()).unwrap();
        let proj = Projection::new(plane);
        let projected: Vec<_> = points.iter().map(|p| proj.project(p)).collect();
        let hull2 = geom2::convex_hull(&projected);
        let area = geom2::signed_area(&hull2).abs() * proj.area_scale();
        Segment { plane, hull: hull2.iter().map(|&q| proj.lift(q)).collect(), points, area }
    }

    #[test]
    fn a_filled_square_covers_its_hull_and_two_thin_bands_do_not() {
        // 100 × 100 points on a 10 m square.
        let square: Vec<Point3> = (0..10_000)
            .map(|i| Point3::new((i % 100) as f64 * 0.1, (i / 100) as f64 * 0.1, 2.0))
            .collect();
        let c = hull_coverage(&segment_of(square.clone()));
        assert!(c > 0.95, "{c}");
        // Two bands 10 m apart (a plane cutting a ridge twice): the hull spans the gap,
        // about 6 m² of cells over a 98 m² hull.
        let bands: Vec<Point3> =
            square.iter().filter(|p| p.y < 0.25 || p.y > 9.75).copied().collect();
        let c = hull_coverage(&segment_of(bands));
        assert!(c < 0.1, "{c}");
        // RANSAC on the square finds it whole, and it covers its hull.
        let seg = &segment_planes(&square, &SegmentParams::default()).unwrap()[0];
        assert_eq!(seg.points.len(), square.len());
        assert!(hull_coverage(seg) > 0.95);
    }
}
