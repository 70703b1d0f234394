//! Shared helpers: locating the real data and reading a KITTI Velodyne frame.

use std::path::PathBuf;

use rmap_geom::Point3;

/// The real-data folder (env `RMAP_DATA`, default `../shared/data` beside the workspace).
/// `None` (with a note) when it is missing; panics when it is missing under CI.
pub fn data_dir() -> Option<PathBuf> {
    let dir = std::env::var_os("RMAP_DATA").map(PathBuf::from).unwrap_or_else(|| {
        PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data"))
    });
    if dir.is_dir() {
        return Some(dir);
    }
    assert!(
        std::env::var_os("CI").is_none(),
        "real data folder {} is missing (set RMAP_DATA)",
        dir.display()
    );
    eprintln!("note: skipping, real data folder {} is missing (set RMAP_DATA)", dir.display());
    None
}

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
