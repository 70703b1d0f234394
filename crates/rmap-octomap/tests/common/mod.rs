//! Shared helpers: locating the real data and reading a KITTI Velodyne frame.

use rmap_geom::Point3;
pub use rmap_testdata::data_dir;

/// A KITTI Velodyne frame: little-endian f32 records x, y, z, reflectance, in metres, sensor at
/// the origin.
pub fn read_kitti(path: &std::path::Path) -> Vec<Point3> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(bytes.len() % 16, 0, "{}: not whole 16-byte records", path.display());
    bytes
        .chunks_exact(16)
        .map(|r| {
            let f = |i: usize| f64::from(f32::from_le_bytes([r[i], r[i + 1], r[i + 2], r[i + 3]]));
            Point3::new(f(0), f(4), f(8))
        })
        .collect()
}
