//! Runs OctoMap on one KITTI Velodyne frame (sensor at the origin) and prints what rmap
//! compares against: finest-level occupied/free counts, OctoMap's memory estimate, time.
//! With `--cells FILE` it also writes every finest-level cell as CSV
//! (`ix,iy,iz,log_odds`, sorted by index) for a cell-for-cell diff against rmap's dump.
//!
//! `cargo run --release -p rmap-octomap --example octomap_kitti -- FRAME.bin [RES] [--cells FILE]`

use std::io::Write;
use std::time::Instant;

use rmap_geom::Point3;
use rmap_octomap::{InsertOptions, OctoMap, SensorModel};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(path) = args.first() else {
        return Err("usage: octomap_kitti FRAME.bin [RES] [--cells FILE]".into());
    };
    let res: f64 = match args.get(1).filter(|a| !a.starts_with("--")) {
        Some(r) => r.parse()?,
        None => 0.1,
    };
    let cells_out = args.iter().position(|a| a == "--cells").and_then(|i| args.get(i + 1));

    let bytes = std::fs::read(path)?;
    if bytes.len() % 16 != 0 {
        return Err(format!(
            "{path}: {} bytes is not a whole number of 16-byte records",
            bytes.len()
        )
        .into());
    }
    let points: Vec<Point3> = bytes
        .chunks_exact(16)
        .map(|r| {
            let f = |i: usize| f64::from(f32::from_le_bytes([r[i], r[i + 1], r[i + 2], r[i + 3]]));
            Point3::new(f(0), f(4), f(8))
        })
        .collect();

    let mut map = OctoMap::new(res, &SensorModel::default())?;
    let start = Instant::now();
    map.insert_point_cloud(&points, Point3::origin(), &InsertOptions::default())?;
    let seconds = start.elapsed().as_secs_f64();
    let counts = map.counts()?;
    println!(
        "points {} res {res} occupied {} free {} leaf_nodes {} nodes {} memory_usage {} insert_s {seconds:.3} points_per_s {:.0}",
        points.len(),
        counts.occupied,
        counts.free,
        counts.leaf_nodes,
        counts.nodes,
        map.memory_usage(),
        points.len() as f64 / seconds
    );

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
