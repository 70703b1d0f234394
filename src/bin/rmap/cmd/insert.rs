//! `rmap insert`: integrate scans into a probabilistic occupancy map.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use rmap_geom::{Aabb3, Grid, Point3, RayArith, Vector3};
use rmap_io::{
    AtomicFile, Column, ColumnType, OctomapFormat, Reader, TableWriter, Value, WriteFormat,
};
use rmap_map::{
    FreeSpace, InsertOptions, MapParams, OccupancyMap, RTreeAnchor, RTreeBuild, SensorModel,
    Structure,
};

use super::common::{
    CloudInputs, SensorModelArgs, end_of_input, parse_floats, parse_vec3, structure_parser,
};
use super::outputs::{self, Outputs};
use super::per_scan::PerScanMetrics;
use super::printer::{Field, Record};
use super::progress::{QuietArg, ScanBar};
use crate::usage;

/// Arguments of `rmap insert`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub inputs: CloudInputs,
    /// Storage structure [default: octree].
    #[arg(long, value_parser = structure_parser())]
    pub structure: Option<Structure>,
    /// Cubic cell edge in metres [default: 0.1].
    #[arg(long, value_name = "METRES", conflicts_with = "cell", allow_hyphen_values = true)]
    pub res: Option<f64>,
    /// Cuboid cells: edge lengths `x,y,z` in metres.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub cell: Option<[f64; 3]>,
    /// Sensor origin `x,y,z` (world frame) for every scan, overriding the inputs' own.
    /// Needed (or --no-rays) for inputs that do not give one: LAS, plain XYZ text, PLY
    /// without `comment sensor_origin`, PCD with an identity VIEWPOINT.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub origin: Option<[f64; 3]>,
    /// Rays longer than this clear space up to it and add no hit (metres).
    #[arg(long, value_name = "METRES", allow_hyphen_values = true)]
    pub max_range: Option<f64>,
    /// Insert the endpoints only (no free space along the rays).
    #[arg(long)]
    pub no_rays: bool,
    #[command(flatten)]
    pub model: SensorModelArgs,
    /// R-tree only: cuboids on the grid (default) or centred on their points (thesis §3.1).
    #[arg(long, value_name = "grid|point")]
    pub rtree_anchor: Option<RTreeAnchor>,
    /// R-tree only: new cuboids `bulk`-packed (default: every scan merged into a packed tree,
    /// parallel) or `incremental` (one at a time with rstar's R* insertion, the thesis's).
    /// Not stored in the map: the cells are the same.
    #[arg(long, value_name = "bulk|incremental")]
    pub rtree_build: Option<RTreeBuild>,
    /// Free space: `full` (OctoMap's, the default: every cell a ray crosses is updated, and
    /// created when unknown) or `dynamic` (RMAP's, thesis §3.1: a ray lowers only cells that
    /// points fell into before; cells nothing hit stay unknown). Stored in the map.
    #[arg(long, value_name = "full|dynamic")]
    pub free_space: Option<FreeSpace>,
    /// Walk rays in OctoMap's f32 arithmetic (its exact cells) instead of f64.
    #[arg(long)]
    pub octomap_arith: bool,
    /// OctoMap's discretized insertion (graph2tree -discretize): one ray per distinct endpoint
    /// cell, to the cell's centre. Faster on dense clouds; marks slightly different cells.
    #[arg(long)]
    pub discretize: bool,
    /// Worker threads for ray casting [default: all cores; at most 1024].
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
    /// Subtract this world point before keying (`x,y,z`), or `auto`: the first point of the
    /// first scan rounded to whole 100 m. For georeferenced clouds (UTM, state plane) beyond
    /// the key range. Stored in the map; outputs and queries stay in world coordinates.
    #[arg(long, value_name = "X,Y,Z|auto", value_parser = parse_offset, allow_hyphen_values = true)]
    pub offset: Option<OffsetArg>,
    /// Write the map here, atomically: `.rmap` (rmap's own), or OctoMap's `.bt` (as
    /// `writeBinary`: maximum likelihood, pruned) or `.ot` (as `write`: log-odds).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// With a `.bt`/`.ot` output: keep only the cells inside this box (metres).
    #[arg(long, value_name = "X0,Y0,Z0,X1,Y1,Z1", requires = "out", allow_hyphen_values = true)]
    pub crop: Option<String>,
    /// Load the map at `--out` first and keep integrating into it.
    #[arg(long, requires = "out")]
    pub append: bool,
    /// Dump the finest-level cells (`.csv` or `.ply`), sorted by key z, y, x.
    #[arg(long, value_name = "FILE")]
    pub dump: Option<PathBuf>,
    /// With a `.ply` dump: the occupied cells as a mesh of cubes (MeshLab, CloudCompare).
    #[arg(long, requires = "dump")]
    pub voxels: bool,
    /// Voxels only: colour by `height` (default) or `probability`.
    #[arg(long, value_enum, requires = "voxels")]
    pub voxel_color: Option<VoxelColor>,
    /// Voxels only: blocks at this octree depth (0–21; 21 = cells) for a lighter mesh.
    #[arg(long, value_name = "D", requires = "voxels")]
    pub voxel_depth: Option<u32>,
    /// Include free cells in the dump (occupied only by default).
    #[arg(long, requires = "dump")]
    pub dump_free: bool,
    /// Write a metrics row (CSV) here; appended when the file already has the same header.
    #[arg(long, value_name = "FILE")]
    pub metrics: Option<PathBuf>,
    /// Build only tile I of N (I from 0; N a power of 8, or of 4 with `--tile-split xy`):
    /// the cells whose key has tile I's prefix. Run the N tiles as independent processes
    /// over the same inputs, then `rmap merge` them. Stored in the map (a `.rmap`).
    #[arg(long, value_name = "I/N")]
    pub tile: Option<String>,
    /// How `--tile` cuts the key space: `xyz` (octree nodes, the default) or `xy` (columns
    /// through all heights, for flat maps).
    #[arg(long, value_name = "xyz|xy", requires = "tile")]
    pub tile_split: Option<rmap_map::TileSplit>,
    /// Write one CSV row per scan here (`-` = stdout): scan, points, seconds, cells,
    /// occupied, free, bytes, the map's counts after each scan (see docs/FORMATS.md).
    #[arg(long, value_name = "FILE")]
    pub metrics_per_scan: Option<PathBuf>,
    #[command(flatten)]
    pub quiet: QuietArg,
}

