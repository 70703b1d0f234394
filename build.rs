//! Tells the CLI tests whether the real data are there (`rmap_data_missing`), so the test
//! run's summary says when the real-data tests skipped (tests/cli/help.rs). The folder is
//! found as rmap-testdata finds it: `RMAP_DATA` (relative to this folder), else
//! `../shared/data`.

use std::path::PathBuf;

fn main() {
    println!("cargo::rustc-check-cfg=cfg(rmap_data_missing)");
    println!("cargo::rerun-if-env-changed=RMAP_DATA");
    println!("cargo::rerun-if-changed=build.rs");
    let root = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").unwrap_or_default());
    let dir = match std::env::var_os("RMAP_DATA").map(PathBuf::from) {
        Some(p) if p.is_absolute() => p,
        Some(p) => root.join(p),
        None => root.join("../shared/data"),
    };
    let sources = dir.join("SOURCES.md");
    // Rerun when the data appear or go: watch the file, or the nearest folder above it that
    // exists (its time changes when the missing part is created). A missing path would make
    // cargo rerun this script, and rebuild the binary, on every build.
    let watched = sources.ancestors().find(|p| p.exists()).unwrap_or(&root);
    println!("cargo::rerun-if-changed={}", watched.display());
    if !sources.is_file() {
        println!("cargo::rustc-cfg=rmap_data_missing");
    }
}
