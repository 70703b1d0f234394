//! The structures under test: rmap-map's four backends, approximate3d from
//! rmap-approx, and (feature `octomap-peer`) OctoMap itself.
//!
//! The map backends are driven through rmap-map's public scan integration
//! (`compute_scan_update` + `OccupancyStore::apply_scan`), the same code
//! `OccupancyMap::insert_scan` runs, but holding each concrete store so its own
//! depth (tree height) can be read.

use std::time::Instant;

use rmap_geom::{Grid, Point3};
use rmap_map::{
    BlockHash, InsertOptions, KdTreeStore, OccupancyStore, Octree, RTreeAnchor, RTreeStore,
    SensorModel, Structure,
};

use crate::error::{Error, Result};
use crate::formula;
use crate::measure::{ApproxOutcome, Approximator};
use crate::subject::{Subject, SubjectFactory, SubjectStats};
use crate::workload::WorkScan;

/// How scans are integrated by every structure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Integration {
    /// Cast rays from the sensor origin (scans that have one); else endpoints only.
    pub rays: bool,
    /// Rays longer than this clear space up to it and add no hit.
    pub max_range: Option<f64>,
    /// The sensor model.
    pub model: SensorModel,
}

impl Default for Integration {
    fn default() -> Self {
        Integration { rays: true, max_range: None, model: SensorModel::octomap() }
    }
}

/// rmap's four structures (plus `octomap` when built with the peer).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MapFactory {
    /// How scans are integrated.
    pub integration: Integration,
}

impl SubjectFactory for MapFactory {
    fn structures(&self) -> Vec<String> {
        let mut v: Vec<String> = Structure::ALL.iter().map(|s| s.to_string()).collect();
        if cfg!(feature = "octomap-peer") {
            v.push("octomap".into());
        }
        v
    }

    fn create(&self, structure: &str, resolution: f64) -> Result<Box<dyn Subject>> {
        let grid = Grid::cubic(resolution)
            .map_err(|e| Error::Invalid(format!("resolution {resolution}: {e}")))?;
        let i = self.integration;
        #[cfg(feature = "octomap-peer")]
        if structure == "octomap" {
            return Ok(Box::new(peer::OctoSubject::new(resolution, i)?));
        }
        let Some(structure) = Structure::from_name(structure) else {
            return Err(Error::Invalid(format!(
                "unknown structure {structure:?} (expected {})",
                self.structures().join(", ")
            )));
        };
        Ok(match structure {
            Structure::Octree => Box::new(MapSubject::new(
                Octree::new(),
                grid,
                i,
                |_| Some(rmap_geom::KEY_BITS as u64),
                formula::octree_bytes,
            )),
            Structure::Hash => Box::new(MapSubject::new(
                BlockHash::new(),
                grid,
                i,
                |_| None,
                formula::hash_table_bytes,
            )),
            Structure::KdTree => Box::new(MapSubject::new(
                KdTreeStore::new(),
                grid,
                i,
                |s| Some(s.height() as u64),
                |c| formula::kd_tree_bytes(c.len()),
            )),
            Structure::RTree => Box::new(MapSubject::new(
                RTreeStore::new(grid, RTreeAnchor::Grid),
                grid,
                i,
                |s| Some(s.height() as u64),
                |c| formula::r_tree_bytes(c.len()),
            )),
        })
    }
}

struct MapSubject<S> {
    store: S,
    grid: Grid,
    integration: Integration,
    threshold: f32,
    depth: fn(&S) -> Option<u64>,
    formula: fn(&[[i32; 3]]) -> u64,
}

impl<S: OccupancyStore> MapSubject<S> {
    fn new(
        store: S,
        grid: Grid,
        integration: Integration,
        depth: fn(&S) -> Option<u64>,
        formula: fn(&[[i32; 3]]) -> u64,
    ) -> Self {
        let threshold = integration.model.threshold_log();
        MapSubject { store, grid, integration, threshold, depth, formula }
    }

    fn fail(&self, e: impl std::fmt::Display) -> Error {
        Error::Structure { structure: self.store.name().to_owned(), message: e.to_string() }
    }
}

impl<S: OccupancyStore> Subject for MapSubject<S> {
    fn insert(&mut self, scan: &WorkScan) -> Result<()> {
        let (origin, rays) = match scan.origin {
            Some(o) if self.integration.rays => (o, true),
            _ => (scan.points.first().copied().unwrap_or_else(Point3::origin), false),
        };
        let opts = InsertOptions {
            rays,
            max_range: self.integration.max_range,
            ..InsertOptions::default()
        };
        let update = rmap_map::compute_scan_update(&self.grid, &origin, &scan.points, &opts)
            .map_err(|e| self.fail(format!("{} {}: {e}", scan.input, scan.name)))?;
        let (hit, miss) = (self.integration.model.hit(), self.integration.model.miss());
        if self.store.wants_hit_points() {
            let hits: Vec<Point3> = scan
                .points
                .iter()
                .filter(|p| !rays || opts.max_range.is_none_or(|r| (*p - origin).norm() <= r))
                .copied()
                .collect();
            self.store.apply_scan_hits(&update, &hits, &hit, &miss);
        } else {
            self.store.apply_scan(&update, &hit, &miss);
        }
        Ok(())
    }

