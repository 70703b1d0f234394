//! The crate's error type.

use std::path::PathBuf;

use rmap_geom::GridError;

/// Errors of occupancy maps: bad parameters, points outside the grid, map files.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A parameter is out of its domain (a probability outside (0,1), clamps out of order, ...).
    #[error("invalid parameter {name}: {reason}")]
    InvalidParameter {
        /// The parameter's name (as the CLI flag, e.g. `p-hit`).
        name: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A grid could not be built (bad cell size).
    #[error(transparent)]
    Grid(#[from] GridError),
    /// A scan point lies outside the grid extent or is not finite.
    #[error("scan point {index}: {source}")]
    PointOutOfExtent {
        /// Index of the point within its scan.
        index: usize,
        /// The grid's error.
        #[source]
        source: GridError,
    },
    /// A scan's sensor origin lies outside the grid extent or is not finite.
    #[error("sensor origin: {source}")]
    OriginOutOfExtent {
        /// The grid's error.
        #[source]
        source: GridError,
    },
    /// Reading or writing a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A map file is malformed: truncated, corrupt, a wrong version or inconsistent.
    #[error("{}: byte {offset}: {reason}", path.display())]
    BadMapFile {
        /// The file.
        path: PathBuf,
        /// Byte offset of the problem.
        offset: u64,
        /// What is wrong.
        reason: String,
    },
    /// A map cannot be merged with the ones before it (`rmap merge`).
    #[error("{}: {reason}", path.display())]
    Merge {
        /// The input that does not fit.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// An OctoMap file could not be read or written.
    #[error(transparent)]
    OctomapFile(#[from] rmap_io::Error),
    /// The map cannot become an OctoMap tree (cells beyond its key range, cuboid cells).
    #[error("{0}")]
    NotOctomap(String),
}

/// Result alias of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
