//! All structures against OctoMap itself (system liboctomap via rmap-octomap), cell for
//! cell, on real scans: same cells, same log-odds, with OctoMap's f32 ray arithmetic.

mod common;

use std::collections::BTreeMap;

use rmap_geom::{Grid, Point3, RayArith};
use rmap_map::{InsertOptions, MapParams, OccupancyMap, Structure};

fn octomap_cells(
    scans: &[(Point3, Vec<Point3>)],
    res: f64,
    max_range: Option<f64>,
) -> BTreeMap<[i32; 3], f32> {
    octomap_cells_with(scans, res, max_range, false)
}

fn octomap_cells_with(
    scans: &[(Point3, Vec<Point3>)],
    res: f64,
    max_range: Option<f64>,
    discretize: bool,
) -> BTreeMap<[i32; 3], f32> {
    let mut o = rmap_octomap::OctoMap::new(res, &rmap_octomap::SensorModel::default()).unwrap();
    let opts = rmap_octomap::InsertOptions { max_range, discretize, ..Default::default() };
    for (origin, pts) in scans {
        o.insert_point_cloud(pts, *origin, &opts).unwrap();
    }
    o.cells().unwrap().into_iter().map(|c| (c.index, c.log_odds)).collect()
}

fn rmap_cells(
    s: Structure,
    scans: &[(Point3, Vec<Point3>)],
    res: f64,
    max_range: Option<f64>,
) -> BTreeMap<[i32; 3], f32> {
    rmap_cells_with(s, scans, res, max_range, false)
}

fn rmap_cells_with(
    s: Structure,
    scans: &[(Point3, Vec<Point3>)],
    res: f64,
    max_range: Option<f64>,
    discretize: bool,
) -> BTreeMap<[i32; 3], f32> {
    let mut m = OccupancyMap::new(MapParams::new(s, Grid::cubic(res).unwrap())).unwrap();
    let opts =
        InsertOptions { max_range, arith: RayArith::OctoMapF32, discretize, ..Default::default() };
    for (origin, pts) in scans {
        m.insert_scan(origin, pts, &opts).unwrap();
    }
    m.cells_sorted().into_iter().map(|(k, v)| (k.to_array(), v)).collect()
}

fn assert_same(name: &str, want: &BTreeMap<[i32; 3], f32>, got: &BTreeMap<[i32; 3], f32>) {
    let missing = want.keys().filter(|k| !got.contains_key(*k)).count();
    let extra = got.keys().filter(|k| !want.contains_key(*k)).count();
    let differ = want.iter().filter(|(k, v)| got.get(*k).is_some_and(|g| g != *v)).count();
    assert!(
        missing == 0 && extra == 0 && differ == 0,
        "{name}: {} OctoMap cells, {} rmap; {missing} missing, {extra} extra, {differ} differ",
        want.len(),
        got.len()
    );
}

fn load(rel: &str) -> Option<Vec<(Point3, Vec<Point3>)>> {
    let path = common::data(rel)?;
    let scans = rmap_io::read_all(&path, &rmap_io::ReadOptions::default()).unwrap();
    Some(scans.into_iter().map(|s| (s.info.origin, s.points)).collect())
}

#[test]
fn octomap_scan_dat_all_structures_agree_with_octomap() {
    let Some(scans) = load("octomap/scan.dat") else { return };
    let want = octomap_cells(&scans, 0.2, None);
    assert!(want.len() > 10_000);
    for s in Structure::ALL {
        assert_same(s.name(), &want, &rmap_cells(s, &scans, 0.2, None));
    }
}

#[test]
fn kitti_frame_octree_and_hash_agree_with_octomap_at_10_cm() {
    let Some(scans) = load("lidar/kitti_velodyne_000000.bin") else { return };
    let want = octomap_cells(&scans, 0.1, None);
    for s in [Structure::Octree, Structure::Hash] {
        assert_same(s.name(), &want, &rmap_cells(s, &scans, 0.1, None));
    }
}

#[test]
fn uos_scans_with_poses_and_max_range_agree_with_octomap() {
    let Some(dir) = common::data("uos_3dtk") else { return };
    let scans = rmap_io::read_all(&dir, &rmap_io::ReadOptions::default()).unwrap();
    assert_eq!(scans.len(), 3);
    let scans: Vec<_> = scans.into_iter().map(|s| (s.info.origin, s.points)).collect();
    let want = octomap_cells(&scans, 0.2, Some(15.0));
    for s in [Structure::Octree, Structure::Hash] {
        assert_same(s.name(), &want, &rmap_cells(s, &scans, 0.2, Some(15.0)));
    }
}

