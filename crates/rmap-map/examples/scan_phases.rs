//! Time the phases of integrating a point file's scans into one map: the ray walks
//! (`compute_scan_update`) and the whole insertion (walks plus store updates).
//!
//! `cargo run --release -p rmap-map --example scan_phases -- INPUT [RES] [STRUCTURE] [THREADS] [REPEATS]`
//! prints, summed over the scans, the minimum over the repeats of each, in seconds. Rays start
//! at each scan's origin. Every repeat builds a new map in the same process, so from the
//! second on the allocator is warm — unlike `rmap insert`, which runs once per process.

use std::time::Instant;

use rmap_geom::Grid;
use rmap_map::{
    InsertOptions, MapParams, OccupancyMap, Structure, compute_scan_update, thread_pool,
};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path =
        args.first().ok_or("usage: scan_phases FILE [RES] [STRUCTURE] [THREADS] [REPEATS]")?;
    let res: f64 = args.get(1).map_or(Ok(0.1), |s| s.parse())?;
    let structure: Structure = args.get(2).map_or("hash", String::as_str).parse()?;
    let threads: usize = args.get(3).map_or(Ok(1), |s| s.parse())?;
    let repeats: usize = args.get(4).map_or(Ok(5), |s| s.parse())?;
    let scans = rmap_io::read_all(path, &rmap_io::ReadOptions::default())?;
    let params = MapParams::new(structure, Grid::cubic(res)?);
    let opts = InsertOptions::default();
    let pool = thread_pool(Some(threads))?;
    let (mut walk, mut total) = (f64::MAX, f64::MAX);
    for _ in 0..repeats {
        let mut w = 0.0;
        for scan in &scans {
            let t = Instant::now();
            let update = pool.install(|| {
                compute_scan_update(&params.grid, &scan.info.origin, &scan.points, &opts)
            })?;
            w += t.elapsed().as_secs_f64();
            drop(update);
        }
        walk = walk.min(w);
        let mut map = OccupancyMap::new(params)?;
        let t = Instant::now();
        for scan in &scans {
            pool.install(|| map.insert_scan(&scan.info.origin, &scan.points, &opts))?;
        }
        total = total.min(t.elapsed().as_secs_f64());
    }
    let points: usize = scans.iter().map(|s| s.points.len()).sum();
    println!(
        "{structure} res {res} threads {threads}: scans {} points {points} walk {walk:.4} s, insert {total:.4} s",
        scans.len()
    );
    Ok(())
}
