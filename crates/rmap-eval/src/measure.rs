//! The measurement loop: every structure on every workload and parameter,
//! repeated, as tidy rows.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::time::Instant;

use rmap_geom::Point3;

use crate::error::{Error, Result};
use crate::plan::Structure;
use crate::subject::SubjectFactory;
use crate::workload::{WorkScan, Workload};
use rmap_map::CountingAlloc;

/// One measured value: the tidy row of `results.csv`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Row {
    /// `occupancy` (a structure holding an occupancy grid) or `approx3d`.
    pub experiment: &'static str,
    /// `random`, `urban` or `real`.
    pub workload: &'static str,
    /// `all`, or the input file the row is about.
    pub input: String,
    /// The structure (`octree`, `hash`, `kdtree`, `rtree`, `octomap`, `approx3d`).
    pub structure: String,
    /// Points of the workload (of `input` for per-file rows).
    pub points: u64,
    /// Half-size of the random cube (m), empty otherwise.
    pub extent: Option<f64>,
    /// Cell size (m), empty for approx3d.
    pub resolution: Option<f64>,
    /// ε of approx3d, empty otherwise.
    pub epsilon: Option<f64>,
    /// What was measured.
    pub metric: &'static str,
    /// `s`, `bytes`, `count` or `share` (a fraction of 1).
    pub unit: &'static str,
    /// Repeat number, from 1.
    pub repeat: u32,
    /// The value.
    pub value: f64,
}

/// The stable column order of `results.csv`.
pub const COLUMNS: [&str; 12] = [
    "experiment",
    "workload",
    "input",
    "structure",
    "points",
    "extent",
    "resolution",
    "epsilon",
    "metric",
    "unit",
    "repeat",
    "value",
];

/// Occupancy structures on one workload across resolutions (borrowed: a workload is
/// measured by several plans without a copy).
#[derive(Debug, Clone, Copy)]
pub struct OccupancyPlan<'a> {
    /// The workload.
    pub workload: &'a Workload,
    /// Half-size of the random cube, for the `extent` column.
    pub extent: Option<f64>,
    /// Cell sizes (m).
    pub resolutions: &'a [f64],
    /// Structures to run.
    pub structures: &'a [Structure],
}

/// approximate3d on one workload's merged cloud across ε, beside an occupancy
/// grid of the same cloud.
#[derive(Debug, Clone, Copy)]
pub struct ApproxPlan<'a> {
    /// The workload (all scans merged).
    pub workload: &'a Workload,
    /// The ε values.
    pub epsilons: &'a [f64],
    /// ω, the smallest volume split (m³).
    pub omega: f64,
    /// Structure and cell size of the occupancy grid set beside it (Fig. 3.14).
    pub grid: Option<(Structure, f64)>,
}

/// What one approximate3d run gives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ApproxOutcome {
    /// Seconds to approximate.
    pub approx_s: f64,
    /// Seconds to build the rectangles' R-tree.
    pub rtree_s: f64,
    /// Rectangles stored.
    pub rectangles: u64,
    /// Undefined points.
    pub undefined: u64,
    /// Bytes of the rectangle set in its R-tree, as it reports them.
    pub memory_bytes: u64,
    /// Live heap bytes the rectangle set holds, when the counting allocator is registered.
    pub heap_bytes: Option<u64>,
}

/// Runs the rectangle approximation.
pub trait Approximator {
    /// Approximate `points` at `epsilon`, `omega`.
    fn approximate(&self, points: &[Point3], epsilon: f64, omega: f64) -> Result<ApproxOutcome>;
}

/// Progress reports: one tick per finished unit of work.
pub trait Progress {
    /// A new stage with `units` units of work.
    fn stage(&mut self, name: &str, units: u64);
    /// One unit done.
    fn tick(&mut self);
    /// What the next unit is (`rtree 0.1 m, repeat 2`); shown beside the bar.
    fn note(&mut self, _what: &str) {}
}

/// Where finished rows go: a `Vec`, or a sink that writes them out as they come (so an
/// interrupted run keeps what it measured).
pub trait RowSink {
    /// Take the rows of one finished measurement.
    fn put(&mut self, rows: Vec<Row>) -> Result<()>;
}

