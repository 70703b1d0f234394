/*!
Evaluation for rmap: workloads, a simulated urban LiDAR scene, and the
measurements behind `rmap compare` (the thesis's §2.3, §3.1 and §3.2 experiments).

# Overview
* [`Scene`] is a city of analytic primitives (buildings with recessed
  windows and doors, poles, trees, parked cars, the ground) with a uniform
  grid for fast ray casting; [`simulate`] drives a rotating multi-beam LiDAR
  ([`LidarParams`]) along a [`Trajectory`] and returns [`SimScan`]s with poses.
* The scans are written by rmap-io's `write_scans` (PLY, PCD or a 3DTK folder with
  poses), like every other file of rmap.

# Example
```
use rmap_eval::{DriveParams, LidarParams, Scene, Trajectory, UrbanParams, simulate};
let city = UrbanParams::preset("street")?;
let scene = Scene::urban(&city, 1)?;
let lidar = LidarParams { beams: 8, step: 5.0, ..LidarParams::default() };
let drive = DriveParams { spacing: 20.0, max_scans: Some(2) };
let scans = simulate(&scene, &Trajectory::serpentine(&city), &lidar, &drive, 1)?;
assert_eq!(scans.len(), 2);
assert_eq!(scans[0].points.len() + scans[0].misses, lidar.rays());
# Ok::<(), rmap_eval::Error>(())
```
*/
// A dependency no target uses is a warning (CI: an error); dev-dependencies that only the
// integration tests or benches use are named in `#[cfg(test)] use x as _;` below.
#![warn(unused_crate_dependencies)]
#![deny(missing_docs)]

mod backends;
mod error;
mod figures;
mod formula;
mod lidar;
mod measure;
mod output;
mod per_scan;
pub mod plan;
mod plots;
mod rng;
mod scene;
mod subject;
mod thesis;
mod workload;

pub use backends::{Integration, MapFactory, RmapApproximator};
pub use error::{Error, Result};
pub use figures::draw_figures;
pub use lidar::{DriveParams, LidarParams, SimScan, Trajectory, simulate};
pub use measure::{
    ApproxOutcome, ApproxPlan, Approximator, OccupancyPlan, Progress, Row, RowSink, Silent, Spread,
    measure_approx, measure_occupancy,
};
pub use output::{
    Machine, Series, StreamingCsv, Summary, series, stage_report, stage_results_csv, stage_summary,
};
pub use per_scan::{PER_SCAN_HEADER, PerScanRun, draw_per_scan, read_per_scan};
pub use plots::plots_available;
pub use scene::{Scene, UrbanParams};
pub use subject::{Subject, SubjectFactory, SubjectStats};
pub use thesis::{ThesisRun, Verdict, run_thesis};
pub use workload::{
    UrbanSpec, WorkScan, Workload, random_workload, real_workload, real_workload_with,
    urban_workload,
};