/// `--tile` on a new map, or checked against the tile an appended map records.
fn apply_tile(args: &Args, map: &mut OccupancyMap) -> anyhow::Result<()> {
    let tile = match &args.tile {
        None => None,
        Some(t) => match rmap_map::Tile::parse(t, args.tile_split.unwrap_or_default()) {
            Ok(t) => Some(t),
            Err(e) => usage!("--tile {t}: {e}"),
        },
    };
    if args.append {
        let have = map.tile();
        if tile.is_some() && tile != have {
            let had = have.map_or("the whole key space".to_owned(), |t| format!("tile {t}"));
            usage!(
                "--append: {} holds {had}, not tile {}",
                args.out.as_deref().unwrap_or(Path::new("")).display(),
                args.tile.as_deref().unwrap_or("")
            );
        }
        return Ok(());
    }
    if let Err(e) = map.set_tile(tile) {
        usage!("--tile: {e}");
    }
    Ok(())
}

/// How `--voxels` colours the cubes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum VoxelColor {
    /// Blue (low) to red (high), over the occupied cells' heights.
    #[default]
    Height,
    /// By occupancy probability (occupied cells run from the threshold to 1).
    Probability,
}

/// The most worker threads `--threads` takes: far above any core count rmap is run on,
/// low enough that a typo (`--threads 100000`) is an error rather than a thread storm.
pub const MAX_THREADS: usize = 1024;

/// What `--offset` asks for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OffsetArg {
    /// The first point of the first scan, rounded to [`AUTO_OFFSET_STEP`].
    Auto,
    /// This world point.
    Fixed([f64; 3]),
}