impl RowSink for Vec<Row> {
    fn put(&mut self, rows: Vec<Row>) -> Result<()> {
        self.extend(rows);
        Ok(())
    }
}

/// Progress that reports nothing (the unit tests').
#[cfg(test)]
#[derive(Debug, Default)]
pub struct Silent;

#[cfg(test)]
impl Progress for Silent {
    fn stage(&mut self, _: &str, _: u64) {}
    fn tick(&mut self) {}
}

/// Measure every structure of `plan`, `repeat` times, appending rows.
pub fn measure_occupancy(
    plan: &OccupancyPlan<'_>,
    factory: &dyn SubjectFactory,
    repeat: u32,
    progress: &mut dyn Progress,
    sink: &mut dyn RowSink,
) -> Result<()> {
    let w = plan.workload;
    let all_points = w.merged_points();
    let inputs = w.inputs();
    let mut input_points: BTreeMap<&str, (u64, u64)> = BTreeMap::new();
    for s in &w.scans {
        let e = input_points.entry(s.input.as_str()).or_default();
        e.0 += s.points.len() as u64;
        e.1 += 1;
    }
    let heap_counted = CountingAlloc::is_active();
    start_thread_pool();
    progress.stage(
        &format!("{} {}", w.kind, w.label),
        (plan.resolutions.len() * plan.structures.len()) as u64 * u64::from(repeat),
    );
    for &res in plan.resolutions {
        for structure in plan.structures {
            for r in 1..=repeat {
                let row = |input: &str,
                           points: u64,
                           metric: &'static str,
                           unit: &'static str,
                           value: f64| Row {
                    experiment: "occupancy",
                    workload: w.kind,
                    input: input.to_owned(),
                    structure: structure.to_string(),
                    points,
                    extent: plan.extent,
                    resolution: Some(res),
                    epsilon: None,
                    metric,
                    unit,
                    repeat: r,
                    value,
                };
                progress.note(&format!("{structure} {} m, repeat {r}/{repeat}", fmt_num(res)));
                let mut rows = Vec::new();
                let live_before = CountingAlloc::live();
                let mut subject = factory.create(*structure, res)?;
                let mut per_input: BTreeMap<&str, f64> = BTreeMap::new();
                let t_all = Instant::now();
                for s in &w.scans {
                    let t = Instant::now();
                    subject.insert(s)?;
                    *per_input.entry(s.input.as_str()).or_default() += t.elapsed().as_secs_f64();
                }
                subject.finish()?;
                let insert_s = t_all.elapsed().as_secs_f64();
                let heap = CountingAlloc::live().saturating_sub(live_before);

                let t = Instant::now();
                let found = subject.lookup(&all_points)?;
                let lookup_s = t.elapsed().as_secs_f64();
                let t = Instant::now();
                let visited = subject.visit_occupied()?;
                let visit_s = t.elapsed().as_secs_f64();
                let stats = subject.stats()?;
                let heap_counted = heap_counted && subject.heap_counted();
                drop(subject);
                if visited != stats.occupied {
                    return Err(Error::Structure {
                        structure: structure.to_string(),
                        message: format!(
                            "visited {visited} occupied cells but reports {}",
                            stats.occupied
                        ),
                    });
                }

                let n = all_points.len() as u64;
                let scans = w.scans.len().max(1) as f64;
                rows.push(row("all", n, "insert_s", "s", insert_s));
                rows.push(row("all", n, "insert_per_scan_s", "s", insert_s / scans));
                // Per-file rows when the workload has several inputs (the thesis's per-file figures).
                if inputs.len() > 1 {
                    for input in &inputs {
                        let (pts, sc) = input_points.get(input.as_str()).copied().unwrap_or((0, 1));
                        let secs = per_input.get(input.as_str()).copied().unwrap_or(0.0);
                        rows.push(row(input, pts, "insert_s", "s", secs));
                        rows.push(row(
                            input,
                            pts,
                            "insert_per_scan_s",
                            "s",
                            secs / sc.max(1) as f64,
                        ));
                    }
                }
                rows.push(row("all", n, "lookup_s", "s", lookup_s));
                rows.push(row("all", n, "lookups_occupied", "count", found as f64));
                rows.push(row("all", n, "visit_s", "s", visit_s));
                rows.push(row("all", n, "cells", "count", stats.cells as f64));
                rows.push(row("all", n, "occupied_cells", "count", stats.occupied as f64));
                rows.push(row("all", n, "memory_bytes", "bytes", stats.memory_bytes as f64));
                if heap_counted {
                    rows.push(row("all", n, "heap_bytes", "bytes", heap as f64));
                }
                if let Some(f) = stats.formula_bytes {
                    rows.push(row("all", n, "formula_bytes", "bytes", f as f64));
                }
                if let Some(d) = stats.depth {
                    rows.push(row("all", n, "depth", "count", d as f64));
                }
                if let Some(d) = stats.fitted_depth {
                    rows.push(row("all", n, "fitted_depth", "count", d as f64));
                }
                sink.put(rows)?;
                progress.tick();
            }
        }
    }
    Ok(())
}

