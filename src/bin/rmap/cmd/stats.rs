//! `rmap stats`: what is in a point-cloud input — format, counts, bounds, density, poses.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use rmap_geom::{Aabb3, Point3, Vector3};
use rmap_io::{Chunk, ReadOptions, Reader};
use serde::Serialize;

use super::common::{InputArgs, PoseArgs, print_warnings, warn_skipped};
use super::progress::{self, QuietArg};

/// Arguments of `rmap stats`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Point-cloud files or scan folders (`-` reads stdin).
    #[arg(required = true, value_name = "PATH")]
    pub paths: Vec<PathBuf>,
    #[command(flatten)]
    pub input: InputArgs,
    #[command(flatten)]
    pub poses: PoseArgs,
    /// Output: a table for people, one JSON object per input per line, or CSV rows.
    #[arg(long, value_enum, default_value_t = OutFormat::Table)]
    pub format: OutFormat,
    #[command(flatten)]
    pub quiet: QuietArg,
}

/// The output formats of `rmap stats`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OutFormat {
    /// Aligned `key value` lines, a blank line between inputs.
    Table,
    /// One JSON object per input, one per line.
    Json,
    /// One CSV row per input, after a header row.
    Csv,
}

/// The statistics of one input.
#[derive(Debug, Serialize)]
struct Stats {
    path: String,
    format: String,
    points: u64,
    skipped: u64,
    scans: usize,
    bbox_min: Option<[f64; 3]>,
    bbox_max: Option<[f64; 3]>,
    extent: Option<[f64; 3]>,
    /// Points per cubic unit of the bounding box (`None` for a flat or empty box).
    density: Option<f64>,
    /// `m`, or `file` when the coordinates are in the file's own unit (LAS read with
    /// `--keep-units`: see the `units` detail).
    units: &'static str,
    centroid: Option<[f64; 3]>,
    details: serde_json::Map<String, serde_json::Value>,
    scan_poses: Vec<ScanPose>,
}

#[derive(Debug, Serialize)]
struct ScanPose {
    index: usize,
    name: String,
    origin: [f64; 3],
    /// Whether the input says where the sensor stood (else `origin` is a placeholder 0,0,0).
    origin_known: bool,
    /// Rotation as a unit quaternion `w, x, y, z` (identity when the format has no pose).
    quaternion: [f64; 4],
    /// The same rotation as roll, pitch, yaw in degrees (R = Rz(yaw)·Ry(pitch)·Rx(roll)).
    rpy_deg: [f64; 3],
}

fn arr(p: &Point3) -> [f64; 3] {
    [p.x, p.y, p.z]
}

fn vec_arr(v: &Vector3) -> [f64; 3] {
    [v.x, v.y, v.z]
}

fn collect(path: &Path, opts: &ReadOptions, quiet: bool) -> anyhow::Result<Stats> {
    let mut reader = Reader::from_path(path, opts)?;
    let bar = progress::spinner("reading", quiet);
    let mut bbox = Aabb3::empty();
    let mut sum = Vector3::zeros();
    let mut chunk = Chunk::default();
    while reader.read_chunk(&mut chunk)? {
        for p in &chunk.points {
            bbox.extend(p);
            sum += p.coords;
        }
        progress::points_read(&bar, reader.points_read());
    }
    bar.finish_and_clear();
    let points = reader.points_read();
    warn_skipped(reader.name(), reader.skipped());
    print_warnings(reader.take_warnings());
    // stats describes what is there, even nothing: a warning, and the row still printed.
    if let Some(reason) = reader.no_points_reason() {
        print_warnings(vec![reason]);
    }
    let has = !bbox.is_empty();
    let volume = bbox.volume();
    let details: serde_json::Map<String, serde_json::Value> =
        reader.details().into_iter().map(|(k, v)| (k, serde_json::Value::String(v))).collect();
    // LAS says in `coordinates` whether it converted to metres; other formats are metres.
    let in_file_unit =
        details.get("coordinates").and_then(|v| v.as_str()).is_some_and(|c| c == "file unit");
    let units = if in_file_unit { "file" } else { "m" };
    let scan_poses = reader
        .scans()
        .iter()
        .map(|s| {
            let rot = s.pose.map(|p| p.rotation).unwrap_or_default();
            let (r, p, y) = rot.euler_angles();
            ScanPose {
                index: s.index,
                name: s.name.clone(),
                origin: arr(&s.origin),
                origin_known: s.origin_known,
                quaternion: [rot.w, rot.i, rot.j, rot.k],
                // `+ 0.0` turns -0 into 0, so identical poses print identically.
                rpy_deg: [r.to_degrees() + 0.0, p.to_degrees() + 0.0, y.to_degrees() + 0.0],
            }
        })
        .collect();
    Ok(Stats {
        path: reader.name().to_owned(),
        format: reader.format().to_string(),
        points,
        skipped: reader.skipped(),
        scans: reader.scans().len(),
        bbox_min: has.then(|| arr(&bbox.min)),
        bbox_max: has.then(|| arr(&bbox.max)),
        extent: has.then(|| vec_arr(&bbox.extent())),
        density: (volume > 0.0).then(|| points as f64 / volume),
        units,
        centroid: (points > 0).then(|| vec_arr(&(sum / points as f64))),
        details,
        scan_poses,
    })
}

