/*!
Geometry shared by every rmap crate: points, axis-aligned boxes and rigid poses.

# Brief overview
* [`Point3`] / [`Vector3`] are nalgebra's `f64` types (metres, right-handed, z up).
* [`Aabb3`] is an axis-aligned box (a cuboid) with inclusive bounds.
* [`Pose`] is a rigid transform (sensor → world).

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
#![deny(missing_docs)]

mod aabb;
mod pose;

pub use aabb::Aabb3;
pub use pose::{Pose, pose_from_matrix};

/// A point in metres.
pub type Point3 = nalgebra::Point3<f64>;
/// A vector in metres.
pub type Vector3 = nalgebra::Vector3<f64>;
/// A 3×3 matrix.
pub type Matrix3 = nalgebra::Matrix3<f64>;
/// A 4×4 homogeneous matrix.
pub type Matrix4 = nalgebra::Matrix4<f64>;