/// Measure approximate3d across ε (and the occupancy grid beside it), appending rows.
pub fn measure_approx(
    plan: &ApproxPlan<'_>,
    approximator: &dyn Approximator,
    factory: &dyn SubjectFactory,
    repeat: u32,
    progress: &mut dyn Progress,
    sink: &mut dyn RowSink,
) -> Result<()> {
    let w = plan.workload;
    let points = w.merged_points();
    let n = points.len() as u64;
    start_thread_pool();
    progress.stage(
        &format!("approx3d {}", w.label),
        (plan.epsilons.len() as u64 + u64::from(plan.grid.is_some())) * u64::from(repeat),
    );
    for &eps in plan.epsilons {
        for r in 1..=repeat {
            progress.note(&format!("ε {}, repeat {r}/{repeat}", fmt_num(eps)));
            let o = approximator.approximate(&points, eps, plan.omega)?;
            let row = |metric: &'static str, unit: &'static str, value: f64| Row {
                experiment: "approx3d",
                workload: w.kind,
                input: "all".into(),
                structure: "approx3d".into(),
                points: n,
                extent: None,
                resolution: None,
                epsilon: Some(eps),
                metric,
                unit,
                repeat: r,
                value,
            };
            // The undefined share beside every box count: at ε near 1 on a sparse cloud most
            // points end up undefined and the box count falls with them.
            let share = if n == 0 { 0.0 } else { o.undefined as f64 / n as f64 };
            sink.put(
                vec![
                    row("approx_s", "s", o.approx_s),
                    row("rtree_s", "s", o.rtree_s),
                    row("rectangles", "count", o.rectangles as f64),
                    row("undefined", "count", o.undefined as f64),
                    row("undefined_share", "share", share),
                    row("memory_bytes", "bytes", o.memory_bytes as f64),
                ]
                .into_iter()
                .chain(o.heap_bytes.map(|h| row("heap_bytes", "bytes", h as f64)))
                .collect(),
            )?;
            progress.tick();
        }
    }
    if let Some((structure, res)) = &plan.grid {
        // The occupancy grid of the same cloud: its cells are its rectangles (Fig. 3.14).
        // It sees the endpoints, no rays: scans with an origin are copied without it once,
        // outside the timed loop.
        let endpoints: Vec<Cow<'_, WorkScan>> = w
            .scans
            .iter()
            .map(|s| match s.origin {
                None => Cow::Borrowed(s),
                Some(_) => Cow::Owned(WorkScan { origin: None, ..s.clone() }),
            })
            .collect();
        for r in 1..=repeat {
            progress.note(&format!("grid {structure} {} m, repeat {r}/{repeat}", fmt_num(*res)));
            let live_before = CountingAlloc::live();
            let mut subject = factory.create(*structure, *res)?;
            let t = Instant::now();
            for s in &endpoints {
                subject.insert(s)?;
            }
            subject.finish()?;
            let secs = t.elapsed().as_secs_f64();
            let heap = CountingAlloc::live().saturating_sub(live_before);
            let stats = subject.stats()?;
            let heap_counted = CountingAlloc::is_active() && subject.heap_counted();
            let row = |metric: &'static str, unit: &'static str, value: f64| Row {
                experiment: "approx3d",
                workload: w.kind,
                input: "all".into(),
                structure: format!("grid-{structure}"),
                points: n,
                extent: None,
                resolution: Some(*res),
                epsilon: None,
                metric,
                unit,
                repeat: r,
                value,
            };
            let mut rows = vec![
                row("insert_s", "s", secs),
                row("rectangles", "count", stats.occupied as f64),
                row("cells", "count", stats.cells as f64),
                row("memory_bytes", "bytes", stats.memory_bytes as f64),
            ];
            if heap_counted {
                rows.push(row("heap_bytes", "bytes", heap as f64));
            }
            sink.put(rows)?;
            progress.tick();
        }
    }
    Ok(())
}