/// `--discretize` against OctoMap's `insertPointCloud(..., discretize = true)`: a KITTI frame,
/// the posed 3DTK scans with a range limit, and a Kinect frame, each cell for cell. Each also
/// differs from the plain insertion, so the flag cannot be a no-op.
#[test]
fn discretized_insertion_agrees_with_octomaps() {
    let cases = [
        ("lidar/kitti_velodyne_000000.bin", 0.1, None),
        ("uos_3dtk", 0.2, Some(15.0)),
        ("rgbd/pcl_pairwise_capture0001.pcd", 0.02, None),
    ];
    for (rel, res, max_range) in cases {
        let Some(scans) = load(rel) else { return };
        let want = octomap_cells_with(&scans, res, max_range, true);
        assert!(want.len() > 10_000, "{rel}: {} cells", want.len());
        for s in [Structure::Octree, Structure::Hash] {
            let got = rmap_cells_with(s, &scans, res, max_range, true);
            assert_same(&format!("{rel} {}", s.name()), &want, &got);
        }
        let plain = octomap_cells(&scans, res, max_range);
        assert_ne!(plain, want, "{rel}: discretizing changed nothing");
    }
}

/// Our octree's pruning against OctoMap's: the same leaves (pruned nodes counted once), on
/// one thread and on three (the parallel store update builds the same tree).
#[test]
fn octree_prunes_like_octomap() {
    use rmap_map::{OccupancyStore, Octree, SensorModel, compute_scan_update, thread_pool};
    let Some(scans) = load("octomap/scan.dat") else { return };
    let res = 0.2;
    let mut o = rmap_octomap::OctoMap::new(res, &rmap_octomap::SensorModel::default()).unwrap();
    for (origin, pts) in &scans {
        o.insert_point_cloud(pts, *origin, &Default::default()).unwrap();
    }
    let want = o.counts().unwrap();
    let grid = Grid::cubic(res).unwrap();
    let opts = InsertOptions { arith: RayArith::OctoMapF32, ..Default::default() };
    let model = SensorModel::default();
    let build = |threads| {
        thread_pool(Some(threads)).unwrap().install(|| {
            let mut t = Octree::new();
            for (origin, pts) in &scans {
                let u = compute_scan_update(&grid, origin, pts, &opts).unwrap();
                t.apply_scan(&u, &model.hit(), &model.miss());
            }
            t
        })
    };
    let one = build(1);
    assert!(want.leaf_nodes > 10_000 && (want.leaf_nodes as usize) < one.len(), "{want:?}");
    assert_eq!(one.leaf_count() as u64, want.leaf_nodes);
    let three = build(3);
    assert_eq!(three.leaf_count(), one.leaf_count());
    assert_eq!(three.node_count(), one.node_count());
    let cells = |t: &Octree| {
        let mut v = Vec::new();
        t.for_each_cell(&mut |k, l| v.push((k, l.to_bits())));
        v
    };
    assert_eq!(cells(&three), cells(&one));
}

/// The KITTI frame at 0.1 m: rmap's `.bt` and `.ot` bytes are OctoMap's `writeBinary` and
/// `write` of its own map of the frame.
#[test]
fn kitti_frame_octomap_files_are_octomaps_bytes() {
    let Some(scans) = load("lidar/kitti_velodyne_000000.bin") else { return };
    let dir = tempfile::tempdir().unwrap();
    let mut o = rmap_octomap::OctoMap::new(0.1, &rmap_octomap::SensorModel::default()).unwrap();
    for (origin, pts) in &scans {
        o.insert_point_cloud(pts, *origin, &Default::default()).unwrap();
    }
    let (ot, bt) = (dir.path().join("peer.ot"), dir.path().join("peer.bt"));
    o.write_ot(&ot).unwrap();
    o.write_bt_max_likelihood(&bt).unwrap();
    for s in [Structure::Octree, Structure::Hash] {
        let mut m = OccupancyMap::new(MapParams::new(s, Grid::cubic(0.1).unwrap())).unwrap();
        let opts = InsertOptions { arith: RayArith::OctoMapF32, ..Default::default() };
        for (origin, pts) in &scans {
            m.insert_scan(origin, pts, &opts).unwrap();
        }
        for (format, peer) in
            [(rmap_io::OctomapFormat::Full, &ot), (rmap_io::OctomapFormat::Binary, &bt)]
        {
            let ours = m.to_octomap_bytes(format, None).unwrap();
            let theirs = std::fs::read(peer).unwrap();
            assert!(ours.len() > 100_000);
            assert!(ours == theirs, "{s} {format:?}: {} vs {} bytes", ours.len(), theirs.len());
        }
    }
}
