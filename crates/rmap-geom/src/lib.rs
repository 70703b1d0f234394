/*!
Geometry shared by every rmap crate: points, axis-aligned boxes and rigid poses.

# Brief overview
* [`Point3`] / [`Vector3`] are nalgebra's `f64` types (metres, right-handed, z up).
* [`Aabb3`] is an axis-aligned box (a cuboid) with inclusive bounds.
* [`Pose`] is a rigid transform (sensor → world).
* [`Grid`] maps points to [`CellKey`]s of a grid of cuboid cells (21-bit signed keys per axis).
* [`for_each_ray_cell`] walks the cells of a sensor ray (3D DDA, OctoMap's traversal).

# Example
```
use rmap_geom::{Aabb3, Point3};
let mut b = Aabb3::empty();
b.extend(&Point3::new(0.0, 0.0, 0.0));
b.extend(&Point3::new(1.0, 2.0, 3.0));
assert_eq!(b.volume(), 6.0);
assert!(b.contains(&Point3::new(0.5, 1.0, 1.5)));
```
*/
// A dependency no target uses is a warning (CI: an error); dev-dependencies that only the
// integration tests or benches use are named in `#[cfg(test)] use x as _;` below.
#![warn(unused_crate_dependencies)]
#![deny(missing_docs)]

mod aabb;
pub mod block;
mod block_walk;
mod key;
mod pose;
mod ray;

pub use aabb::Aabb3;
pub use block_walk::{BlockSink, walk_into_blocks, walk_one_by_one};
pub use key::{CellKey, Grid, GridError, GridResult, KEY_BITS, KEY_MAX, KEY_MIN};
pub use pose::{Pose, pose_from_matrix};
pub use ray::{RayArith, RayOrigin, RayWalk, for_each_ray_cell, ray_keys, try_for_each_ray_cell};

/// A point in metres.
pub type Point3 = nalgebra::Point3<f64>;
/// A vector in metres.
pub type Vector3 = nalgebra::Vector3<f64>;
/// A 3×3 matrix.
pub type Matrix3 = nalgebra::Matrix3<f64>;
/// A 4×4 homogeneous matrix.
pub type Matrix4 = nalgebra::Matrix4<f64>;
