use std::ffi::CString;
use std::path::Path;

use rmap_geom::{Point3, Vector3};

use crate::error::{Error, Result};
use crate::ffi::{self, Handle, RawSensorModel};

/// OctoMap's 16-bit keys: cell index `i` has key `i + KEY_OFFSET`.
pub const KEY_OFFSET: i32 = 32768;

/// The probabilistic sensor model OctoMap applies (probabilities, not log-odds).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorModel {
    /// Probability a hit cell is occupied.
    pub prob_hit: f64,
    /// Probability a traversed cell is occupied.
    pub prob_miss: f64,
    /// Lower clamping bound.
    pub clamp_min: f64,
    /// Upper clamping bound.
    pub clamp_max: f64,
    /// A cell is occupied when its probability is at least this.
    pub occupancy_threshold: f64,
}

impl Default for SensorModel {
    /// OctoMap's defaults (also rmap's): 0.7 / 0.4, clamped to [0.1192, 0.971], occupied ≥ 0.5.
    fn default() -> Self {
        SensorModel {
            prob_hit: 0.7,
            prob_miss: 0.4,
            clamp_min: 0.1192,
            clamp_max: 0.971,
            occupancy_threshold: 0.5,
        }
    }
}

impl SensorModel {
    fn validate(&self) -> Result<()> {
        let in_unit = |p: f64| p > 0.0 && p < 1.0;
        let named = [
            ("prob_hit", self.prob_hit),
            ("prob_miss", self.prob_miss),
            ("clamp_min", self.clamp_min),
            ("clamp_max", self.clamp_max),
            ("occupancy_threshold", self.occupancy_threshold),
        ];
        if let Some((name, value)) = named.iter().find(|(_, p)| !in_unit(*p)) {
            return Err(Error::InvalidSensorModel {
                reason: format!("{name} = {value} is not inside (0, 1)"),
            });
        }
        if self.clamp_min > self.clamp_max {
            return Err(Error::InvalidSensorModel {
                reason: format!(
                    "clamp_min {} is above clamp_max {}",
                    self.clamp_min, self.clamp_max
                ),
            });
        }
        Ok(())
    }
}

/// How one point cloud is integrated (OcTree::insertPointCloud's parameters).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct InsertOptions {
    /// Rays longer than this clear space up to the range and add no hit; `None` = unlimited.
    pub max_range: Option<f64>,
    /// Skip updating inner nodes (call [`OctoMap::update_inner_occupancy`] afterwards).
    /// Off by default, as in OctoMap.
    pub lazy_eval: bool,
    /// Discretise the cloud into cells before casting (OctoMap's faster, different variant).
    pub discretize: bool,
}

/// Cells counted at the finest level (a pruned node counts as all the cells it stands for).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CellCounts {
    /// Occupied finest-level cells.
    pub occupied: u64,
    /// Free finest-level cells.
    pub free: u64,
    /// Leaf nodes in the tree (pruned leaves count once).
    pub leaf_nodes: u64,
    /// All nodes in the tree, inner and leaf.
    pub nodes: u64,
}

/// One finest-level OctoMap cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OctoCell {
    /// OctoMap's key (`index + 32768` per axis).
    pub key: [u16; 3],
    /// Grid index: the cell covers `[i·res, (i+1)·res)` per axis. Structure-independent, so it
    /// compares directly with any grid of the same resolution.
    pub index: [i32; 3],
    /// Cell centre as OctoMap computes it.
    pub center: Point3,
    /// Log-odds occupancy.
    pub log_odds: f32,
}

/// The result of [`OctoMap::cast_ray`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayHit {
    /// An occupied cell was hit.
    pub hit: bool,
    /// Centre of the last cell visited (the occupied one when `hit`).
    pub end: Point3,
}

/// An OctoMap `OcTree` owned from Rust; freed on drop.
pub struct OctoMap {
    handle: Handle,
    resolution: f64,
    model: SensorModel,
}

impl std::fmt::Debug for OctoMap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OctoMap")
            .field("resolution", &self.resolution)
            .field("model", &self.model)
            .finish_non_exhaustive()
    }
}

fn check(call: &'static str, status: i32) -> Result<()> {
    if status == ffi::STATUS_OK { Ok(()) } else { Err(Error::Shim { call, status }) }
}