/// Run `rmap stats`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    // Write errors name `<stdout>`; a closed pipe ends the run quietly (main.rs).
    let mut out = super::outputs::stdout();
    // Each CSV header is printed with its first row, so an input that fails to open leaves
    // no header without rows behind (the bytes of a run that works are the same).
    let mut csv_header = false;
    let mut map_csv_header = false;
    // `--poses` pairs with the point-cloud inputs' scans, not with OctoMap trees.
    let clouds: Vec<&PathBuf> =
        args.paths.iter().filter(|p| !rmap_io::OctomapFormat::is_octomap_file(p)).collect();
    let mut read_opts = args.poses.read_options(&clouds, args.input.read_options())?.into_iter();
    for (i, path) in args.paths.iter().enumerate() {
        if rmap_io::OctomapFormat::is_octomap_file(path) {
            let stats = collect_octomap(path)?;
            match args.format {
                OutFormat::Json => writeln!(out, "{}", serde_json::to_string(&stats)?)?,
                OutFormat::Csv => {
                    if !map_csv_header {
                        writeln!(out, "{MAP_CSV_HEADER}")?;
                        map_csv_header = true;
                    }
                    writeln!(out, "{}", map_csv_row(&stats))?
                }
                OutFormat::Table => {
                    if i > 0 {
                        writeln!(out)?;
                    }
                    write_map_table(&mut out, &stats)?;
                }
            }
            out.flush()?;
            continue;
        }
        let opts = read_opts.next().unwrap_or_else(|| args.input.read_options());
        let stats = collect(path, &opts, args.quiet.quiet)?;
        match args.format {
            OutFormat::Json => writeln!(out, "{}", serde_json::to_string(&stats)?)?,
            OutFormat::Csv => {
                if !csv_header {
                    writeln!(out, "{CSV_HEADER}")?;
                    csv_header = true;
                }
                writeln!(out, "{}", csv_row(&stats))?
            }
            OutFormat::Table => {
                if i > 0 {
                    writeln!(out)?;
                }
                write_table(&mut out, &stats)?;
            }
        }
        out.flush()?;
    }
    out.commit()?;
    Ok(ExitCode::SUCCESS)
}

const CSV_HEADER: &str = "path,format,points,skipped,scans,min_x,min_y,min_z,max_x,max_y,max_z,\
extent_x,extent_y,extent_z,density,centroid_x,centroid_y,centroid_z,units";

fn fmt3(v: Option<[f64; 3]>, sep: &str) -> String {
    match v {
        Some(v) => v.iter().map(|x| format!("{x:.6}")).collect::<Vec<_>>().join(sep),
        None => [""; 3].join(sep),
    }
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_owned()
    }
}

fn csv_row(s: &Stats) -> String {
    format!(
        "{},{},{},{},{},{},{},{},{},{},{}",
        csv_field(&s.path),
        s.format,
        s.points,
        s.skipped,
        s.scans,
        fmt3(s.bbox_min, ","),
        fmt3(s.bbox_max, ","),
        fmt3(s.extent, ","),
        s.density.map(|d| format!("{d:.6}")).unwrap_or_default(),
        fmt3(s.centroid, ","),
        s.units,
    )
}

fn write_table(out: &mut impl Write, s: &Stats) -> std::io::Result<()> {
    let dash = |v: String| if v.trim().is_empty() { "-".to_owned() } else { v };
    writeln!(out, "{:<10} {}", "path", s.path)?;
    writeln!(out, "{:<10} {}", "format", s.format)?;
    writeln!(out, "{:<10} {}", "points", s.points)?;
    writeln!(out, "{:<10} {}", "skipped", s.skipped)?;
    writeln!(out, "{:<10} {}", "scans", s.scans)?;
    writeln!(out, "{:<10} {}", "bbox_min", dash(fmt3(s.bbox_min, " ")))?;
    writeln!(out, "{:<10} {}", "bbox_max", dash(fmt3(s.bbox_max, " ")))?;
    writeln!(out, "{:<10} {}", "extent", dash(fmt3(s.extent, " ")))?;
    let per = if s.units == "m" { "points/m³" } else { "points per cubic file unit (see units)" };
    let density = s.density.map(|d| format!("{d:.3} {per}")).unwrap_or_else(|| "-".into());
    writeln!(out, "{:<10} {}", "density", density)?;
    writeln!(out, "{:<10} {}", "centroid", dash(fmt3(s.centroid, " ")))?;
    for (k, v) in &s.details {
        let v = v.as_str().map(str::to_owned).unwrap_or_else(|| v.to_string());
        writeln!(out, "{:<10} {k}: {v}", "detail")?;
    }
    let unknown = s.scan_poses.iter().filter(|p| !p.origin_known).count();
    if unknown > 0 {
        writeln!(
            out,
            "{:<10} unknown for {unknown} of {} scans (rmap insert needs --origin X,Y,Z or --no-rays)",
            "origin",
            s.scan_poses.len()
        )?;
    }
    if s.scan_poses.iter().any(|p| p.quaternion != [1.0, 0.0, 0.0, 0.0] || p.origin != [0.0; 3]) {
        for p in &s.scan_poses {
            writeln!(
                out,
                "{:<10} {} origin {} rpy_deg {}",
                "pose",
                p.name,
                fmt3(Some(p.origin), " "),
                fmt3(Some(p.rpy_deg), " ")
            )?;
        }
    }
    Ok(())
}