/// `--offset auto` rounds each coordinate of the first point to a multiple of this (metres):
/// whole numbers keep `world − offset` exact in f64, and the first point lands within 50 m
/// of the grid's origin on each axis.
pub const AUTO_OFFSET_STEP: f64 = 100.0;

fn parse_offset(s: &str) -> Result<OffsetArg, String> {
    if s.trim() == "auto" {
        return Ok(OffsetArg::Auto);
    }
    parse_vec3(s).map(OffsetArg::Fixed).map_err(|e| format!("{e} (or `auto`)"))
}

/// The `--offset auto` offset for a scan whose first point is `p`.
fn auto_offset(p: &Point3) -> Vector3 {
    p.coords.map(|c| (c / AUTO_OFFSET_STEP).round() * AUTO_OFFSET_STEP)
}

/// The parameters the flags ask for (on top of `base` when appending).
fn params_from_flags(args: &Args, base: Option<&MapParams>) -> anyhow::Result<MapParams> {
    let grid = match (args.res, args.cell) {
        (Some(r), _) => Some(Grid::cubic(r)),
        (None, Some(c)) => Some(Grid::cuboid(c)),
        (None, None) => None,
    };
    let grid = match grid {
        Some(Ok(g)) => Some(g),
        Some(Err(e)) => usage!("--res/--cell: {e}"),
        None => None,
    };
    let model = args.model.apply(base.map_or_else(SensorModel::default, |b| b.model))?;
    if let Some(r) = args.max_range
        && !(r.is_finite() && r > 0.0)
    {
        usage!("--max-range {r}: must be a positive finite number of metres");
    }
    if args.rtree_build == Some(RTreeBuild::Bulk)
        && args.rtree_anchor.or(base.map(|b| b.rtree_anchor)) == Some(RTreeAnchor::Point)
    {
        usage!("--rtree-build bulk: point-anchored cuboids go in one at a time (incremental)");
    }
    if args.threads == Some(0) {
        usage!("--threads 0: need at least one thread");
    }
    if let Some(n) = args.threads
        && n > MAX_THREADS
    {
        usage!("--threads {n}: at most {MAX_THREADS}");
    }
    match base {
        None => Ok(MapParams {
            structure: args.structure.unwrap_or(Structure::Octree),
            grid: grid.unwrap_or(Grid::cubic(0.1)?),
            model,
            rtree_anchor: args.rtree_anchor.unwrap_or_default(),
            rtree_build: args.rtree_build.unwrap_or_default(),
            free_space: args.free_space.unwrap_or_default(),
        }),
        Some(b) => {
            if let Some(s) = args.structure
                && s != b.structure
            {
                usage!("--append: the map holds a {} map, not {s}", b.structure);
            }
            if let Some(g) = grid
                && g != b.grid
            {
                usage!(
                    "--append: the map's cells are {:?} m, not {:?}",
                    b.grid.cell_size(),
                    g.cell_size()
                );
            }
            if let Some(a) = args.rtree_anchor
                && a != b.rtree_anchor
            {
                usage!("--append: the map's R-tree anchor is {}, not {a}", b.rtree_anchor);
            }
            if let Some(f) = args.free_space
                && f != b.free_space
            {
                usage!("--append: the map's free space is {}, not {f}", b.free_space);
            }
            Ok(MapParams { model, rtree_build: args.rtree_build.unwrap_or_default(), ..*b })
        }
    }
}

/// `X0,Y0,Z0,X1,Y1,Z1` in metres.
pub fn parse_crop(c: &str) -> anyhow::Result<Aabb3> {
    match parse_floats(c, 6) {
        Ok(v) if (0..3).all(|a| v[a] < v[a + 3]) => {
            Ok(Aabb3::new(Point3::new(v[0], v[1], v[2]), Point3::new(v[3], v[4], v[5])))
        }
        Ok(_) => usage!("--crop {c:?}: each minimum must be below its maximum"),
        Err(e) => usage!("--crop {c:?}: {e}"),
    }
}

