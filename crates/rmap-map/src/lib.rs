/*!
Probabilistic 3D occupancy maps on four interchangeable structures.

One occupancy grid (thesis chapter 2 and section 3.1), stored four ways behind one
trait, [`OccupancyStore`]: an octree, a hash table, a k-d tree and an R*-tree. The
sensor model, scan integration, map files, dumps and queries are shared code, so for
the same scans and parameters all four hold exactly the same cells with the same
log-odds.

# Brief overview
* [`SensorModel`]: log-odds hit/miss updates with clamping; OctoMap's defaults.
* [`compute_scan_update`]: a scan's free and occupied cells (3D DDA rays, OctoMap's
  `insertPointCloud` semantics), computed in parallel, independent of thread count.
* [`OccupancyStore`]: get/set/update a cell's log-odds, iterate, count, memory; the
  octree adds answers at coarse depths ([`OccupancyStore::for_each_coarse`]).
* [`Structure`] picks a backend; [`OccupancyMap`] puts it together with its
  [`MapParams`] and offers queries, map files ([`OccupancyMap::save`]) and dumps.
* [`Tile`]: one of `N` parts of the key space a process builds alone;
  [`Merger`] merges maps (tiles exactly) under a [`MergePolicy`]; [`StreamingMerge`]
  merges map files block by block in bounded memory.
* [`testkit::conformance`] is the test suite every backend passes.

# Example
```
use rmap_geom::{Grid, Point3};
use rmap_map::{CellState, InsertOptions, MapParams, OccupancyMap, Structure};

let grid = Grid::cubic(0.1).unwrap();
let mut map = OccupancyMap::new(MapParams::new(Structure::Hash, grid)).unwrap();
let points = [Point3::new(2.05, 0.05, 0.05)];
map.insert_scan(&Point3::new(0.05, 0.05, 0.05), &points, &InsertOptions::default()).unwrap();
assert_eq!(map.state_at(&Point3::new(2.05, 0.05, 0.05)).unwrap().0, CellState::Occupied);
assert_eq!(map.state_at(&Point3::new(1.0, 0.05, 0.05)).unwrap().0, CellState::Free);
assert_eq!(map.state_at(&Point3::new(0.0, 3.0, 0.0)).unwrap().0, CellState::Unknown);
```
*/
// A dependency no target uses is a warning (CI: an error); dev-dependencies that only the
// integration tests or benches use are named in `#[cfg(test)] use x as _;` below.
#![warn(unused_crate_dependencies)]
#![deny(missing_docs)]
// Block masks are parallel arrays of 64-bit words: indexed loops read clearer.
#![allow(clippy::needless_range_loop)]

// Used by the integration tests and benches only (see unused_crate_dependencies above).
#[cfg(test)]
use {criterion as _, proptest as _, rmap_octomap as _, rmap_testdata as _};

/// `as_str`, `FromStr` and `Display` of an enum whose variants are flag values
/// (`--free-space full|dynamic`, ...): one table of names, so the three cannot disagree and the
/// error lists exactly the names accepted.
macro_rules! flag_names {
    ($ty:ident, $what:literal, { $($variant:ident => $name:literal),+ $(,)? }) => {
        impl $ty {
            /// The flag value.
            pub fn as_str(self) -> &'static str {
                match self {
                    $($ty::$variant => $name,)+
                }
            }
        }

        impl std::str::FromStr for $ty {
            type Err = String;

            fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
                $(if s == $name {
                    return Ok($ty::$variant);
                })+
                Err(format!(
                    concat!("unknown ", $what, " '{}' (expected {})"),
                    s,
                    crate::expected_names(&[$($name),+])
                ))
            }
        }

        impl std::fmt::Display for $ty {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.as_str())
            }
        }
    };
}

/// `a`, `a or b`, `a, b or c`: the names a flag accepts, for its error.
fn expected_names(names: &[&str]) -> String {
    match names {
        [] => String::new(),
        [one] => (*one).to_owned(),
        [rest @ .., last] => format!("{} or {last}", rest.join(", ")),
    }
}

mod alloc;
mod error;
mod file;
mod hash;
mod hashing;
mod kdtree;
mod map;
mod merge;
mod model;
mod octomap;
mod octree;
mod par;
mod rtree;
mod scan;
mod store;
mod structure;
pub mod testkit;
mod tile;

pub use alloc::{CountingAlloc, prefer_huge_heap_pages};
pub use error::{Error, Result};
pub use file::map_header_version;
pub use hash::BlockHash;
// One entry per cell: the baseline `benches/insert.rs` sets the blocked hash against. Not
// part of the API (no structure builds it), hence hidden.
#[doc(hidden)]
pub use hash::PlainHash;
pub use kdtree::KdTreeStore;
pub use map::{CellCounts, OccupancyMap, RayCast, ScanStats};
pub use merge::{MergePolicy, Merger, StreamingMerge};
pub use model::{CellState, SensorModel, Update, logodds, probability};
pub use octomap::octomap_bytes;
pub use octree::Octree;
pub use rtree::{RTreeAnchor, RTreeBuild, RTreeStore};
pub use scan::{
    BLOCK_CELLS, BLOCK_LEVEL, BlockMask, InsertOptions, ScanUpdate, UpdateBlock,
    compute_scan_update, discretize_points, thread_pool, thread_pool_with_caller,
};
pub use store::{BlockRuns, CellBlock, CoarseKey, OccupancyStore};
pub use structure::{FreeSpace, MapParams, Structure};
pub use tile::{MAX_TILE_DEPTH, Tile, TileSplit};

#[cfg(test)]
mod flag_name_tests {
    use super::*;

    #[test]
    fn flag_names_round_trip_and_errors_list_the_names() {
        assert_eq!(expected_names(&["a"]), "a");
        assert_eq!(expected_names(&["a", "b", "c"]), "a, b or c");
        for p in [MergePolicy::Sum, MergePolicy::Max, MergePolicy::Newer] {
            assert_eq!(p.as_str().parse::<MergePolicy>(), Ok(p));
        }
        for t in [TileSplit::Octants, TileSplit::Xy] {
            assert_eq!(t.to_string().parse::<TileSplit>(), Ok(t));
        }
        assert_eq!(
            "mean".parse::<MergePolicy>(),
            Err("unknown merge policy 'mean' (expected sum, max or newer)".to_owned())
        );
        assert_eq!(
            "z".parse::<RTreeAnchor>(),
            Err("unknown R-tree anchor 'z' (expected grid or point)".to_owned())
        );
        assert_eq!(
            "x".parse::<FreeSpace>(),
            Err("unknown free-space model 'x' (expected full or dynamic)".to_owned())
        );
    }
}
