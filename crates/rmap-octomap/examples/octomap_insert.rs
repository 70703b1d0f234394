//! Runs OctoMap on any point cloud rmap reads (a KITTI frame, a 3DTK scan folder with its
//! poses, PLY, PCD, ...): every scan is inserted with its own sensor origin, as `rmap insert`
//! does. Prints what rmap compares against: finest-level occupied/free counts, leaf and node
//! counts, OctoMap's memory estimate and the insertion time. With `--cells FILE` it also
//! writes every finest-level cell as CSV (`ix,iy,iz,log_odds`, sorted by index) for a
//! cell-for-cell diff against rmap's dump.
//!
//! `--discretize` inserts as `insertPointCloud(..., discretize = true)` (graph2tree
//! `-discretize`). `--metrics-per-scan FILE` writes one CSV row per scan in the columns of
//! `rmap insert --metrics-per-scan` (`bytes` is OctoMap's `memoryUsage()`), for
//! `benches/per_scan.sh`.
//!
//! `cargo run --release -p rmap-octomap --example octomap_insert -- INPUT [RES] [--cells FILE] [--discretize] [--metrics-per-scan FILE]`

use std::io::Write;
use std::time::Instant;

use rmap_octomap::{InsertOptions, OctoMap, SensorModel};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(path) = args.first() else {
        return Err("usage: octomap_insert INPUT [RES] [--cells FILE] [--discretize]".into());
    };
    let res: f64 = match args.get(1).filter(|a| !a.starts_with("--")) {
        Some(r) => r.parse()?,
        None => 0.1,
    };
    let cells_out = args.iter().position(|a| a == "--cells").and_then(|i| args.get(i + 1));
    let per_scan_out =
        args.iter().position(|a| a == "--metrics-per-scan").and_then(|i| args.get(i + 1));
    let options = InsertOptions {
        discretize: args.iter().any(|a| a == "--discretize"),
        ..Default::default()
    };
    let scans = rmap_io::read_all(path, &rmap_io::ReadOptions::default())?;
    let points: usize = scans.iter().map(|s| s.points.len()).sum();

    let mut map = OctoMap::new(res, &SensorModel::default())?;
    let mut per_scan = String::from("scan,points,seconds,cells,occupied,free,bytes,cpu_seconds\n");
    let mut seconds = 0.0;
    for (i, scan) in scans.iter().enumerate() {
        let (start, cpu0) = (Instant::now(), thread_cpu_seconds());
        map.insert_point_cloud(&scan.points, scan.info.origin, &options)?;
        let s = start.elapsed().as_secs_f64();
        // Empty where the clock cannot be read, as rmap writes it: not a zero.
        let cpu = cpu0.zip(thread_cpu_seconds()).map(|(a, b)| format!("{:.6}", b - a));
        let cpu = cpu.unwrap_or_default();
        seconds += s;
        if per_scan_out.is_some() {
            // Counted outside the timed insertion, as rmap does.
            let c = map.counts()?;
            per_scan.push_str(&format!(
                "{i},{},{s:.6},{},{},{},{},{cpu}\n",
                scan.points.len(),
                c.occupied + c.free,
                c.occupied,
                c.free,
                map.memory_usage()
            ));
        }
    }
    let counts = map.counts()?;
    println!(
        "scans {} points {points} res {res} occupied {} free {} leaf_nodes {} nodes {} memory_usage {} insert_s {seconds:.3} points_per_s {:.0}",
        scans.len(),
        counts.occupied,
        counts.free,
        counts.leaf_nodes,
        counts.nodes,
        map.memory_usage(),
        points as f64 / seconds
    );

    if let Some(out) = per_scan_out {
        let tmp = format!("{out}.tmp");
        std::fs::write(&tmp, &per_scan)?;
        std::fs::rename(&tmp, out)?;
    }
    if let Some(out) = cells_out {
        let tmp = format!("{out}.tmp");
        let mut w = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
        writeln!(w, "ix,iy,iz,log_odds")?;
        for c in map.cells()? {
            writeln!(w, "{},{},{},{}", c.index[0], c.index[1], c.index[2], c.log_odds)?;
        }
        w.into_inner().map_err(|e| e.into_error())?.sync_all()?;
        std::fs::rename(&tmp, out)?;
    }
    Ok(())
}

/// CPU seconds this thread has run (`/proc/thread-self/schedstat`, nanoseconds; `None` where
/// it cannot be read): OctoMap inserts on this one thread, so this is the insertion's CPU time.
fn thread_cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns = stat.split_whitespace().next()?.parse::<u64>().ok()?;
    Some(ns as f64 * 1e-9)
}
