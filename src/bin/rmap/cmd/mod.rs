//! One module per subcommand: its `Args` (clap) and its `run`.

pub mod approximate3d;
pub mod approximate_poly;
pub mod common;
pub mod compare;
pub mod convert;
pub mod diff;
pub mod flag_values;
pub mod insert;
pub mod merge;
pub mod outputs;
pub mod per_scan;
pub mod printer;
pub mod progress;
pub mod query;
pub mod rect_query;
pub mod simulate;
pub mod stats;

/// A bad flag value found after parsing (exit code 2, like clap's own errors).
#[derive(Debug)]
pub struct UsageError(pub String);

impl std::fmt::Display for UsageError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for UsageError {}

/// Return a usage error (exit code 2) from a `run` function.
#[macro_export]
macro_rules! usage {
    ($($arg:tt)*) => {
        return Err(anyhow::Error::new($crate::cmd::UsageError(format!($($arg)*))))
    };
}
