//! The four structures and the parameters a map is built with.

use rmap_geom::Grid;

use crate::model::SensorModel;
pub use crate::rtree::{RTreeAnchor, RTreeBuild};
use crate::store::OccupancyStore;
use crate::{Error, Result};

/// Which structure stores the cells.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Structure {
    /// Pointer-free octree: 8 children per inner node, leaves at the finest level.
    Octree,
    /// Hash table of cells (spatially blocked).
    Hash,
    /// k-d tree of cell centres.
    KdTree,
    /// R*-tree of cell cuboids (the thesis's RMAP occupancy grid).
    RTree,
}

impl Structure {
    /// All four, in a fixed order.
    pub const ALL: [Structure; 4] =
        [Structure::Octree, Structure::Hash, Structure::KdTree, Structure::RTree];

    /// The CLI name: `octree`, `hash`, `kdtree`, `rtree`.
    pub fn name(self) -> &'static str {
        match self {
            Structure::Octree => "octree",
            Structure::Hash => "hash",
            Structure::KdTree => "kdtree",
            Structure::RTree => "rtree",
        }
    }

    /// Parse a CLI name.
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|x| x.name() == s)
    }

    /// A stable code for map files.
    pub fn code(self) -> u8 {
        match self {
            Structure::Octree => 1,
            Structure::Hash => 2,
            Structure::KdTree => 3,
            Structure::RTree => 4,
        }
    }

    /// Inverse of [`Structure::code`].
    pub fn from_code(c: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|x| x.code() == c)
    }

    /// An empty store of this structure for `params`.
    pub fn create(self, params: &MapParams) -> Result<Box<dyn OccupancyStore>> {
        Ok(match self {
            Structure::Octree => {
                // Its bricks are many small buffers (see the function).
                crate::alloc::prefer_huge_heap_pages();
                Box::new(crate::octree::Octree::new())
            }
            Structure::Hash => Box::new(crate::hash::BlockHash::new()),
            Structure::KdTree => Box::new(crate::kdtree::KdTreeStore::new()),
            Structure::RTree => Box::new(crate::rtree::RTreeStore::with_build(
                params.grid,
                params.rtree_anchor,
                params.rtree_build,
            )),
        })
    }
}

impl std::fmt::Display for Structure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Structure {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        Self::from_name(s).ok_or_else(|| Error::InvalidParameter {
            name: "structure",
            reason: format!("unknown structure `{s}` (octree, hash, kdtree, rtree)"),
        })
    }
}

/// Everything a map is built with: structure, grid and sensor model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapParams {
    /// The storage structure.
    pub structure: Structure,
    /// The cell grid.
    pub grid: Grid,
    /// The sensor model.
    pub model: SensorModel,
    /// R-tree only: where cuboids sit.
    pub rtree_anchor: RTreeAnchor,
    /// R-tree only: how new cuboids go in. Not stored in map files (the cells are the same
    /// either way): a loaded map is bulk-built.
    pub rtree_build: RTreeBuild,
    /// Which cells a ray updates: all it crosses (OctoMap) or only those already in the map
    /// (RMAP's dynamic cells).
    pub free_space: FreeSpace,
}

/// How rays treat the cells they cross (`rmap insert --free-space`).
///
/// Thesis §3.1: "The proposed approach does not differentiate between free and unknown space
/// for the entire grid (only dynamic cells)". The RMAP grid holds the cells points fell into;
/// a ray lowers the cells it crosses that already exist and creates none.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub enum FreeSpace {
    /// OctoMap's model: every crossed cell is updated free, created when unknown.
    #[default]
    Full,
    /// RMAP's model: a ray updates only cells already in the map (before this scan); a cell
    /// comes into being when a point falls into it.
    Dynamic,
}

flag_names!(FreeSpace, "free-space model", { Full => "full", Dynamic => "dynamic" });

impl MapParams {
    /// Parameters with OctoMap's sensor model and grid-anchored cells.
    pub fn new(structure: Structure, grid: Grid) -> Self {
        MapParams {
            structure,
            grid,
            model: SensorModel::default(),
            rtree_anchor: RTreeAnchor::Grid,
            rtree_build: RTreeBuild::Bulk,
            free_space: FreeSpace::Full,
        }
    }
}