/// The statistics of an OctoMap map file.
#[derive(Debug, Serialize)]
struct MapStats {
    path: String,
    format: &'static str,
    id: &'static str,
    resolution: f64,
    nodes: usize,
    inner_nodes: usize,
    leaves: usize,
    occupied_leaves: usize,
    free_leaves: usize,
    depth: u32,
    bbox_min: Option<[f64; 3]>,
    bbox_max: Option<[f64; 3]>,
    memory_bytes: usize,
}

fn collect_octomap(path: &Path) -> anyhow::Result<MapStats> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).with_context(|| name.clone())?;
    let (tree, format) = rmap_io::read_octomap(&bytes, &name)?;
    drop(bytes);
    // OctoMap's default occupancy threshold (p = 0.5).
    let c = tree.counts(0.0);
    let res = tree.resolution;
    let coord = |k: u32| (k as i64 - rmap_io::OCTOMAP_KEY_OFFSET as i64) as f64 * res;
    Ok(MapStats {
        path: name,
        format: match format {
            rmap_io::OctomapFormat::Binary => "octomap-bt",
            rmap_io::OctomapFormat::Full => "octomap-ot",
        },
        id: tree.id.as_str(),
        resolution: res,
        nodes: c.nodes,
        inner_nodes: c.inner,
        leaves: c.occupied_leaves + c.free_leaves,
        occupied_leaves: c.occupied_leaves,
        free_leaves: c.free_leaves,
        depth: c.depth,
        bbox_min: c.key_bounds.map(|(lo, _)| lo.map(coord)),
        bbox_max: c.key_bounds.map(|(_, hi)| hi.map(|k| coord(k + 1))),
        memory_bytes: tree.nodes.capacity() * std::mem::size_of::<rmap_io::OctomapNode>()
            + tree.colors.capacity() * 3,
    })
}

const MAP_CSV_HEADER: &str = "path,format,id,resolution,nodes,inner_nodes,leaves,occupied_leaves,\
free_leaves,depth,min_x,min_y,min_z,max_x,max_y,max_z,memory_bytes";

fn map_csv_row(s: &MapStats) -> String {
    format!(
        "{},{},{},{},{},{},{},{},{},{},{},{},{}",
        csv_field(&s.path),
        s.format,
        s.id,
        s.resolution,
        s.nodes,
        s.inner_nodes,
        s.leaves,
        s.occupied_leaves,
        s.free_leaves,
        s.depth,
        fmt3(s.bbox_min, ","),
        fmt3(s.bbox_max, ","),
        s.memory_bytes
    )
}

fn write_map_table(out: &mut impl Write, s: &MapStats) -> std::io::Result<()> {
    let dash = |v: String| if v.trim().is_empty() { "-".to_owned() } else { v };
    writeln!(out, "{:<16} {}", "path", s.path)?;
    writeln!(out, "{:<16} {}", "format", s.format)?;
    writeln!(out, "{:<16} {}", "id", s.id)?;
    writeln!(out, "{:<16} {}", "resolution", s.resolution)?;
    writeln!(out, "{:<16} {}", "nodes", s.nodes)?;
    writeln!(out, "{:<16} {}", "inner_nodes", s.inner_nodes)?;
    writeln!(out, "{:<16} {}", "leaves", s.leaves)?;
    writeln!(out, "{:<16} {}", "occupied_leaves", s.occupied_leaves)?;
    writeln!(out, "{:<16} {}", "free_leaves", s.free_leaves)?;
    writeln!(out, "{:<16} {}", "depth", s.depth)?;
    writeln!(out, "{:<16} {}", "bbox_min", dash(fmt3(s.bbox_min, " ")))?;
    writeln!(out, "{:<16} {}", "bbox_max", dash(fmt3(s.bbox_max, " ")))?;
    writeln!(out, "{:<16} {}", "memory_bytes", s.memory_bytes)?;
    Ok(())
}