/// Start rayon's worker threads and have every thread walk a few rays (once per process)
/// before a live-heap window opens. The pool is built on first use, and its allocations, made
/// while the first structure (or rectangle set) that uses it is measured, were counted into
/// its heap (15–19 KiB more on the first octree of a run, a different amount each run); the
/// ray walkers keep their buffers per thread from call to call (about 100 KiB a thread), which
/// the first structure measured would hold too.
fn start_thread_pool() {
    rayon::broadcast(|_| walk_a_few_rays());
    walk_a_few_rays();
}

/// Rays enough for the lane walkers (more than a lane group), through a throwaway update.
fn walk_a_few_rays() {
    let Ok(grid) = rmap_geom::Grid::cubic(0.5) else { return };
    let ends: Vec<Point3> =
        (0..64).map(|i| Point3::new(1.0 + 0.1 * i as f64, 2.0 - 0.05 * i as f64, 0.5)).collect();
    let origin = Point3::new(0.0, 0.0, 0.0);
    // Its result only matters as the walk it makes; an error cannot come from these rays.
    let _ = rmap_map::compute_scan_update(&grid, &origin, &ends, &Default::default());
}

/// A row's identity without its repeat: rows sharing it are repeats of one measurement.
pub fn series_key(r: &Row) -> String {
    format!(
        "{}|{}|{}|{}|{}|{}|{}|{}|{}",
        r.experiment,
        r.workload,
        r.input,
        r.structure,
        r.points,
        fmt_opt(r.extent),
        fmt_opt(r.resolution),
        fmt_opt(r.epsilon),
        r.metric
    )
}

/// An optional number as CSV writes it: empty when absent.
pub fn fmt_opt(v: Option<f64>) -> String {
    v.map(fmt_num).unwrap_or_default()
}

/// A number in its shortest round-trip form (`0.1`, `30000`, `1.5e-7`): stable across runs.
pub fn fmt_num(v: f64) -> String {
    if v.fract() == 0.0 && v.abs() < 1e15 { format!("{}", v as i64) } else { format!("{v}") }
}

/// Median, minimum and maximum of a series of repeats.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Spread {
    /// Median (mean of the middle two for an even count).
    pub median: f64,
    /// Minimum.
    pub min: f64,
    /// Maximum.
    pub max: f64,
}

impl Spread {
    /// The spread of `values` (none for an empty series).
    pub fn of(values: &[f64]) -> Option<Spread> {
        if values.is_empty() {
            return None;
        }
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        let m = v.len() / 2;
        let median = if v.len() % 2 == 1 { v[m] } else { (v[m - 1] + v[m]) / 2.0 };
        Some(Spread { median, min: v[0], max: v[v.len() - 1] })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_and_number_format() {
        assert_eq!(Spread::of(&[3.0, 1.0, 2.0]), Some(Spread { median: 2.0, min: 1.0, max: 3.0 }));
        assert_eq!(Spread::of(&[4.0, 1.0]).unwrap().median, 2.5);
        assert_eq!(Spread::of(&[]), None);
        assert_eq!(fmt_num(30000.0), "30000");
        assert_eq!(fmt_num(0.1), "0.1");
        assert_eq!(fmt_opt(None), "");
    }
}
