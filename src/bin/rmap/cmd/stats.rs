//! `rmap stats`: what is in a point-cloud input — format, counts, bounds, density, poses — or
//! in a map file (rmap's own or OctoMap's).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use rmap_geom::{Aabb3, Point3, Vector3};
use rmap_io::{Chunk, ReadOptions, Reader};
use serde::Serialize;

use super::common::{CloudInputs, FormatArg, OutArg, print_warnings, warn_skipped};
use super::convert::{MapKind, read_map_bytes};
use super::printer::{Field, Printer, Record, Shown};
use super::progress::{self, QuietArg};

/// Arguments of `rmap stats`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub inputs: CloudInputs,
    #[command(flatten)]
    pub print: FormatArg,
    #[command(flatten)]
    pub out: OutArg,
    #[command(flatten)]
    pub quiet: QuietArg,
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
    warn_skipped(&reader);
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
    // Write errors name `<stdout>`; a closed pipe ends the run quietly (main.rs). Each CSV
    // header is printed with its first row, so an input that fails to open leaves no header
    // without rows behind (OctoMap maps have their own header).
    let mut printer = Printer::new(
        args.out.open(args.inputs.paths.iter().map(PathBuf::as_path))?,
        args.print.format,
    );
    // `--poses` pairs with the point-cloud inputs' scans, not with OctoMap trees.
    let read_opts = args.inputs.read_options()?;
    for (path, opts) in args.inputs.paths.iter().zip(&read_opts) {
        let record = match MapKind::of_path(path) {
            Some(kind) => {
                let (bytes, name) = read_map_bytes(path)?;
                match kind {
                    MapKind::Octomap => map_record(&collect_octomap(&name, bytes)?),
                    MapKind::Rmap => rmap_record(&collect_rmap(&name, &bytes)?),
                }
            }
            None => cloud_record(&collect(path, opts, args.quiet.quiet)?)?,
        };
        printer.print(&record)?;
        printer.out().flush()?;
    }
    printer.into_inner().commit()?;
    Ok(ExitCode::SUCCESS)
}

