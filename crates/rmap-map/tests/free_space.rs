//! RMAP's dynamic free space (`FreeSpace::Dynamic`, thesis §3.1) against OctoMap's full
//! model, on every structure: a ray lowers only cells points fell into before.

mod common;

use std::collections::{BTreeMap, BTreeSet};

use rmap_geom::{Grid, Point3};
use rmap_map::{
    CellState, FreeSpace, InsertOptions, MapParams, OccupancyMap, SensorModel, Structure,
};

fn map(s: Structure, res: f64, free_space: FreeSpace) -> OccupancyMap {
    map_with(s, res, free_space, SensorModel::default())
}

fn map_with(s: Structure, res: f64, free_space: FreeSpace, model: SensorModel) -> OccupancyMap {
    let params = MapParams { free_space, model, ..MapParams::new(s, Grid::cubic(res).unwrap()) };
    OccupancyMap::new(params).unwrap()
}

fn cells(m: &OccupancyMap) -> BTreeMap<[i32; 3], f32> {
    m.cells_sorted().into_iter().map(|(k, v)| (k.to_array(), v)).collect()
}

fn load(rel: &str) -> Option<Vec<(Point3, Vec<Point3>)>> {
    let path = common::data(rel)?;
    let scans = rmap_io::read_all(&path, &rmap_io::ReadOptions::default()).unwrap();
    Some(scans.into_iter().map(|s| (s.info.origin, s.points)).collect())
}

/// After one scan a dynamic map holds exactly the full map's occupied cells, with the same
/// log-odds, and no others.
#[test]
fn one_scan_gives_exactly_the_occupied_cells_of_the_full_map() {
    let Some(scans) = load("lidar/kitti_velodyne_000000.bin") else { return };
    let (origin, points) = &scans[0];
    let opts = InsertOptions::default();
    for s in Structure::ALL {
        let mut full = map(s, 0.2, FreeSpace::Full);
        full.insert_scan(origin, points, &opts).unwrap();
        let mut dynamic = map(s, 0.2, FreeSpace::Dynamic);
        dynamic.insert_scan(origin, points, &opts).unwrap();
        let threshold = full.params().model.threshold_log();
        let occupied: BTreeMap<_, _> =
            cells(&full).into_iter().filter(|(_, l)| *l >= threshold).collect();
        let got = cells(&dynamic);
        assert!(occupied.len() > 10_000, "{s}: {} occupied", occupied.len());
        assert!(cells(&full).len() > 10 * occupied.len(), "{s}: the full map has free cells");
        assert_eq!(got, occupied, "{s}");
    }
}

/// A wall that was seen, then looked through three times (it moved away): its cells become
/// free; the cells in front of it, which nothing ever hit, stay unknown; cells beyond it, hit
/// by the later scans, are occupied. The full model, by contrast, knows the space in front.
#[test]
fn a_wall_seen_through_later_becomes_free_and_the_space_in_front_stays_unknown() {
    let res = 0.1;
    let origin = Point3::new(0.05, 0.05, 0.05);
    let at = |x: f64| -> Vec<Point3> {
        let mut v = Vec::new();
        for i in -10..10 {
            for j in -10..10 {
                v.push(Point3::new(x, i as f64 * 0.1 + 0.05, j as f64 * 0.1 + 0.05));
            }
        }
        v
    };
    let (wall, beyond) = (at(5.05), at(10.05));
    // The rays to the far points cross the wall's cells (the same y, z; the walk from the
    // origin spreads over more cells than the wall, but passes through its centre column).
    for s in Structure::ALL {
        let mut m = map(s, res, FreeSpace::Dynamic);
        let opts = InsertOptions::default();
        m.insert_scan(&origin, &wall, &opts).unwrap();
        let on_wall = Point3::new(5.05, 0.05, 0.05);
        assert_eq!(m.state_at(&on_wall).unwrap().0, CellState::Occupied, "{s}");
        for _ in 0..3 {
            m.insert_scan(&origin, &beyond, &opts).unwrap();
        }
        // One hit (+0.85) and three misses (3 × −0.41): free.
        let (state, l) = m.state_at(&on_wall).unwrap();
        assert_eq!(state, CellState::Free, "{s}: {l:?}");
        assert!((l.unwrap() - (0.8473 - 3.0 * 0.4055)).abs() < 1e-3, "{s}: {l:?}");
        // In front of the wall: crossed by every ray, hit by none.
        let in_front = Point3::new(2.55, 0.05, 0.05);
        assert_eq!(m.state_at(&in_front).unwrap(), (CellState::Unknown, None), "{s}");
        assert_eq!(m.state_at(&Point3::new(10.05, 0.05, 0.05)).unwrap().0, CellState::Occupied);
        // Every cell the map holds is one a point fell into.
        let hit: BTreeSet<[i32; 3]> = wall
            .iter()
            .chain(&beyond)
            .map(|p| m.params().grid.key(p).unwrap().to_array())
            .collect();
        assert!(cells(&m).keys().all(|k| hit.contains(k)), "{s}");
        assert_eq!(cells(&m).len(), hit.len(), "{s}");

        let mut full = map(s, res, FreeSpace::Full);
        full.insert_scan(&origin, &wall, &opts).unwrap();
        assert_eq!(full.state_at(&in_front).unwrap().0, CellState::Free, "{s}");
    }
}

/// The 3DTK scans, posed: the dynamic map holds only cells some scan's points fell into;
/// some of them are free by the end (a later scan saw through where an earlier one hit); and
/// every cell's log-odds is at least the full map's (its misses are a subset of the full
/// model's). With OctoMap's p_miss 0.4 a cell hit once needs three misses to turn free, more
/// than three scans can give it after its hit, so this case uses p_miss 0.25 (one miss
/// outweighs one hit).
#[test]
fn real_scans_clear_cells_that_later_scans_see_through() {
    let Some(scans) = load("uos_3dtk") else { return };
    assert_eq!(scans.len(), 3);
    let res = 0.2;
    let opts = InsertOptions { max_range: Some(20.0), ..InsertOptions::default() };
    let grid = Grid::cubic(res).unwrap();
    let mut hit = BTreeSet::new();
    for (o, pts) in &scans {
        for p in pts {
            if (p - o).norm() <= 20.0 {
                hit.insert(grid.key(p).unwrap().to_array());
            }
        }
    }
    for s in [Structure::Octree, Structure::Hash, Structure::KdTree, Structure::RTree] {
        let model = SensorModel { p_miss: 0.25, ..SensorModel::default() };
        let mut dynamic = map_with(s, res, FreeSpace::Dynamic, model);
        let mut full = map_with(s, res, FreeSpace::Full, model);
        for (o, pts) in &scans {
            dynamic.insert_scan(o, pts, &opts).unwrap();
            full.insert_scan(o, pts, &opts).unwrap();
        }
        let d = cells(&dynamic);
        assert_eq!(d.len(), hit.len(), "{s}: a cell no point fell into");
        assert!(d.keys().all(|k| hit.contains(k)), "{s}");
        let threshold = dynamic.params().model.threshold_log();
        let cleared = d.values().filter(|&&l| l < threshold).count();
        assert!(cleared > 100, "{s}: only {cleared} cells seen through");
        let f = cells(&full);
        // A cell's misses in the dynamic map are a subset of its misses in the full one.
        assert!(d.iter().all(|(k, l)| f.get(k).is_some_and(|g| g <= l)), "{s}");
    }
}
