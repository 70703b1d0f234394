//! The ray walk's floor, shared by the profiling examples (`#[path]`-included: examples share
//! no crate of their own).

use rmap_geom::{Grid, Point3, RayArith, RayWalk};

/// The walk floor: every ray from `origin` (rounded to f32, as the OctoMap walk does) to each
/// point stepped to its end, nothing stored; returns the steps (the cells the rays visit).
pub fn walk_floor(grid: &Grid, origin: &Point3, points: &[Point3]) -> u64 {
    let f = |p: &Point3| Point3::new(p.x as f32 as f64, p.y as f32 as f64, p.z as f32 as f64);
    let o = f(origin);
    let mut steps = 0u64;
    for p in points {
        if let Ok(Some(mut w)) = RayWalk::new(grid, &o, p, RayArith::OctoMapF32) {
            steps += 1;
            while w.advance().is_some() {
                steps += 1;
            }
        }
    }
    steps
}