/// An input's statistics as the printer shows them. The JSON keeps the struct's order and
/// nests the details and poses; CSV flattens the vectors to `min_x`... with six decimals and
/// ends with `units`; the table writes the density with its unit and a line a detail and pose.
fn cloud_record(s: &Stats) -> anyhow::Result<Record> {
    let not_csv = Shown::TABLE.and(Shown::JSON);
    let v3 = |v: Option<[f64; 3]>| Field::Vec3(v, 6);
    let mut r = Record::with_key_width(10);
    r.push("path", Field::text(s.path.clone()))
        .push("format", Field::text(s.format.clone()))
        .push("points", Field::U64(s.points))
        .push("skipped", Field::U64(s.skipped))
        .push("scans", Field::U64(s.scans as u64));
    for (key, csv, v) in [
        ("bbox_min", "min", s.bbox_min),
        ("bbox_max", "max", s.bbox_max),
        ("extent", "extent", s.extent),
    ] {
        r.push_in(not_csv, key, v3(v)).push_in(Shown::CSV, csv, v3(v));
    }
    let per = if s.units == "m" { "points/m³" } else { "points per cubic file unit (see units)" };
    let density = s.density.map_or_else(|| "-".into(), |d| format!("{d:.3} {per}"));
    r.push_in(
        Shown::JSON.and(Shown::CSV),
        "density",
        s.density.map_or(Field::Empty, |d| Field::Fixed(d, 6)),
    )
    .push_in(Shown::TABLE, "density", Field::text(density))
    .push_in(Shown::JSON, "units", Field::text(s.units))
    .push("centroid", v3(s.centroid))
    .push_in(Shown::CSV, "units", Field::text(s.units))
    .push_in(Shown::JSON, "details", Field::json_of(&s.details)?)
    .push_in(Shown::JSON, "scan_poses", Field::json_of(&s.scan_poses)?);
    for (k, v) in &s.details {
        let v = v.as_str().map(str::to_owned).unwrap_or_else(|| v.to_string());
        r.push_in(Shown::TABLE, "detail", Field::text(format!("{k}: {v}")));
    }
    let unknown = s.scan_poses.iter().filter(|p| !p.origin_known).count();
    if unknown > 0 {
        let n = s.scan_poses.len();
        r.push_in(
            Shown::TABLE,
            "origin",
            Field::text(format!(
                "unknown for {unknown} of {n} scans (rmap insert needs --origin X,Y,Z or --no-rays)"
            )),
        );
    }
    if s.scan_poses.iter().any(|p| p.quaternion != [1.0, 0.0, 0.0, 0.0] || p.origin != [0.0; 3]) {
        for p in &s.scan_poses {
            let (origin, rpy) = (v3(Some(p.origin)), v3(Some(p.rpy_deg)));
            r.push_in(
                Shown::TABLE,
                "pose",
                Field::text(format!(
                    "{} origin {} rpy_deg {}",
                    p.name,
                    origin.human(),
                    rpy.human()
                )),
            );
        }
    }
    Ok(r)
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

fn collect_octomap(name: &Path, bytes: Vec<u8>) -> anyhow::Result<MapStats> {
    let name = name.display().to_string();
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

/// An OctoMap file's statistics as the printer shows them (the same fields in every format).
fn map_record(s: &MapStats) -> Record {
    let mut r = Record::with_key_width(16);
    r.push("path", Field::text(s.path.clone()))
        .push("format", Field::text(s.format))
        .push("id", Field::text(s.id))
        .push("resolution", Field::F64(s.resolution));
    for (k, v) in [
        ("nodes", s.nodes),
        ("inner_nodes", s.inner_nodes),
        ("leaves", s.leaves),
        ("occupied_leaves", s.occupied_leaves),
        ("free_leaves", s.free_leaves),
    ] {
        r.push(k, Field::U64(v as u64));
    }
    r.push("depth", Field::U64(s.depth.into()));
    let not_csv = Shown::TABLE.and(Shown::JSON);
    for (key, csv, v) in [("bbox_min", "min", s.bbox_min), ("bbox_max", "max", s.bbox_max)] {
        r.push_in(not_csv, key, Field::Vec3(v, 6)).push_in(Shown::CSV, csv, Field::Vec3(v, 6));
    }
    r.push("memory_bytes", Field::U64(s.memory_bytes as u64));
    r
}

/// The statistics of an rmap map file.
#[derive(Debug)]
struct RmapStats {
    path: String,
    version: u32,
    file_bytes: u64,
    params: rmap_map::MapParams,
    offset: [f64; 3],
    tile: Option<String>,
    scans: u64,
    points: u64,
    blocks: u64,
    counts: rmap_map::CellCounts,
    /// The world box of the known cells, and of the occupied ones.
    known_box: Option<([f64; 3], [f64; 3])>,
    occupied_box: Option<([f64; 3], [f64; 3])>,
    memory_bytes: usize,
}

/// The smallest box holding the cells `min`..=`max` (keys) of `map`, in world coordinates:
/// the grid's cell boxes, moved by the map's offset.
fn world_box(map: &rmap_map::OccupancyMap, min: [i32; 3], max: [i32; 3]) -> ([f64; 3], [f64; 3]) {
    use rmap_geom::CellKey;
    let grid = map.params().grid;
    let (lo, hi) = (
        grid.cell_box(CellKey::new(min[0], min[1], min[2])).min + map.offset(),
        grid.cell_box(CellKey::new(max[0], max[1], max[2])).max + map.offset(),
    );
    ([lo.x, lo.y, lo.z], [hi.x, hi.y, hi.z])
}

fn collect_rmap(name: &Path, bytes: &[u8]) -> anyhow::Result<RmapStats> {
    let map = rmap_map::OccupancyMap::from_bytes(bytes, name)?;
    let name = name.display().to_string();
    // A map that parsed has a header.
    let version = rmap_map::map_header_version(bytes).unwrap_or_default();
    let file_bytes = bytes.len() as u64;
    // Key bounds of all known cells and of the occupied ones.
    let mut bounds: [Option<([i32; 3], [i32; 3])>; 2] = [None, None];
    map.store().for_each_cell(&mut |k, v| {
        let k = [k.x, k.y, k.z];
        let occupied = map.state(Some(v)) == rmap_map::CellState::Occupied;
        for b in &mut bounds[..1 + usize::from(occupied)] {
            let (lo, hi) = b.get_or_insert((k, k));
            for a in 0..3 {
                lo[a] = lo[a].min(k[a]);
                hi[a] = hi[a].max(k[a]);
            }
        }
    });
    let mut blocks = 0u64;
    map.store().for_each_block(&mut |_, _, _| blocks += 1);
    let [known, occupied] = bounds.map(|b| b.map(|(lo, hi)| world_box(&map, lo, hi)));
    let o = map.offset();
    Ok(RmapStats {
        path: name,
        version,
        file_bytes,
        params: *map.params(),
        offset: [o.x, o.y, o.z],
        tile: map.tile().map(|t| t.to_string()),
        scans: map.scans(),
        points: map.points(),
        blocks,
        counts: map.counts(),
        known_box: known,
        occupied_box: occupied,
        memory_bytes: map.memory_bytes(),
    })
}

/// An rmap map file's statistics as the printer shows them (the same fields for every file).
fn rmap_record(s: &RmapStats) -> Record {
    let p = &s.params;
    let grid = p.grid;
    let mut r = Record::with_key_width(18);
    r.push("path", Field::text(s.path.clone()))
        .push("format", Field::text("rmap"))
        .push("version", Field::U64(s.version.into()))
        .push("structure", Field::text(p.structure.name()))
        .push(
            "resolution",
            if grid.is_cubic() { Field::F64(grid.cell_size()[0]) } else { Field::Empty },
        )
        .push("cell_size", Field::Vec3(Some(grid.cell_size()), 6))
        .push("free_space", Field::text(p.free_space.to_string()))
        .push(
            "rtree_anchor",
            if p.structure == rmap_map::Structure::RTree {
                Field::text(p.rtree_anchor.to_string())
            } else {
                Field::Empty
            },
        );
    let m = &p.model;
    for (k, v) in [
        ("p_hit", m.p_hit),
        ("p_miss", m.p_miss),
        ("clamp_min", m.clamp_min),
        ("clamp_max", m.clamp_max),
        ("occupied_threshold", m.occupied_threshold),
    ] {
        r.push(k, Field::F64(v));
    }
    for (k, v) in [
        ("scans", s.scans),
        ("points", s.points),
        ("blocks", s.blocks),
        ("cells", s.counts.total() as u64),
        ("occupied", s.counts.occupied as u64),
        ("free", s.counts.free as u64),
    ] {
        r.push(k, Field::U64(v));
    }
    let not_csv = Shown::TABLE.and(Shown::JSON);
    for (key, csv, b) in [("bbox", "", s.known_box), ("occupied_bbox", "occupied_", s.occupied_box)]
    {
        for (end, v) in [("min", b.map(|b| b.0)), ("max", b.map(|b| b.1))] {
            r.push_in(not_csv, format!("{key}_{end}"), Field::Vec3(v, 6)).push_in(
                Shown::CSV,
                format!("{csv}{end}"),
                Field::Vec3(v, 6),
            );
        }
    }
    r.push("offset", Field::Vec3(Some(s.offset), 6))
        .push("tile", s.tile.clone().map_or(Field::Empty, Field::text))
        .push("file_bytes", Field::U64(s.file_bytes))
        .push("memory_bytes", Field::U64(s.memory_bytes as u64));
    r
}
