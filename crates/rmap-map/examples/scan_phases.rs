//! Time the phases of integrating one point file as one scan: the ray walk
//! (`compute_scan_update`) and the whole insertion (walk plus store update).
//!
//! `cargo run --release -p rmap-map --example scan_phases -- FILE [RES] [STRUCTURE] [THREADS] [REPEATS]`
//! prints the minimum over the repeats of each, in seconds. Rays start at the scan's origin.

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
    let scan = scans.first().ok_or("no scan")?;
    let params = MapParams::new(structure, Grid::cubic(res)?);
    let opts = InsertOptions::default();
    let pool = thread_pool(Some(threads))?;
    let origin = scan.info.origin;
    let (mut walk, mut total) = (f64::MAX, f64::MAX);
    for _ in 0..repeats {
        let t = Instant::now();
        let update =
            pool.install(|| compute_scan_update(&params.grid, &origin, &scan.points, &opts))?;
        walk = walk.min(t.elapsed().as_secs_f64());
        drop(update);
        let mut map = OccupancyMap::new(params)?;
        let t = Instant::now();
        pool.install(|| map.insert_scan(&origin, &scan.points, &opts))?;
        total = total.min(t.elapsed().as_secs_f64());
    }
    println!(
        "{structure} res {res} threads {threads}: points {} walk {walk:.4} s, insert {total:.4} s",
        scan.points.len()
    );
    Ok(())
}