fn dump_format(path: &Path) -> anyhow::Result<WriteFormat> {
    if path == Path::new("-") {
        return Ok(WriteFormat::Csv);
    }
    match WriteFormat::from_path(path) {
        Some(f @ (WriteFormat::Csv | WriteFormat::PlyBinary)) => Ok(f),
        _ => usage!("--dump {}: the name must end in .csv or .ply", path.display()),
    }
}

/// Run `rmap insert`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let dump_fmt = args.dump.as_deref().map(dump_format).transpose()?;
    if args.append && args.out.as_deref() == Some(Path::new("-")) {
        usage!("--append reads the map at --out: name a file, not stdout");
    }
    // A map is binary: on a terminal it would be noise (and might leave the terminal in an
    // odd state), as gzip and zstd refuse too.
    if args.out.as_deref() == Some(Path::new("-"))
        && std::io::IsTerminal::is_terminal(&std::io::stdout())
    {
        usage!(
            "--out -: the map is binary and stdout is a terminal; redirect it (> map.rmap) or \
             pipe it (| rmap query - ...)"
        );
    }
    if args.voxels && dump_fmt != Some(WriteFormat::PlyBinary) {
        usage!("--voxels: the dump must be a .ply file");
    }
    if args.voxel_depth.is_some_and(|d| d > 21) {
        usage!("--voxel-depth: 0 to 21");
    }
    let octomap_out = args.out.as_deref().is_some_and(|p| OctomapFormat::from_path(p).is_some());
    if args.tile.is_some() && octomap_out {
        usage!("--tile: the map must be a .rmap file (it records the tile; OctoMap's cannot)");
    }
    if args.append && octomap_out {
        usage!("--append: the map to extend must be a .rmap file");
    }
    let crop = match &args.crop {
        Some(_) if !octomap_out => usage!("--crop: only an OctoMap output (.bt, .ot) is cropped"),
        Some(c) => Some(parse_crop(c)?),
        None => None,
    };
    let mut map = if args.append {
        let out = args.out.as_deref().unwrap_or(Path::new(""));
        let mut map = OccupancyMap::load(out).context("--append")?;
        let params = params_from_flags(&args, Some(map.params()))?;
        if params.model != map.params().model {
            usage!("--append: sensor-model flags differ from the map's; the map keeps its own");
        }
        map.set_rtree_build(params.rtree_build)?;
        if let Some(OffsetArg::Fixed(o)) = args.offset
            && Vector3::from(o) != map.offset()
        {
            let m = map.offset();
            usage!(
                "--append: the map's offset is {},{},{}, not {},{},{} (omit --offset or use `auto` to keep it)",
                m.x,
                m.y,
                m.z,
                o[0],
                o[1],
                o[2]
            );
        }
        map
    } else {
        let params = params_from_flags(&args, None)?;
        let mut map = OccupancyMap::new(params)?;
        if let Some(OffsetArg::Fixed(o)) = args.offset {
            map.set_offset(Vector3::from(o))?;
        }
        map
    };
    apply_tile(&args, &mut map)?;
    // `auto` on a new map: set from the first point read.
    let mut offset_pending = !args.append && args.offset == Some(OffsetArg::Auto);
    let opts = InsertOptions {
        max_range: args.max_range,
        rays: !args.no_rays,
        arith: if args.octomap_arith { RayArith::OctoMapF32 } else { RayArith::F64 },
        discretize: args.discretize,
    };
    // Every output is opened (so checked) before the work and committed together after it.
    let mut outputs = Outputs::reading(args.inputs.paths.iter().map(PathBuf::as_path));
    let map_file = outputs.open_opt("--out", args.out.as_deref())?;
    let dump_file = outputs.open_opt("--dump", args.dump.as_deref())?;
    let metrics_file = outputs.open_opt("--metrics", args.metrics.as_deref())?;
    let mut per_scan = outputs
        .open_opt("--metrics-per-scan", args.metrics_per_scan.as_deref())?
        .map(PerScanMetrics::new)
        .transpose()?;
    let pool =
        rmap_map::thread_pool_with_caller(args.threads).context("starting worker threads")?;
    let origin = args.origin.map(Point3::from);
    let read_opts = args.inputs.read_options()?;

    let mut insert_secs = 0.0;
    let (mut scans, mut points) = (0u64, 0u64);
    // The bar's total: the scans of the inputs opened so far, one for each input to come.
    let mut bar = ScanBar::new(args.inputs.paths.len() as u64, args.quiet.quiet);
    let mut scans_before = 0u64;
    for (i, (path, read_opts)) in args.inputs.paths.iter().zip(&read_opts).enumerate() {
        let reader = Reader::from_path(path, read_opts)?;
        let name = reader.name().to_owned();
        let in_input = (reader.scans().len() as u64).max(1);
        bar.set_total(scans_before + in_input + (args.inputs.paths.len() - i - 1) as u64);
        let mut scan_iter = reader.scans_iter();
        for scan in scan_iter.by_ref() {
            let mut scan = scan?;
            if origin.is_none() && opts.rays && !scan.info.origin_known {
                // Rays from a made-up (0,0,0) are a silently wrong map (and, for a survey
                // tile far from 0, a very long run): ask instead.
                let which = if scan.info.name == name {
                    String::new()
                } else {
                    format!(" scan {} ({})", scan.info.index, scan.info.name)
                };
                usage!(
                    "{name}:{which} the input does not say where its sensor stood: give --origin X,Y,Z, or --no-rays to insert the points only"
                );
            }
            if offset_pending && let Some(p) = scan.points.first() {
                map.set_offset(auto_offset(p))?;
                offset_pending = false;
            }
            let o = map.to_local(&origin.unwrap_or(scan.info.origin));
            // Shift in place (no copy of the scan), exact for whole-metre offsets.
            let offset = map.offset();
            if offset != Vector3::zeros() {
                scan.points.iter_mut().for_each(|p| *p -= offset);
            }
            // The CPU clock is read only for the per-scan rows (a system call each time).
            let rows = per_scan.is_some();
            let cpu_now = || rows.then(rmap_eval::process_cpu_seconds).flatten();
            let (t, cpu0) = (Instant::now(), cpu_now());
            let inserted = pool.install(|| map.insert_scan_local(&o, &scan.points, &opts));
            if let Err(e) = inserted {
                return Err(out_of_extent_error(e, &map, path, &args, &scan, &o));
            }
            let secs = t.elapsed().as_secs_f64();
            let cpu = cpu0.zip(cpu_now()).map(|(a, b)| b - a);
            insert_secs += secs;
            scans += 1;
            points += scan.points.len() as u64;
            if let Some(m) = &mut per_scan {
                m.row(&map, scan.points.len(), secs, cpu)?;
            }
            bar.scan_done(scan.points.len() as u64);
        }
        scans_before = scans;
        let warnings = scan_iter.take_warnings();
        bar.suspend(|| end_of_input(scan_iter.reader(), warnings))?;
    }
    drop(bar);

    let map_file = match map_file {
        Some(mut f) => {
            match args.out.as_deref().and_then(OctomapFormat::from_path) {
                Some(format) => f.write_all(&map.to_octomap_bytes(format, crop.as_ref())?)?,
                // Streamed: the store's blocks go to the file without a copy of the map.
                None => map.write_to(&mut f)?,
            }
            Some(f)
        }
        None => None,
    };
    let dump_file = match (dump_file, dump_fmt) {
        (Some(f), Some(_)) if args.voxels => {
            Some(write_voxels(&map, f, args.voxel_color.unwrap_or_default(), args.voxel_depth)?)
        }
        (Some(f), Some(fmt)) => Some(write_dump(&map, f, fmt, args.dump_free)?),
        _ => None,
    };
    let counts = map.counts();
    let res = map.params().grid.cell_size();
    let resolution = if map.params().grid.is_cubic() {
        format!("{}", res[0])
    } else {
        format!("{}x{}x{}", res[0], res[1], res[2])
    };
    let mut metrics = Record::default();
    metrics
        .push("structure", Field::text(map.params().structure.name()))
        .push("resolution", Field::text(resolution))
        .push("scans", Field::U64(scans))
        .push("points", Field::U64(points))
        .push("cells", Field::U64(counts.total() as u64))
        .push("occupied", Field::U64(counts.occupied as u64))
        .push("free", Field::U64(counts.free as u64))
        .push("insert_seconds", Field::Fixed(insert_secs, 6))
        .push("memory_bytes", Field::U64(map.memory_bytes() as u64));
    let metrics_file = match (metrics_file, &args.metrics) {
        (Some(f), Some(path)) => Some(write_metrics(f, path, &metrics)?),
        _ => None,
    };
    let to_stdout = [&args.out, &args.dump, &args.metrics_per_scan]
        .iter()
        .any(|p| p.as_deref() == Some(Path::new("-")));
    outputs::commit_all([map_file, dump_file, metrics_file, per_scan.map(PerScanMetrics::finish)])?;
    if args.metrics.is_none() && !(to_stdout && args.quiet.quiet) {
        // The row goes to stderr when stdout carries the map or the dump.
        let text = format!("{}\n{}\n", metrics.csv_header(), metrics.csv_row());
        if to_stdout {
            std::io::stderr().write_all(text.as_bytes())?;
        } else {
            let mut out = outputs::stdout();
            out.write_all(text.as_bytes())?;
            out.commit()?;
        }
    }
    // The map's memory goes back with the process: freeing millions of cells allocation by
    // allocation would only delay the exit.
    std::mem::forget(map);
    Ok(ExitCode::SUCCESS)
}

