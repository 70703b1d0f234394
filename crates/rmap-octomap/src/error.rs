use std::path::PathBuf;

/// What went wrong talking to OctoMap.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The resolution is not a positive finite number.
    #[error("invalid OctoMap resolution {resolution} (must be positive and finite)")]
    InvalidResolution {
        /// The rejected resolution.
        resolution: f64,
    },
    /// A sensor-model probability is outside (0, 1) or the clamping bounds are inverted.
    #[error("invalid sensor model: {reason}")]
    InvalidSensorModel {
        /// Which value is wrong.
        reason: String,
    },
    /// A point (or the origin) is NaN or infinite.
    #[error("{what} is not finite: ({x}, {y}, {z})")]
    NonFinite {
        /// "point 12" or "sensor origin".
        what: String,
        /// x coordinate.
        x: f64,
        /// y coordinate.
        y: f64,
        /// z coordinate.
        z: f64,
    },
    /// A point lies outside OctoMap's 16-bit key range (±32768 cells), which OctoMap would
    /// silently drop.
    #[error("{what} ({x}, {y}, {z}) is outside OctoMap's extent of ±{limit} m at this resolution")]
    OutOfExtent {
        /// "point 12" or "sensor origin".
        what: String,
        /// x coordinate.
        x: f64,
        /// y coordinate.
        y: f64,
        /// z coordinate.
        z: f64,
        /// Half the extent, in metres.
        limit: f64,
    },
    /// The shim reported a C++ exception or a null argument.
    #[error("OctoMap call {call} failed with shim status {status}")]
    Shim {
        /// The shim function.
        call: &'static str,
        /// The shim's status code.
        status: i32,
    },
    /// Writing a file failed.
    #[error("cannot write {path}: {reason}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}

/// `Result` with this crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
