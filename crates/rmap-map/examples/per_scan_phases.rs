//! Per scan, where an insertion's time goes as the map grows: the ray walks with their block
//! sets (`compute_scan_update`, which does not depend on the map) against the store update
//! (`apply_scan`, which does), and the cost of the `--metrics-per-scan` row (counts and bytes).
//!
//! `cargo run --release -p rmap-map --example per_scan_phases -- INPUT [RES] [STRUCTURE] [THREADS]`
//! prints one CSV row per scan:
//! `scan,blocks,new_cells,walk_s,store_s,row_s,walk_cpu_s,store_cpu_s,ray_cells` (wall and CPU
//! seconds; `ray_cells` the cells the scan's rays visit, counted by a separate walk that is
//! not timed), then the means of the first and last 10 scans, and the worst 10-scan mean of
//! the insertion's CPU time (walk and store) per ray cell over the first 10 scans': a scan
//! that does more work costs more, and this ratio is what is left when the work is divided
//! out, the map's share of the growth. Rays start at each scan's origin, with OctoMap's ray
//! arithmetic (as `benches/per_scan.sh` runs `rmap insert --octomap-arith`).

use std::time::Instant;

#[path = "common/walk_floor.rs"]
mod walk_floor;

use rmap_geom::{Grid, RayArith};
use rmap_map::{
    InsertOptions, MapParams, OccupancyMap, Structure, compute_scan_update, thread_pool,
};

// As the `rmap` binary does: its allocator counts every allocation.
#[global_allocator]
static ALLOC: rmap_map::CountingAlloc = rmap_map::CountingAlloc;

/// CPU time of all the process's threads so far, in seconds (`/proc/self/task/*/schedstat`:
/// nanoseconds on a CPU), so that a shared machine's load counts less than in wall time.
fn cpu_seconds() -> f64 {
    let mut ns = 0u64;
    if let Ok(tasks) = std::fs::read_dir("/proc/self/task") {
        for t in tasks.flatten() {
            let stat = std::fs::read_to_string(t.path().join("schedstat")).unwrap_or_default();
            ns += stat.split_whitespace().next().and_then(|v| v.parse().ok()).unwrap_or(0);
        }
    }
    ns as f64 * 1e-9
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = args.first().ok_or("usage: per_scan_phases INPUT [RES] [STRUCTURE] [THREADS]")?;
    let res: f64 = args.get(1).map_or(Ok(0.1), |s| s.parse())?;
    let structure: Structure = args.get(2).map_or("hash", String::as_str).parse()?;
    let threads: Option<usize> = args.get(3).map(|s| s.parse()).transpose()?;
    let scans = rmap_io::read_all(path, &rmap_io::ReadOptions::default())?;
    let params = MapParams::new(structure, Grid::cubic(res)?);
    let opts = InsertOptions { arith: RayArith::OctoMapF32, ..InsertOptions::default() };
    let (hit, miss) = (params.model.hit(), params.model.miss());
    let pool = thread_pool(threads)?;
    let mut map = OccupancyMap::new(params)?;
    let mut rows: Vec<[f64; 8]> = Vec::new();
    println!("scan,blocks,new_cells,walk_s,store_s,row_s,walk_cpu_s,store_cpu_s,ray_cells");
    for (i, scan) in scans.iter().enumerate() {
        let before = map.store().len();
        let c = cpu_seconds();
        let t = Instant::now();
        let update = pool.install(|| {
            compute_scan_update(&params.grid, &scan.info.origin, &scan.points, &opts)
        })?;
        let walk = t.elapsed().as_secs_f64();
        let walk_cpu = cpu_seconds() - c;
        let c = cpu_seconds();
        let t = Instant::now();
        pool.install(|| map.store_mut().apply_scan(&update, &hit, &miss));
        let store = t.elapsed().as_secs_f64();
        let store_cpu = cpu_seconds() - c;
        let t = Instant::now();
        let counts = pool.install(|| map.counts());
        let bytes = map.memory_bytes();
        let row = t.elapsed().as_secs_f64();
        let new = counts.total() - before;
        std::hint::black_box(bytes);
        let blocks = update.blocks().len();
        let cells = walk_floor::walk_floor(&params.grid, &scan.info.origin, &scan.points);
        println!(
            "{i},{blocks},{new},{walk:.6},{store:.6},{row:.6},{walk_cpu:.6},{store_cpu:.6},{cells}"
        );
        rows.push([blocks as f64, new as f64, walk, store, row, walk_cpu, store_cpu, cells as f64]);
    }
    let mean = |r: &[[f64; 8]], c: usize| r.iter().map(|x| x[c]).sum::<f64>() / r.len() as f64;
    let w = rows.len().min(10);
    for (name, r) in [("first", &rows[..w]), ("last", &rows[rows.len() - w..])] {
        eprintln!(
            "{name} {w}: blocks {:.0} new {:.0} walk {:.4} s store {:.4} s row {:.4} s; CPU: walk {:.4} s store {:.4} s, store per 1000 blocks {:.4} s",
            mean(r, 0),
            mean(r, 1),
            mean(r, 2),
            mean(r, 3),
            mean(r, 4),
            mean(r, 5),
            mean(r, 6),
            mean(r, 6) / mean(r, 0) * 1e3,
        );
    }
    // CPU seconds of the insertion per ray cell, 10 scans at a time.
    let per_cell = |r: &[[f64; 8]]| (mean(r, 5) + mean(r, 6)) / mean(r, 7);
    let first = per_cell(&rows[..w]);
    let (worst_at, worst) = (0..=rows.len() - w)
        .map(|s| (s, per_cell(&rows[s..s + w])))
        .fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a });
    let cpu = |r: &[[f64; 8]]| mean(r, 5) + mean(r, 6);
    let worst_cpu = (0..=rows.len() - w).map(|s| cpu(&rows[s..s + w])).fold(0.0, f64::max);
    eprintln!(
        "insertion CPU per ray cell: first {w} {:.3} ns; worst {w}-scan mean (scans {worst_at}..{}) {:.3} ns = {:.2}x the first; insertion CPU alone: worst {w}-scan mean {:.2}x the first",
        first * 1e9,
        worst_at + w,
        worst * 1e9,
        worst / first,
        worst_cpu / cpu(&rows[..w]),
    );
    Ok(())
}