/// A one-line error for a scan that failed to insert: a point or the origin outside the key
/// range is named by its file and line or byte (the input is read a second time to find
/// it), in world coordinates, with the flag that fixes it.
fn out_of_extent_error(
    e: rmap_map::Error,
    map: &OccupancyMap,
    path: &Path,
    args: &Args,
    scan: &rmap_io::Scan,
    local_origin: &Point3,
) -> anyhow::Error {
    let name = path.display();
    let scan_name = if scan.info.name == name.to_string() {
        format!("scan {}", scan.info.index)
    } else {
        format!("scan {} ({})", scan.info.index, scan.info.name)
    };
    // The grid's message, in world coordinates, at the cell size it applies to.
    let extent = |local: &Point3| {
        let what = map.out_of_extent(&map.to_world(local)).to_string();
        let what = what.strip_prefix("point ").unwrap_or(&what).to_owned();
        format!("{what} at {:?} m cells", map.params().grid.cell_size())
    };
    let hint = if map.offset() == Vector3::zeros() {
        "; georeferenced coordinates (UTM, state plane) need --offset auto"
    } else {
        "; the cloud is wider than the key range at this resolution (a coarser --res?)"
    };
    match e {
        rmap_map::Error::PointOutOfExtent { index, .. } => {
            let at = rmap_io::locate_point(
                path,
                &args.inputs.read.read_options(),
                scan.info.index,
                index,
            )
            .ok()
            .flatten();
            // In a scan folder the line or byte is in the scan's own file.
            let at = match at {
                Some(l) if path.is_dir() => format!(": {scan_name}{l}"),
                Some(l) => l.to_string(),
                None => format!(": {scan_name}, point {index}"),
            };
            let p = scan.points.get(index).copied().unwrap_or_else(Point3::origin);
            anyhow::anyhow!("{name}{at}: point {}{hint}", extent(&p))
        }
        rmap_map::Error::OriginOutOfExtent { .. } => {
            let hint = if map.offset() == Vector3::zeros() {
                hint
            } else {
                "; with an offset, give the sensor's world position with --origin, or --no-rays"
            };
            anyhow::anyhow!("{name}: {scan_name}: sensor origin {}{hint}", extent(local_origin))
        }
        e => anyhow::Error::new(e).context(format!("{name}: {scan_name}")),
    }
}