impl OctoMap {
    /// An empty tree with cubic cells of `resolution` metres.
    pub fn new(resolution: f64, model: &SensorModel) -> Result<Self> {
        if !(resolution.is_finite() && resolution > 0.0) {
            return Err(Error::InvalidResolution { resolution });
        }
        model.validate()?;
        let raw = RawSensorModel {
            prob_hit: model.prob_hit,
            prob_miss: model.prob_miss,
            clamp_min: model.clamp_min,
            clamp_max: model.clamp_max,
            occupancy_threshold: model.occupancy_threshold,
        };
        let handle = Handle::create(resolution, &raw)
            .ok_or(Error::Shim { call: "rmap_octo_create", status: -1 })?;
        Ok(OctoMap { handle, resolution, model: *model })
    }

    /// Cell edge length in metres.
    pub fn resolution(&self) -> f64 {
        self.resolution
    }

    /// The sensor model this tree was created with.
    pub fn sensor_model(&self) -> &SensorModel {
        &self.model
    }

    /// Tree depth (16 for OctoMap's `OcTree`).
    pub fn tree_depth(&self) -> u32 {
        self.handle.tree_depth()
    }

    /// Half of OctoMap's extent per axis, in metres: keys are 16 bits.
    pub fn extent_limit(&self) -> f64 {
        f64::from(KEY_OFFSET) * self.resolution
    }

