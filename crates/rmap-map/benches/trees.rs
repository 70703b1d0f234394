//! The k-d tree and R-tree backends on a real KITTI frame at 0.1 m: integrating the scan's
//! cell updates into an empty store, then looking every cell up. A plain `HashMap` store
//! doing the same updates runs in the same process as the baseline to quote ratios against.
//! Memory: each store's `memory_bytes()` beside the live heap bytes it holds, counted by a
//! counting global allocator (printed once per structure).
//!
//! `cargo bench -p rmap-map --bench trees` (env `RMAP_DATA` = the real-data folder).

use std::collections::HashMap;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use rmap_geom::{CellKey, Grid, Point3};
use rmap_map::{
    CountingAlloc, InsertOptions, KdTreeStore, OccupancyStore, RTreeAnchor, RTreeStore, ScanUpdate,
    SensorModel, Update, compute_scan_update,
};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

fn live() -> isize {
    CountingAlloc::live() as isize
}

fn kitti_scan(grid: &Grid) -> Option<(usize, ScanUpdate)> {
    let path = rmap_testdata::data_path().join("lidar/kitti_velodyne_000000.bin");
    let Ok(bytes) = std::fs::read(&path) else {
        eprintln!("note: {} missing (set RMAP_DATA); skipping", path.display());
        return None;
    };
    let points: Vec<Point3> = bytes
        .chunks_exact(16)
        .map(|r| {
            let f = |i: usize| f64::from(f32::from_le_bytes([r[i], r[i + 1], r[i + 2], r[i + 3]]));
            Point3::new(f(0), f(4), f(8))
        })
        .collect();
    let scan = compute_scan_update(grid, &Point3::origin(), &points, &InsertOptions::default())
        .expect("KITTI frame inside the grid");
    Some((points.len(), scan))
}

/// The baseline: one std `HashMap` entry per cell.
fn hashmap_apply(scan: &ScanUpdate, hit: &Update, miss: &Update) -> HashMap<CellKey, f32> {
    let mut map = HashMap::new();
    scan.for_each(|k, occupied| {
        let u = if occupied { hit } else { miss };
        let old = map.get(&k).copied();
        map.insert(k, u.apply(old));
    });
    map
}

fn report_memory(name: &str, build: impl FnOnce() -> Box<dyn OccupancyStore>) {
    let before = live();
    let store = build();
    let heap = live() - before;
    eprintln!(
        "memory {name}: {} cells, memory_bytes {} ({:.1} B/cell), live heap {} ({:.1} B/cell)",
        store.len(),
        store.memory_bytes(),
        store.memory_bytes() as f64 / store.len() as f64,
        heap,
        heap as f64 / store.len() as f64
    );
}

fn trees(c: &mut Criterion) {
    let grid = Grid::cubic(0.1).expect("valid grid");
    let Some((points, scan)) = kitti_scan(&grid) else { return };
    let model = SensorModel::default();
    let (hit, miss) = (model.hit(), model.miss());
    eprintln!(
        "KITTI frame 0 at 0.1 m: {points} points, {} free + {} occupied cells",
        scan.free_len(),
        scan.occupied_len()
    );

    report_memory("kdtree", || {
        let mut s = KdTreeStore::new();
        s.apply_scan(&scan, &hit, &miss);
        Box::new(s)
    });
    report_memory("rtree", || {
        let mut s = RTreeStore::new(grid, RTreeAnchor::Grid);
        s.apply_scan(&scan, &hit, &miss);
        Box::new(s)
    });
    let before = live();
    let baseline = hashmap_apply(&scan, &hit, &miss);
    eprintln!("memory std HashMap baseline: live heap {}", live() - before);

    let mut g = c.benchmark_group("apply_scan kitti 0.1m");
    g.sample_size(10);
    g.bench_function("std HashMap (baseline)", |b| b.iter(|| hashmap_apply(&scan, &hit, &miss)));
    g.bench_function("kdtree", |b| {
        b.iter_batched(
            KdTreeStore::new,
            |mut s| {
                s.apply_scan(&scan, &hit, &miss);
                s
            },
            BatchSize::PerIteration,
        )
    });
    g.bench_function("rtree", |b| {
        b.iter_batched(
            || RTreeStore::new(grid, RTreeAnchor::Grid),
            |mut s| {
                s.apply_scan(&scan, &hit, &miss);
                s
            },
            BatchSize::PerIteration,
        )
    });
    g.finish();

    // Access: every cell looked up once.
    let keys: Vec<CellKey> = baseline.keys().copied().collect();
    let mut kd = KdTreeStore::new();
    kd.apply_scan(&scan, &hit, &miss);
    let mut rt = RTreeStore::new(grid, RTreeAnchor::Grid);
    rt.apply_scan(&scan, &hit, &miss);
    let mut g = c.benchmark_group("get every cell kitti 0.1m");
    g.sample_size(10);
    g.bench_function("std HashMap (baseline)", |b| {
        b.iter(|| keys.iter().filter(|k| baseline.contains_key(k)).count())
    });
    g.bench_function("kdtree", |b| {
        b.iter(|| keys.iter().filter(|k| kd.get(**k).is_some()).count())
    });
    g.bench_function("rtree", |b| b.iter(|| keys.iter().filter(|k| rt.get(**k).is_some()).count()));
    g.finish();
}

criterion_group!(benches, trees);
criterion_main!(benches);