/// The finest-level cells, sorted by key (z, y, x), as CSV or binary PLY, written into
/// `out` (committed by the caller).
fn write_dump(
    map: &OccupancyMap,
    out: AtomicFile,
    fmt: WriteFormat,
    free: bool,
) -> anyhow::Result<AtomicFile> {
    let grid = map.params().grid;
    let size = grid.cell_size();
    let threshold = map.params().model.threshold_log();
    let cells = map.cells_sorted_where(|l| free || l >= threshold);
    let f64c = |n: &str| Column::new(n, ColumnType::F64);
    let mut cols =
        vec![f64c("x"), f64c("y"), f64c("z"), f64c("size_x"), f64c("size_y"), f64c("size_z")];
    cols.push(Column::new("log_odds", ColumnType::F32));
    cols.push(f64c("probability"));
    // PLY holds no text: the state is a byte there (1 occupied, 0 free).
    let ply = fmt != WriteFormat::Csv;
    cols.push(if ply {
        Column::new("occupied", ColumnType::U8)
    } else {
        Column::new("state", ColumnType::Text)
    });
    let mut w = TableWriter::new(out, fmt, cols, Some(cells.len() as u64))?;
    for (k, l) in cells {
        let c = map.world_center(k);
        let state = map.state(Some(l));
        let last =
            if ply { Value::U8(u8::from(l >= threshold)) } else { Value::Text(state.as_str()) };
        w.write_row(&[
            Value::F64(c.x),
            Value::F64(c.y),
            Value::F64(c.z),
            Value::F64(size[0]),
            Value::F64(size[1]),
            Value::F64(size[2]),
            Value::F32(l),
            Value::F64(rmap_map::probability(l)),
            last,
        ])?;
    }
    Ok(w.into_output()?)
}