    fn check_point(&self, what: impl Fn() -> String, p: &Point3) -> Result<()> {
        if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
            return Err(Error::NonFinite { what: what(), x: p.x, y: p.y, z: p.z });
        }
        let limit = self.extent_limit();
        // Keep one cell of margin: OctoMap converts through f32.
        let inside = |c: f64| c > -limit + self.resolution && c < limit - self.resolution;
        if !(inside(p.x) && inside(p.y) && inside(p.z)) {
            return Err(Error::OutOfExtent { what: what(), x: p.x, y: p.y, z: p.z, limit });
        }
        Ok(())
    }

    /// Integrates one scan: rays from `origin` to every point (OcTree::insertPointCloud).
    ///
    /// Points beyond `max_range` need not be inside OctoMap's extent; all others must be,
    /// because OctoMap would silently drop them.
    pub fn insert_point_cloud(
        &mut self,
        points: &[Point3],
        origin: Point3,
        options: &InsertOptions,
    ) -> Result<()> {
        self.check_point(|| "sensor origin".to_owned(), &origin)?;
        let mut xyz = Vec::with_capacity(points.len() * 3);
        for (i, p) in points.iter().enumerate() {
            let beyond_range = options
                .max_range
                .is_some_and(|r| (p - origin).norm() > r && p.coords.iter().all(|c| c.is_finite()));
            if !beyond_range {
                self.check_point(|| format!("point {i}"), p)?;
            }
            xyz.extend_from_slice(&[p.x, p.y, p.z]);
        }
        let max_range = options.max_range.unwrap_or(-1.0);
        let status = self.handle.insert_point_cloud(
            &xyz,
            [origin.x, origin.y, origin.z],
            max_range,
            options.lazy_eval,
            options.discretize,
        );
        check("rmap_octo_insert_point_cloud", status)
    }

    /// Recomputes inner nodes (needed after lazy insertion).
    pub fn update_inner_occupancy(&mut self) -> Result<()> {
        check("rmap_octo_update_inner_occupancy", self.handle.update_inner_occupancy())
    }

    /// Merges identical children (OcTree::prune).
    pub fn prune(&mut self) -> Result<()> {
        check("rmap_octo_prune", self.handle.prune())
    }

    /// Occupied and free cells at the finest level, plus node counts.
    pub fn counts(&self) -> Result<CellCounts> {
        let (status, [occupied, free, leaf_nodes, nodes]) = self.handle.count_cells();
        check("rmap_octo_count_cells", status)?;
        Ok(CellCounts { occupied, free, leaf_nodes, nodes })
    }

    /// Visits every finest-level cell (pruned leaves expanded) in OctoMap's traversal order.
    pub fn for_each_cell(&self, mut visit: impl FnMut(OctoCell)) -> Result<()> {
        let status = self.handle.for_each_cell(|raw| {
            visit(OctoCell {
                key: raw.key,
                index: raw.key.map(|k| i32::from(k) - KEY_OFFSET),
                center: Point3::new(raw.center[0], raw.center[1], raw.center[2]),
                log_odds: raw.log_odds,
            })
        });
        check("rmap_octo_for_each_cell", status)
    }

    /// Every finest-level cell, sorted by grid index (x, then y, then z).
    pub fn cells(&self) -> Result<Vec<OctoCell>> {
        let mut cells = Vec::new();
        self.for_each_cell(|c| cells.push(c))?;
        cells.sort_unstable_by_key(|c| c.index);
        Ok(cells)
    }

    /// Log-odds of the finest cell containing `p`, or `None` when unknown.
    pub fn search(&self, p: &Point3) -> Result<Option<f32>> {
        let (status, value) = self.handle.search([p.x, p.y, p.z]);
        check("rmap_octo_search", status)?;
        Ok(value)
    }

    /// OcTree::castRay: the first occupied cell along `direction` from `origin`.
    /// Unknown cells stop the ray unless `ignore_unknown`.
    pub fn cast_ray(
        &self,
        origin: &Point3,
        direction: &Vector3,
        ignore_unknown: bool,
        max_range: Option<f64>,
    ) -> Result<RayHit> {
        let (status, hit, end) = self.handle.cast_ray(
            [origin.x, origin.y, origin.z],
            [direction.x, direction.y, direction.z],
            ignore_unknown,
            max_range.unwrap_or(-1.0),
        );
        check("rmap_octo_cast_ray", status)?;
        Ok(RayHit { hit, end: Point3::new(end[0], end[1], end[2]) })
    }

    /// OcTree::memoryUsage: OctoMap's own estimate of the bytes the tree holds.
    pub fn memory_usage(&self) -> usize {
        self.handle.memory_usage()
    }

    /// Writes the maximum-likelihood binary tree (`.bt`, octovis-readable) atomically: to a
    /// temporary file beside `path`, then renamed. The tree in memory is not changed.
    pub fn write_bt(&self, path: &Path) -> Result<()> {
        let write_err = |reason: String| Error::Write { path: path.to_path_buf(), reason };
        let file_name = path.file_name().ok_or_else(|| write_err("not a file path".to_owned()))?;
        let tmp = path.with_file_name(format!(
            ".{}.{}.tmp",
            file_name.to_string_lossy(),
            std::process::id()
        ));
        let c_tmp = CString::new(tmp.to_string_lossy().into_owned())
            .map_err(|_| write_err("path contains a NUL byte".to_owned()))?;
        let status = self.handle.write_binary(&c_tmp);
        if status != ffi::STATUS_OK {
            // Best effort: the temporary may not even exist.
            let _ = std::fs::remove_file(&tmp);
            return Err(if status == ffi::STATUS_IO {
                write_err("OctoMap could not write the file".to_owned())
            } else {
                Error::Shim { call: "rmap_octo_write_binary", status }
            });
        }
        std::fs::rename(&tmp, path).map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            write_err(e.to_string())
        })
    }

    /// `OcTree::write`: the `.ot` file with log-odds, as OctoMap writes it (not atomic: for
    /// comparisons).
    pub fn write_ot(&self, path: &Path) -> Result<()> {
        let c = self.c_path(path)?;
        self.check_write(path, "rmap_octo_write_full", self.handle.write_full(&c))
    }

    /// `OcTree::writeBinary`: the `.bt` file after converting the tree to maximum likelihood
    /// and pruning it (which changes the tree; not atomic: for comparisons).
    pub fn write_bt_max_likelihood(&mut self, path: &Path) -> Result<()> {
        let c = self.c_path(path)?;
        let status = self.handle.write_binary_ml(&c);
        self.check_write(path, "rmap_octo_write_binary_ml", status)
    }

    fn c_path(&self, path: &Path) -> Result<CString> {
        CString::new(path.to_string_lossy().into_owned()).map_err(|_| Error::Write {
            path: path.to_path_buf(),
            reason: "path contains a NUL byte".to_owned(),
        })
    }

    fn check_write(&self, path: &Path, call: &'static str, status: i32) -> Result<()> {
        match status {
            ffi::STATUS_OK => Ok(()),
            ffi::STATUS_IO => Err(Error::Write {
                path: path.to_path_buf(),
                reason: "OctoMap could not write the file".to_owned(),
            }),
            status => Err(Error::Shim { call, status }),
        }
    }
}
