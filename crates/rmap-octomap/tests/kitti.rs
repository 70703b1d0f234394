//! OctoMap checking itself on a real KITTI frame: verifies the shim end to end against the
//! counts OctoMap 1.9's own tools report for this frame at 0.1 m.

mod common;

use rmap_geom::Point3;
use rmap_octomap::{InsertOptions, OctoMap, SensorModel};

#[test]
fn kitti_frame_gives_octomaps_reference_counts() {
    let Some(data) = common::data_dir() else { return };
    let points = common::read_kitti(&data.join("lidar/kitti_velodyne_000000.bin"));
    assert_eq!(points.len(), 124_668, "true point count from SOURCES.md");

    let mut map = OctoMap::new(0.1, &SensorModel::default()).unwrap();
    map.insert_point_cloud(&points, Point3::origin(), &InsertOptions::default()).unwrap();
    let counts = map.counts().unwrap();
    assert_eq!(counts.occupied, 60_152);
    assert_eq!(counts.free, 4_377_273);

    // The expanded cell list stands for exactly the same finest-level cells, in sorted order,
    // with occupied = log-odds ≥ 0 (p ≥ 0.5).
    let cells = map.cells().unwrap();
    assert_eq!(cells.len() as u64, counts.occupied + counts.free);
    assert!(cells.windows(2).all(|w| w[0].index < w[1].index));
    let occupied = cells.iter().filter(|c| c.log_odds >= 0.0).count() as u64;
    assert_eq!(occupied, counts.occupied);

    // A cell's centre lies in its index's cell, and search finds it with the same value.
    for c in cells.iter().step_by(100_003) {
        for axis in 0..3 {
            let lo = f64::from(c.index[axis]) * 0.1;
            assert!(c.center[axis] > lo && c.center[axis] < lo + 0.1, "{c:?}");
        }
        assert_eq!(map.search(&c.center).unwrap(), Some(c.log_odds));
    }
    // OctoMap's own estimate; a map this size holds well over a megabyte.
    assert!(map.memory_usage() > 1 << 20);
}
