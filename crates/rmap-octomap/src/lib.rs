/*!
OctoMap as a peer: the system `liboctomap` behind a small C++ shim of rmap's own, so rmap's
comparisons can run the reference implementation on the same scans.

# Overview
* [`OctoMap`] owns an `octomap::OcTree` (freed on drop): create it with a resolution and a
  [`SensorModel`], integrate scans with [`OctoMap::insert_point_cloud`] (OcTree::insertPointCloud),
  then count cells at the finest level ([`OctoMap::counts`]), list them with pruned nodes expanded
  ([`OctoMap::cells`]), query ([`OctoMap::search`], [`OctoMap::cast_ray`]), read OctoMap's own
  memory estimate ([`OctoMap::memory_usage`]) or write a `.bt` file ([`OctoMap::write_bt`]).
* [`compare_cells`] compares any grid map's cells with OctoMap's, cell for cell, by grid index.

Building this crate needs OctoMap's headers and libraries (`apt-get install liboctomap-dev`);
the build script stops with that hint when they are missing. Nothing depends on it by default:
`rmap-eval` uses it behind the `octomap-peer` feature.

# Example
```
use rmap_geom::Point3;
use rmap_octomap::{InsertOptions, OctoMap, SensorModel};

let mut map = OctoMap::new(0.1, &SensorModel::default())?;
let wall: Vec<Point3> = (0..10).map(|i| Point3::new(1.05, 0.1 * i as f64 + 0.05, 0.05)).collect();
map.insert_point_cloud(&wall, Point3::new(0.05, 0.05, 0.05), &InsertOptions::default())?;
let counts = map.counts()?;
assert_eq!(counts.occupied, 10);
assert!(counts.free > 0);
# Ok::<(), rmap_octomap::Error>(())
```
*/
// A dependency no target uses is a warning (CI: an error); dev-dependencies that only the
// integration tests or benches use are named in `#[cfg(test)] use x as _;` below.
#![warn(unused_crate_dependencies)]
#![deny(missing_docs)]

// Used by the integration tests and benches only (see unused_crate_dependencies above).
#[cfg(test)]
use {rmap_io as _, rmap_testdata as _, tempfile as _};

mod compare;
mod error;
mod ffi;
mod octomap;

pub use compare::{CellComparison, GridCell, compare_cells};
pub use error::{Error, Result};
pub use octomap::{CellCounts, InsertOptions, KEY_OFFSET, OctoCell, OctoMap, RayHit, SensorModel};
