//! Time the phases of integrating a point file's scans into one map, as `rmap insert
//! --octomap-arith` runs them: reading, a walk floor (every ray stepped with the same walker,
//! steps only counted, nothing stored; one thread), the ray walks with their block sets
//! (`compute_scan_update`: the walks on all threads, each thread's block sets and their
//! union), the store update (`apply_scan`), and the output (the map file, streamed to memory).
//!
//! `cargo run --release -p rmap-map --example scan_phases -- INPUT [RES] [STRUCTURE] [THREADS] [REPEATS]`
//! prints, summed over the scans, the minimum over the repeats of each, in seconds. Rays start
//! at each scan's origin. Every repeat builds a new map in the same process, so from the
//! second on the allocator is warm — unlike `rmap insert`, which runs once per process.

use std::time::Instant;

use rmap_geom::{Grid, Point3, RayArith, RayWalk};
use rmap_map::{
    InsertOptions, MapParams, OccupancyMap, Structure, compute_scan_update, thread_pool,
};

#[path = "common/walk_floor.rs"]
mod walk_floor;
use walk_floor::walk_floor;

/// A sink that drops what it is given (keeping one word, so the walk is not optimised away).
struct Discard(u64);

impl rmap_geom::BlockSink for Discard {
    #[inline]
    fn merge(&mut self, block: u64, bits: &rmap_geom::block::BlockMask) {
        self.0 ^= block ^ bits.words()[0];
    }
}

/// The lane walker's floor: every ray walked into blocks that are dropped.
fn lane_floor(grid: &Grid, origin: &Point3, points: &[Point3]) -> u64 {
    let f = |p: &Point3| Point3::new(p.x as f32 as f64, p.y as f32 as f64, p.z as f32 as f64);
    let o = f(origin);
    let walks = points
        .iter()
        .filter_map(|p| RayWalk::new(grid, &o, p, RayArith::OctoMapF32).ok().flatten());
    let mut sink = Discard(0);
    rmap_geom::walk_into_blocks(walks, &mut sink);
    sink.0
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path =
        args.first().ok_or("usage: scan_phases FILE [RES] [STRUCTURE] [THREADS] [REPEATS]")?;
    let res: f64 = args.get(1).map_or(Ok(0.1), |s| s.parse())?;
    let structure: Structure = args.get(2).map_or("hash", String::as_str).parse()?;
    let threads: usize = args.get(3).map_or(Ok(1), |s| s.parse())?;
    let repeats: usize = args.get(4).map_or(Ok(5), |s| s.parse())?;
    let mut read = f64::MAX;
    let mut scans = Vec::new();
    for _ in 0..repeats {
        let t = Instant::now();
        scans = rmap_io::read_all(path, &rmap_io::ReadOptions::default())?;
        read = read.min(t.elapsed().as_secs_f64());
    }
    let params = MapParams::new(structure, Grid::cubic(res)?);
    let opts = InsertOptions { arith: RayArith::OctoMapF32, ..InsertOptions::default() };
    let (hit, miss) = (params.model.hit(), params.model.miss());
    let pool = thread_pool(Some(threads))?;
    let [mut floor, mut lanes, mut walk, mut store, mut output] = [f64::MAX; 5];
    let (mut steps, mut bytes) = (0, 0);
    for _ in 0..repeats {
        let t = Instant::now();
        steps = scans.iter().map(|s| walk_floor(&params.grid, &s.info.origin, &s.points)).sum();
        floor = floor.min(t.elapsed().as_secs_f64());
        let t = Instant::now();
        let x: u64 = scans
            .iter()
            .map(|s| lane_floor(&params.grid, &s.info.origin, &s.points))
            .fold(0, |a, b| a ^ b);
        lanes = lanes.min(t.elapsed().as_secs_f64());
        std::hint::black_box(x);
        let mut map = OccupancyMap::new(params)?;
        let (mut w, mut u) = (0.0, 0.0);
        for scan in &scans {
            let t = Instant::now();
            let update = pool.install(|| {
                compute_scan_update(&params.grid, &scan.info.origin, &scan.points, &opts)
            })?;
            w += t.elapsed().as_secs_f64();
            let t = Instant::now();
            pool.install(|| map.store_mut().apply_scan(&update, &hit, &miss));
            u += t.elapsed().as_secs_f64();
        }
        walk = walk.min(w);
        store = store.min(u);
        let t = Instant::now();
        let mut file = Vec::new();
        pool.install(|| map.write_to(&mut file))?;
        output = output.min(t.elapsed().as_secs_f64());
        bytes = file.len();
    }
    let points: usize = scans.iter().map(|s| s.points.len()).sum();
    println!(
        "{structure} res {res} threads {threads}: scans {} points {points} steps {steps}\n\
         read {read:.4} s\nwalk floor (1 thread, one by one, steps only) {floor:.4} s ({:.1} ns/step)\n\
         lane walk floor (1 thread, blocks dropped) {lanes:.4} s ({:.1} ns/step)\n\
         walk + block sets {walk:.4} s\nstore update {store:.4} s\noutput ({bytes} bytes) {output:.4} s",
        scans.len(),
        floor * 1e9 / steps.max(1) as f64,
        lanes * 1e9 / steps.max(1) as f64,
    );
    Ok(())
}
