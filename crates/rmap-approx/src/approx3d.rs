//! `approximate3d`: the thesis's Fig. 3.5 on a registered cloud.

use rmap_geom::{Aabb3, Point3};

use crate::error::{Error, Result, check_finite};
use crate::split::{Thresholds, bounds, density_split, measure};

/// Parameters of [`approximate3d`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Approx3dParams {
    /// Approximation threshold ε ∈ [0, 1): β = initial density / (1 − ε).
    pub epsilon: f64,
    /// Minimum volume ω in m³ (≥ 0): a box this small is stored whatever its density.
    pub omega: f64,
    /// Approximate independent octants in parallel (feature `parallel`);
    /// the output is the same either way.
    pub parallel: bool,
}

impl Default for Approx3dParams {
    /// ε = 0.98, ω = 1 mm³ (the thesis's Freiburg setting), sequential.
    fn default() -> Self {
        Approx3dParams { epsilon: 0.98, omega: 1e-9, parallel: false }
    }
}

/// A stored cuboid: the bounding box of a node's points and their count.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cuboid {
    /// The box (may be flat or a single point: see [`approximate3d`]).
    pub bounds: Aabb3,
    /// How many input points it holds.
    pub points: usize,
}

/// The result of [`approximate3d`].
#[derive(Debug, Clone)]
pub struct Approximation3d {
    /// The cuboids, in depth-first order (children low-x before high-x, then y, then z).
    pub cuboids: Vec<Cuboid>,
    /// Points of nodes with at most 3 points, in the same depth-first order.
    pub undefined: Vec<Point3>,
    /// End offset in `undefined` of each undefined leaf (≤ 3 points each).
    pub undefined_leaf_ends: Vec<usize>,
    /// Number of input points.
    pub input_points: usize,
    /// Points per m³ of the cloud's bounding box (infinite for a flat cloud).
    pub initial_density: f64,
    /// The density threshold β = initial density / (1 − ε).
    pub beta: f64,
}

impl Approximation3d {
    /// Sum of the cuboids' volumes in m³ (cuboids are disjoint in the
    /// interior: each lies inside its own octant).
    pub fn covered_volume(&self) -> f64 {
        // Start from +0.0: an empty f64 sum is -0.0, which would print as "-0.0".
        self.cuboids.iter().map(|c| c.bounds.volume()).fold(0.0, |a, v| a + v)
    }

    /// Fraction of the input points left undefined.
    pub fn undefined_fraction(&self) -> f64 {
        if self.input_points == 0 {
            0.0
        } else {
            self.undefined.len() as f64 / self.input_points as f64
        }
    }
}

/// Check ε ∈ [0, 1) and ω ≥ 0, both finite.
pub fn check_epsilon_omega(epsilon: f64, omega: f64) -> Result<()> {
    check_finite("epsilon", epsilon)?;
    check_finite("omega", omega)?;
    if !(0.0..1.0).contains(&epsilon) {
        return Err(Error::InvalidParameter {
            name: "epsilon",
            value: epsilon,
            reason: "must lie in [0, 1)",
        });
    }
    if omega < 0.0 {
        return Err(Error::InvalidParameter {
            name: "omega", value: omega, reason: "must be ≥ 0"
        });
    }
    Ok(())
}

/// Approximate a registered cloud by axis-aligned cuboids (Fig. 3.5).
///
/// β = initial density / (1 − ε), the initial density being the points per
/// m³ of the cloud's bounding box. A node with ≤ 3 points leaves them
/// undefined; otherwise its points' bounding box b (volume V, density
/// d = n / V) is stored when d ≥ β or V ≤ ω, else the points are split into
/// the 8 octants about the centre of b, which are approximated in turn.
///
/// Degenerate input, on purpose:
/// * a box of zero volume (points on a plane or a line, duplicates) has
///   V = 0 ≤ ω and is stored as a flat box, with no density computed; so
///   four or more identical points give one point-sized box, never a loop;
/// * a cloud whose own box is flat has an infinite initial density and β;
///   its box is stored whole (V = 0 ≤ ω);
/// * every split hands each child strictly fewer points than its parent
///   (even when the box is one ulp wide), so the recursion always ends.
///
/// Errors: ε ∉ [0, 1), ω < 0, a non-finite parameter or coordinate, an
/// empty cloud.
pub fn approximate3d(points: &[Point3], params: &Approx3dParams) -> Result<Approximation3d> {
    check_epsilon_omega(params.epsilon, params.omega)?;
    if points.is_empty() {
        return Err(Error::EmptyCloud);
    }
    let mut buf: Vec<[f64; 3]> = Vec::with_capacity(points.len());
    for (index, p) in points.iter().enumerate() {
        if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
            return Err(Error::NonFinitePoint { index });
        }
        buf.push([p.x, p.y, p.z]);
    }
    let (lo, hi) = bounds(&buf);
    let volume = measure(&lo, &hi);
    let initial_density = if volume > 0.0 { buf.len() as f64 / volume } else { f64::INFINITY };
    let beta = initial_density / (1.0 - params.epsilon);
    let out = density_split(&mut buf, Thresholds { beta, omega: params.omega }, params.parallel);
    Ok(Approximation3d {
        cuboids: out
            .boxes
            .into_iter()
            .map(|(lo, hi, n)| Cuboid {
                bounds: Aabb3::new(Point3::from(lo), Point3::from(hi)),
                points: n,
            })
            .collect(),
        undefined: out.undefined.into_iter().map(Point3::from).collect(),
        undefined_leaf_ends: out.undefined_ends,
        input_points: points.len(),
        initial_density,
        beta,
    })
}