/// The occupied cells (or blocks at `depth`) as a PLY mesh of cubes, coloured by height or
/// probability.
fn write_voxels(
    map: &OccupancyMap,
    mut out: AtomicFile,
    color: VoxelColor,
    depth: Option<u32>,
) -> anyhow::Result<AtomicFile> {
    let grid = map.params().grid;
    let size = grid.cell_size();
    let threshold = map.params().model.threshold_log();
    let level = 21 - depth.unwrap_or(21);
    let blocks: Vec<(rmap_geom::CellKey, f32)> = if level == 0 {
        map.cells_sorted_where(|l| l >= threshold)
    } else {
        map.coarse_cells(level)
            .into_iter()
            .filter(|c| c.1 >= threshold)
            .map(|c| (c.0.min, c.1))
            .collect()
    };
    let scale = (1u64 << level) as f64;
    let mins: Vec<Point3> =
        blocks.iter().map(|(k, _)| map.world_center(*k) - 0.5 * Vector3::from(size)).collect();
    let (zmin, zmax) =
        mins.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.z), b.max(p.z)));
    let by_probability = color == VoxelColor::Probability;
    let voxels: Vec<rmap_io::Voxel> = blocks
        .iter()
        .zip(&mins)
        .map(|((_, l), p)| {
            let t = if by_probability {
                // Occupied cells run from p = threshold to 1.
                rmap_map::probability(*l)
            } else if zmax > zmin {
                (p.z - zmin) / (zmax - zmin)
            } else {
                0.5
            };
            rmap_io::Voxel {
                min: [p.x, p.y, p.z],
                size: size.map(|s| s * scale),
                color: rmap_io::ramp(t),
            }
        })
        .collect();
    rmap_io::write_voxel_ply_to(&mut out, &voxels)?;
    Ok(out)
}

/// Write (or append to, when it has the same header) a metrics CSV into `out`.
fn write_metrics(mut out: AtomicFile, path: &Path, row: &Record) -> anyhow::Result<AtomicFile> {
    let header = row.csv_header();
    // Only a regular file is read back (a FIFO or a device is not).
    let old = if std::fs::metadata(path).is_ok_and(|m| m.is_file()) {
        std::fs::read_to_string(path)
    } else {
        Err(std::io::ErrorKind::NotFound.into())
    };
    let mut text = match old {
        Ok(old) if old.lines().next() == Some(header.as_str()) => {
            let mut t = old;
            if !t.ends_with('\n') {
                t.push('\n');
            }
            t
        }
        _ => format!("{header}\n"),
    };
    text.push_str(&row.csv_row());
    text.push('\n');
    out.write_all(text.as_bytes())?;
    Ok(out)
}
