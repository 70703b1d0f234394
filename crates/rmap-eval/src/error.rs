//! Errors of rmap-eval.

use std::path::PathBuf;

/// What went wrong in a workload, a measurement or an output.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A parameter out of range.
    #[error("{0}")]
    Invalid(String),
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// Reading an input or writing an output through rmap-io failed (the error names the
    /// file and keeps its cause, so a closed pipe is still told apart).
    #[error(transparent)]
    File(#[from] rmap_io::Error),
    /// The simulator refused its parameters.
    #[error(transparent)]
    Sim(#[from] rmap_sim::Error),
    /// approximate3d refused its input or parameters.
    #[error("approx3d: {0}")]
    Approx(#[from] rmap_approx::Error),
    /// The summary could not be serialized.
    #[error("summary.json: {0}")]
    Json(#[from] serde_json::Error),
    /// A structure under test failed or disagreed with itself.
    #[error("{structure}: {message}")]
    Structure {
        /// Which structure.
        structure: String,
        /// What it said.
        message: String,
    },
    /// A `compare` run stopped on its source: `results` keeps the `kept` rows measured
    /// before.
    #[error("{}", stopped(.kept, .results))]
    Stopped {
        /// Rows measured before.
        kept: usize,
        /// The results file that keeps them.
        results: PathBuf,
        /// Why the run stopped.
        #[source]
        source: Box<Error>,
    },
    /// Drawing a plot failed.
    #[error("plot {path}: {message}")]
    Plot {
        /// The plot file.
        path: PathBuf,
        /// What plotters said.
        message: String,
    },
}

/// The result of rmap-eval's operations.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Error {
        Error::Io { path: path.into(), source }
    }
}

/// What a stopped `compare` run kept, for [`Error::Stopped`].
fn stopped(kept: &usize, results: &std::path::Path) -> String {
    if *kept == 0 {
        "compare: nothing was measured".to_owned()
    } else {
        format!("compare stopped: {} keeps the {kept} rows measured before", results.display())
    }
}
