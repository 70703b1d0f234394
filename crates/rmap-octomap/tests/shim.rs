//! The shim's behaviour on small hand-made scans whose answers follow from OctoMap's rules.

use rmap_geom::{Point3, Vector3};
use rmap_octomap::{Error, InsertOptions, OctoMap, SensorModel};

const RES: f64 = 0.1;

/// Centre of grid cell (i, j, k) at 0.1 m.
fn centre(i: i32, j: i32, k: i32) -> Point3 {
    Point3::new((f64::from(i) + 0.5) * RES, (f64::from(j) + 0.5) * RES, (f64::from(k) + 0.5) * RES)
}

fn logit(p: f64) -> f64 {
    (p / (1.0 - p)).ln()
}

/// One ray along +x from cell 0 to cell 10: cells 0..=9 free, cell 10 occupied.
fn one_ray() -> OctoMap {
    let mut map = OctoMap::new(RES, &SensorModel::default()).unwrap();
    map.insert_point_cloud(&[centre(10, 0, 0)], centre(0, 0, 0), &InsertOptions::default())
        .unwrap();
    map
}

#[test]
fn a_ray_along_an_axis_frees_its_cells_and_hits_its_end() {
    let map = one_ray();
    let counts = map.counts().unwrap();
    assert_eq!((counts.occupied, counts.free), (1, 10));
    let cells = map.cells().unwrap();
    let indices: Vec<[i32; 3]> = cells.iter().map(|c| c.index).collect();
    let expected: Vec<[i32; 3]> = (0..=10).map(|i| [i, 0, 0]).collect();
    assert_eq!(indices, expected);
    let hit = cells.last().unwrap().log_odds;
    assert!((f64::from(hit) - logit(0.7)).abs() < 1e-6, "{hit}");
    assert!((f64::from(cells[0].log_odds) - logit(0.4)).abs() < 1e-6);
    assert_eq!(cells[0].key, [32768, 32768, 32768]);
}

#[test]
fn clamping_bounds_repeated_hits() {
    let mut map = OctoMap::new(RES, &SensorModel::default()).unwrap();
    for _ in 0..20 {
        map.insert_point_cloud(&[centre(3, 0, 0)], centre(0, 0, 0), &InsertOptions::default())
            .unwrap();
    }
    let occupied = map.search(&centre(3, 0, 0)).unwrap().unwrap();
    let free = map.search(&centre(1, 0, 0)).unwrap().unwrap();
    assert!((f64::from(occupied) - logit(0.971)).abs() < 1e-5, "{occupied}");
    assert!((f64::from(free) - logit(0.1192)).abs() < 1e-5, "{free}");
}

#[test]
fn search_tells_unknown_from_known() {
    let map = one_ray();
    assert!(map.search(&centre(5, 0, 0)).unwrap().is_some());
    assert_eq!(map.search(&centre(5, 3, 0)).unwrap(), None);
}

#[test]
fn cast_ray_stops_at_the_occupied_cell() {
    let map = one_ray();
    let hit = map.cast_ray(&centre(0, 0, 0), &Vector3::x(), false, None).unwrap();
    assert!(hit.hit);
    assert!((hit.end - centre(10, 0, 0)).norm() < 1e-6, "{:?}", hit.end);
    // Backwards the first cell beyond the origin is unknown: no hit.
    let miss = map.cast_ray(&centre(0, 0, 0), &-Vector3::x(), false, None).unwrap();
    assert!(!miss.hit);
    // A range shorter than the distance to the wall stops before it.
    let short = map.cast_ray(&centre(0, 0, 0), &Vector3::x(), true, Some(0.5)).unwrap();
    assert!(!short.hit);
}

