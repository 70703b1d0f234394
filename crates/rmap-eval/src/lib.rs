/*!
Evaluation for rmap: workloads, a simulated urban LiDAR scene, and the
measurements behind `rmap compare` (the thesis's §2.3, §3.1 and §3.2 experiments).

# Overview
* [`Scene`] is a city of analytic primitives (buildings with recessed
  windows and doors, poles, trees, parked cars, the ground) with a uniform
  grid for fast ray casting; [`simulate`] drives a rotating multi-beam LiDAR
  ([`LidarParams`]) along a [`Trajectory`] and returns [`SimScan`]s with poses.
* [`write_scans`] writes scans as PLY, PCD or a 3DTK folder with poses.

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
#![deny(missing_docs)]

mod error;
mod lidar;
mod rng;
mod scene;
mod writers;

pub use error::{Error, Result};
pub use lidar::{DriveParams, LidarParams, SimScan, Trajectory, poses, simulate};
pub use rng::SeededRng;
pub use scene::{Hit, Kind, Primitive, Scene, Shape, UrbanParams};
pub use writers::{ScanFormat, atomic_write, pose_from_uos, pose_to_uos, to_uos, write_scans};
