//! Shared helpers of the integration tests: the real-data folder.

#![allow(dead_code)]

use std::path::PathBuf;

/// `RMAP_DATA` or `../shared/data`; `None` (skip, with a note) when missing outside CI.
pub fn data(rel: &str) -> Option<PathBuf> {
    let dir = std::env::var_os("RMAP_DATA").map(PathBuf::from).unwrap_or_else(|| {
        PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data"))
    });
    if !dir.join("SOURCES.md").is_file() {
        if std::env::var_os("CI").is_some() {
            panic!("real data not found at {} (set RMAP_DATA); CI requires it", dir.display());
        }
        eprintln!("note: real data not found at {}: test skipped", dir.display());
        return None;
    }
    let p = dir.join(rel);
    assert!(p.exists(), "{} is missing", p.display());
    Some(p)
}