    fn lookup(&self, points: &[Point3]) -> Result<u64> {
        let mut occupied = 0;
        for p in points {
            let key = self.grid.key(p).map_err(|e| self.fail(e))?;
            occupied += u64::from(self.store.get(key).is_some_and(|l| l >= self.threshold));
        }
        Ok(occupied)
    }

    fn visit_occupied(&self) -> Result<u64> {
        let mut n = 0;
        let t = self.threshold;
        self.store.for_each_cell(&mut |_, l| n += u64::from(l >= t));
        Ok(n)
    }

    fn stats(&self) -> Result<SubjectStats> {
        let mut keys = Vec::with_capacity(self.store.len());
        let mut occupied = 0;
        let t = self.threshold;
        self.store.for_each_cell(&mut |k, l| {
            keys.push(k.to_array());
            occupied += u64::from(l >= t);
        });
        Ok(SubjectStats {
            cells: keys.len() as u64,
            occupied,
            memory_bytes: self.store.memory_bytes() as u64,
            depth: (self.depth)(&self.store),
            formula_bytes: Some((self.formula)(&keys)),
        })
    }
}

/// approximate3d (rmap-approx) with its rectangles put in an R-tree.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RmapApproximator {
    /// Use the parallel variant.
    pub parallel: bool,
}

impl Approximator for RmapApproximator {
    fn approximate(&self, points: &[Point3], epsilon: f64, omega: f64) -> Result<ApproxOutcome> {
        let params = rmap_approx::Approx3dParams { epsilon, omega, parallel: self.parallel };
        let t = Instant::now();
        let a = rmap_approx::approximate3d(points, &params)?;
        let approx_s = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let set = rmap_approx::RectSet::new(a.cuboids.iter().map(|c| c.bounds).collect());
        let rtree_s = t.elapsed().as_secs_f64();
        Ok(ApproxOutcome {
            approx_s,
            rtree_s,
            rectangles: set.len() as u64,
            undefined: a.undefined.len() as u64,
            memory_bytes: set.memory_bytes() as u64,
        })
    }
}

#[cfg(feature = "octomap-peer")]
mod peer {
    //! OctoMap (system liboctomap through rmap-octomap's shim) as a subject.

    use rmap_geom::Point3;
    use rmap_octomap::{InsertOptions, OctoMap, SensorModel};

    use super::Integration;
    use crate::error::{Error, Result};
    use crate::subject::{Subject, SubjectStats};
    use crate::workload::WorkScan;

    pub(super) struct OctoSubject {
        map: OctoMap,
        integration: Integration,
        threshold: f32,
    }

    fn fail(e: impl std::fmt::Display) -> Error {
        Error::Structure { structure: "octomap".into(), message: e.to_string() }
    }

    impl OctoSubject {
        pub(super) fn new(resolution: f64, integration: Integration) -> Result<Self> {
            let m = &integration.model;
            let model = SensorModel {
                prob_hit: m.p_hit,
                prob_miss: m.p_miss,
                clamp_min: m.clamp_min,
                clamp_max: m.clamp_max,
                occupancy_threshold: m.occupied_threshold,
            };
            let threshold = m.threshold_log();
            Ok(OctoSubject {
                map: OctoMap::new(resolution, &model).map_err(fail)?,
                integration,
                threshold,
            })
        }
    }

    impl Subject for OctoSubject {
        fn insert(&mut self, scan: &WorkScan) -> Result<()> {
            let opts =
                InsertOptions { max_range: self.integration.max_range, ..InsertOptions::default() };
            match scan.origin {
                Some(o) if self.integration.rays => {
                    self.map.insert_point_cloud(&scan.points, o, &opts).map_err(fail)
                }
                _ => {
                    // Endpoints only: a zero-length ray per point marks just its cell
                    // (OctoMap has no batch call for that through the shim).
                    for p in &scan.points {
                        self.map
                            .insert_point_cloud(std::slice::from_ref(p), *p, &opts)
                            .map_err(fail)?;
                    }
                    Ok(())
                }
            }
        }

        fn lookup(&self, points: &[Point3]) -> Result<u64> {
            let mut n = 0;
            for p in points {
                n += u64::from(
                    self.map.search(p).map_err(fail)?.is_some_and(|l| l >= self.threshold),
                );
            }
            Ok(n)
        }

        fn visit_occupied(&self) -> Result<u64> {
            let mut n = 0;
            self.map
                .for_each_cell(|c| n += u64::from(c.log_odds >= self.threshold))
                .map_err(fail)?;
            Ok(n)
        }

        fn stats(&self) -> Result<SubjectStats> {
            let c = self.map.counts().map_err(fail)?;
            Ok(SubjectStats {
                cells: c.occupied + c.free,
                occupied: c.occupied,
                memory_bytes: self.map.memory_usage() as u64,
                depth: Some(u64::from(self.map.tree_depth())),
                formula_bytes: None,
            })
        }
    }
}
