//! Ray-insertion throughput and memory per structure, against OctoMap in the same run.
//!
//! `cargo bench -p rmap-map --bench insert` (env `RMAP_DATA` = the data folder; optional
//! `RMAP_BENCH_RES=0.1,0.05`, `RMAP_BENCH_STRUCTURES=octree,hash,...`; `RMAP_BENCH_TABLE_ONLY=1`
//! prints the one-shot tables and skips the criterion timings). Inserts the KITTI frame
//! `lidar/kitti_velodyne_000000.bin` (origin 0,0,0) into a fresh map per iteration. Before
//! the timings it prints one table per resolution: cells, `memory_bytes()`, the live heap
//! bytes a counting global allocator saw the map hold, and OctoMap's `memoryUsage()` and
//! resident-set growth.

use std::time::Instant;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rmap_geom::{Grid, Point3, RayArith};
use rmap_map::{
    BlockHash, CountingAlloc, InsertOptions, MapParams, OccupancyMap, OccupancyStore, PlainHash,
    Structure, compute_scan_update,
};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

fn rss_bytes() -> usize {
    std::fs::read_to_string("/proc/self/statm")
        .ok()
        .and_then(|s| s.split_whitespace().nth(1).and_then(|v| v.parse::<usize>().ok()))
        .map_or(0, |pages| pages * 4096)
}

fn kitti() -> Vec<Point3> {
    let path = rmap_testdata::bench_data("lidar/kitti_velodyne_000000.bin");
    let scans = rmap_io::read_all(&path, &rmap_io::ReadOptions::default())
        .unwrap_or_else(|e| panic!("{}: {e} (set RMAP_DATA)", path.display()));
    scans.into_iter().flat_map(|s| s.points).collect()
}

fn resolutions() -> Vec<f64> {
    std::env::var("RMAP_BENCH_RES")
        .ok()
        .map(|s| s.split(',').filter_map(|v| v.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![0.1, 0.05])
}

fn structures() -> Vec<Structure> {
    std::env::var("RMAP_BENCH_STRUCTURES")
        .ok()
        .map(|s| s.split(',').filter_map(Structure::from_name).collect())
        .unwrap_or_else(|| Structure::ALL.to_vec())
}

const OPTS: InsertOptions =
    InsertOptions { max_range: None, rays: true, arith: RayArith::OctoMapF32, discretize: false };

fn build(s: Structure, res: f64, pts: &[Point3]) -> OccupancyMap {
    let mut m = OccupancyMap::new(MapParams::new(s, Grid::cubic(res).unwrap())).unwrap();
    m.insert_scan(&Point3::origin(), pts, &OPTS).unwrap();
    m
}

fn pool(n: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap()
}

fn memory_table(pts: &[Point3], res: f64) {
    println!("\n== KITTI frame, {} points, res {res} m ==", pts.len());
    println!(
        "{:<14} {:>10} {:>10} {:>14} {:>14} {:>10}",
        "structure", "occupied", "free", "memory_bytes", "live_heap", "once_s"
    );
    for s in structures() {
        let before = CountingAlloc::live() as isize;
        let t = Instant::now();
        let m = build(s, res, pts);
        let secs = t.elapsed().as_secs_f64();
        let live = CountingAlloc::live() as isize - before;
        let c = m.counts();
        println!(
            "{:<14} {:>10} {:>10} {:>14} {:>14} {:>10.3}",
            s.name(),
            c.occupied,
            c.free,
            m.memory_bytes(),
            live,
            secs
        );
    }
    // The plain (unblocked) hash table, for the layout decision.
    let grid = Grid::cubic(res).unwrap();
    let up = compute_scan_update(&grid, &Point3::origin(), pts, &OPTS).unwrap();
    let model = rmap_map::SensorModel::default();
    for (name, mut store) in [
        ("hash-plain", Box::new(PlainHash::new()) as Box<dyn OccupancyStore>),
        ("hash-blocked", Box::new(BlockHash::new()) as Box<dyn OccupancyStore>),
    ] {
        let before = CountingAlloc::live() as isize;
        let t = Instant::now();
        store.apply_scan(&up, &model.hit(), &model.miss());
        let secs = t.elapsed().as_secs_f64();
        let live = CountingAlloc::live() as isize - before;
        println!(
            "{:<14} {:>10} {:>10} {:>14} {:>14} {:>10.3} (apply only)",
            name,
            "",
            store.len(),
            store.memory_bytes(),
            live,
            secs
        );
    }
    let rss0 = rss_bytes();
    let t = Instant::now();
    let mut o = rmap_octomap::OctoMap::new(res, &rmap_octomap::SensorModel::default()).unwrap();
    o.insert_point_cloud(pts, Point3::origin(), &Default::default()).unwrap();
    let secs = t.elapsed().as_secs_f64();
    let rss = rss_bytes().saturating_sub(rss0);
    let c = o.counts().unwrap();
    println!(
        "{:<14} {:>10} {:>10} {:>14} {:>14} {:>10.3} (memoryUsage; RSS growth {rss})",
        "octomap",
        c.occupied,
        c.free,
        o.memory_usage(),
        "-",
        secs
    );
}

fn bench(c: &mut Criterion) {
    let pts = kitti();
    for res in resolutions() {
        memory_table(&pts, res);
        if std::env::var_os("RMAP_BENCH_TABLE_ONLY").is_some() {
            continue;
        }
        let mut g = c.benchmark_group(format!("kitti_insert_{res}m"));
        g.sample_size(10);
        g.throughput(Throughput::Elements(pts.len() as u64));
        g.bench_function("octomap", |b| {
            b.iter(|| {
                let mut o =
                    rmap_octomap::OctoMap::new(res, &rmap_octomap::SensorModel::default()).unwrap();
                o.insert_point_cloud(&pts, Point3::origin(), &Default::default()).unwrap();
                o
            })
        });
        for s in structures() {
            for threads in [1, 2] {
                let p = pool(threads);
                g.bench_with_input(
                    BenchmarkId::new(s.name(), format!("{threads}t")),
                    &threads,
                    |b, _| b.iter(|| p.install(|| build(s, res, &pts))),
                );
            }
        }
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
