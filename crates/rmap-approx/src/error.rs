/// Errors of rectangle approximation.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A parameter is outside its domain (ε ∉ [0,1), γ ≤ 0, ...).
    #[error("invalid parameter {name} = {value}: {reason}")]
    InvalidParameter {
        /// The parameter's name.
        name: &'static str,
        /// Its value as given.
        value: f64,
        /// What the domain is.
        reason: &'static str,
    },
    /// There is nothing to approximate.
    #[error("the point cloud is empty")]
    EmptyCloud,
    /// A coordinate is NaN or infinite.
    #[error("point {index} has a non-finite coordinate")]
    NonFinitePoint {
        /// Index of the point in the input.
        index: usize,
    },
    /// A polygon cannot be used (too few vertices, not planar, self-intersecting...).
    #[error("polygon {index}: {reason}")]
    InvalidPolygon {
        /// Index of the polygon in the input.
        index: usize,
        /// What is wrong with it.
        reason: String,
    },
    /// Polygon splitting would store more rectangles than allowed (`--max-rects`).
    #[error(
        "polygon {index}: more than {max} rectangles (its area over γ allows up to {bound:.3e}); \
         raise --gamma or --max-rects, or lower --zeta"
    )]
    TooManyRects {
        /// Index of the polygon or segment.
        index: usize,
        /// The limit.
        max: usize,
        /// area / γ, the upper bound on the count.
        bound: f64,
    },
}

/// The result type of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

pub(crate) fn check_finite(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(Error::InvalidParameter { name, value, reason: "must be finite" })
    }
}
