//! Where rmap's tests and benchmarks find the real scans (`../shared/data` beside the
//! repository, or `RMAP_DATA`), and what they do when the folder is missing: skip with a
//! note, except under CI (env `CI` set), where a missing folder is a failure.
//!
//! A relative `RMAP_DATA` is taken from the workspace root, not from the crate folder
//! cargo runs each test in, so `RMAP_DATA=../data cargo test --workspace` means the same
//! folder for every crate.
//!
//! ```
//! if let Some(dir) = rmap_testdata::data_dir() {
//!     assert!(dir.join("SOURCES.md").is_file());
//! }
//! ```
// A dependency no target uses is a warning (CI: an error); dev-dependencies that only the
// integration tests or benches use are named in `#[cfg(test)] use x as _;` below.
#![warn(unused_crate_dependencies)]
#![deny(missing_docs)]

use std::path::{Path, PathBuf};

/// The workspace root (this crate lives in `crates/rmap-testdata`).
fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The folder named by `RMAP_DATA` (relative paths from the workspace root), or the
/// default `../shared/data` beside the workspace, whether or not it exists.
pub fn data_path() -> PathBuf {
    resolve(std::env::var_os("RMAP_DATA").map(PathBuf::from))
}

fn resolve(rmap_data: Option<PathBuf>) -> PathBuf {
    match rmap_data {
        Some(p) if p.is_absolute() => p,
        Some(p) => workspace_root().join(p),
        None => workspace_root().join("../shared/data"),
    }
}

/// The real-data folder (it holds `SOURCES.md`), or `None` with a note on stderr when it is
/// missing. Panics when it is missing and `CI` is set: CI must not skip real-data tests.
pub fn data_dir() -> Option<PathBuf> {
    let dir = data_path();
    if dir.join("SOURCES.md").is_file() {
        return Some(dir);
    }
    if std::env::var_os("CI").is_some() {
        panic!("real data not found at {} (set RMAP_DATA); CI requires it", dir.display());
    }
    eprintln!("note: real data not found at {}: test skipped (set RMAP_DATA)", dir.display());
    None
}

/// A file or folder of the real data (`rel` inside [`data_dir`]), or `None` when the
/// folder is missing outside CI. Panics when the folder is there but `rel` is not: a
/// renamed file must fail loudly, not skip.
pub fn data(rel: &str) -> Option<PathBuf> {
    let p = data_dir()?.join(rel);
    assert!(p.exists(), "{} is missing from the real data", p.display());
    Some(p)
}

/// Like [`data`], for benchmarks: the path, or a panic naming what to set.
pub fn bench_data(rel: &str) -> PathBuf {
    let p = data_path().join(rel);
    assert!(p.exists(), "{} not found (set RMAP_DATA to the real-data folder)", p.display());
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_paths_start_at_the_workspace_root() {
        let root = workspace_root();
        assert!(root.join("Cargo.toml").is_file() && root.join("crates/rmap-testdata").is_dir());
        assert_eq!(resolve(Some("../data".into())), root.join("../data"));
        assert_eq!(resolve(None), root.join("../shared/data"));
        let abs = std::env::temp_dir();
        assert_eq!(resolve(Some(abs.clone())), abs);
    }
}