#[test]
fn max_range_clears_up_to_the_range_and_adds_no_hit() {
    let mut map = OctoMap::new(RES, &SensorModel::default()).unwrap();
    let options = InsertOptions { max_range: Some(0.5), ..InsertOptions::default() };
    map.insert_point_cloud(&[centre(10, 0, 0)], centre(0, 0, 0), &options).unwrap();
    let counts = map.counts().unwrap();
    assert_eq!(counts.occupied, 0);
    assert_eq!(counts.free, 5, "cells 0..=4: the cut end cell is excluded");
}

#[test]
fn pruned_nodes_are_listed_as_their_finest_cells() {
    // Fill a 2×2×2 block aligned to an octree node with identical occupied cells.
    let mut map = OctoMap::new(RES, &SensorModel::default()).unwrap();
    let mut block = Vec::new();
    for i in 0..2 {
        for j in 0..2 {
            for k in 0..2 {
                block.push(centre(i, j, k));
            }
        }
    }
    let options = InsertOptions::default();
    // Origin inside the block: insertPointCloud marks the endpoints occupied and never frees
    // an occupied cell in the same scan.
    map.insert_point_cloud(&block, centre(0, 0, 0), &options).unwrap();
    map.prune().unwrap();
    let counts = map.counts().unwrap();
    assert_eq!(counts.occupied, 8);
    assert_eq!(counts.leaf_nodes, 1, "the eight equal cells were pruned into one node");
    let cells = map.cells().unwrap();
    let indices: Vec<[i32; 3]> = cells.iter().map(|c| c.index).collect();
    assert_eq!(indices.len(), 8);
    assert_eq!(indices.first(), Some(&[0, 0, 0]));
    assert_eq!(indices.last(), Some(&[1, 1, 1]));
}

#[test]
fn memory_grows_with_the_map() {
    let mut map = OctoMap::new(RES, &SensorModel::default()).unwrap();
    let empty = map.memory_usage();
    let far: Vec<Point3> = (0..50).map(|i| centre(100, i, 0)).collect();
    map.insert_point_cloud(&far, centre(0, 0, 0), &InsertOptions::default()).unwrap();
    assert!(map.memory_usage() > empty);
}

#[test]
fn bad_input_is_an_error() {
    assert!(matches!(
        OctoMap::new(0.0, &SensorModel::default()),
        Err(Error::InvalidResolution { .. })
    ));
    let bad_model = SensorModel { prob_hit: 1.0, ..SensorModel::default() };
    assert!(matches!(OctoMap::new(RES, &bad_model), Err(Error::InvalidSensorModel { .. })));
    let mut map = OctoMap::new(RES, &SensorModel::default()).unwrap();
    let nan = [Point3::new(1.0, f64::NAN, 0.0)];
    let err =
        map.insert_point_cloud(&nan, Point3::origin(), &InsertOptions::default()).unwrap_err();
    assert!(matches!(err, Error::NonFinite { .. }), "{err}");
    assert!(err.to_string().contains("point 0"));
    // 16-bit keys at 0.1 m stop at ±3276.8 m.
    let far = [Point3::new(1.0, 2.0, 0.0), Point3::new(4000.0, 0.0, 0.0)];
    let err =
        map.insert_point_cloud(&far, Point3::origin(), &InsertOptions::default()).unwrap_err();
    assert!(matches!(err, Error::OutOfExtent { .. }), "{err}");
    assert!(err.to_string().contains("point 1"));
    // ...unless the ray is cut by the range anyway.
    let options = InsertOptions { max_range: Some(10.0), ..InsertOptions::default() };
    map.insert_point_cloud(&far, Point3::origin(), &options).unwrap();
}

#[test]
fn write_bt_is_atomic_and_readable() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("map.bt");
    one_ray().write_bt(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    assert!(bytes.starts_with(b"# Octomap OcTree binary file"));
    let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(names.len(), 1, "no temporary file left behind");
    // A folder that does not exist: an error naming the path, and nothing written.
    let missing = dir.path().join("no/such/map.bt");
    let err = one_ray().write_bt(&missing).unwrap_err();
    assert!(err.to_string().contains("map.bt"), "{err}");
}
