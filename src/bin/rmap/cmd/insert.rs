//! `rmap insert`: integrate scans into a probabilistic occupancy map.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use rmap_geom::{Aabb3, Grid, Point3, RayArith};
use rmap_io::{
    AtomicFile, Column, ColumnType, OctomapFormat, Reader, TableWriter, Value, WriteFormat,
};
use rmap_map::{InsertOptions, MapParams, OccupancyMap, RTreeAnchor, SensorModel, Structure};

use super::common::{InputArgs, parse_floats, parse_vec3, print_warnings, progress, warn_skipped};
use crate::usage;

/// Arguments of `rmap insert`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Scans to integrate: files, scan folders, `.graph` files (`-` = stdin), with their poses.
    #[arg(required = true, value_name = "INPUT")]
    pub inputs: Vec<PathBuf>,
    #[command(flatten)]
    pub input: InputArgs,
    /// Storage structure [default: octree].
    #[arg(long, value_parser = parse_structure)]
    pub structure: Option<Structure>,
    /// Cubic cell edge in metres [default: 0.1].
    #[arg(long, value_name = "METRES", conflicts_with = "cell", allow_hyphen_values = true)]
    pub res: Option<f64>,
    /// Cuboid cells: edge lengths `x,y,z` in metres.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub cell: Option<[f64; 3]>,
    /// Sensor origin `x,y,z` (world frame) for every scan, overriding the inputs' own.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub origin: Option<[f64; 3]>,
    /// Rays longer than this clear space up to it and add no hit (metres).
    #[arg(long, value_name = "METRES", allow_hyphen_values = true)]
    pub max_range: Option<f64>,
    /// Insert the endpoints only (no free space along the rays).
    #[arg(long)]
    pub no_rays: bool,
    /// Probability of a hit [default: 0.7].
    #[arg(long, value_name = "P")]
    pub p_hit: Option<f64>,
    /// Probability of a miss [default: 0.4].
    #[arg(long, value_name = "P")]
    pub p_miss: Option<f64>,
    /// Clamping probabilities `min,max` [default: 0.1192,0.971]; `0.05,0.95` is the thesis's.
    #[arg(long, value_name = "MIN,MAX")]
    pub clamp: Option<String>,
    /// Occupied at a probability of at least this [default: 0.5].
    #[arg(long, value_name = "P")]
    pub occupied_threshold: Option<f64>,
    /// R-tree only: cuboids on the grid (default) or centred on their points (thesis §3.1).
    #[arg(long, value_name = "grid|point")]
    pub rtree_anchor: Option<RTreeAnchor>,
    /// Walk rays in OctoMap's f32 arithmetic (its exact cells) instead of f64.
    #[arg(long)]
    pub octomap_arith: bool,
    /// Worker threads for ray casting [default: all cores].
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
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
    #[arg(long, value_name = "height|probability", requires = "voxels")]
    pub voxel_color: Option<String>,
    /// Voxels only: blocks at this octree depth (0–21; 21 = cells) for a lighter mesh.
    #[arg(long, value_name = "D", requires = "voxels")]
    pub voxel_depth: Option<u32>,
    /// Include free cells in the dump (occupied only by default).
    #[arg(long, requires = "dump")]
    pub dump_free: bool,
    /// Write a metrics row (CSV) here; appended when the file already has the same header.
    #[arg(long, value_name = "FILE")]
    pub metrics: Option<PathBuf>,
}

fn parse_structure(s: &str) -> Result<Structure, String> {
    Structure::from_name(s)
        .ok_or_else(|| format!("unknown structure {s:?} (octree, hash, kdtree, rtree)"))
}

const METRICS_HEADER: &str =
    "structure,resolution,scans,points,cells,occupied,free,insert_seconds,memory_bytes";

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
    let mut model = base.map_or_else(SensorModel::default, |b| b.model);
    if let Some(p) = args.p_hit {
        model.p_hit = p;
    }
    if let Some(p) = args.p_miss {
        model.p_miss = p;
    }
    if let Some(c) = &args.clamp {
        match parse_floats(c, 2) {
            Ok(v) => (model.clamp_min, model.clamp_max) = (v[0], v[1]),
            Err(e) => usage!("--clamp {c:?}: {e}"),
        }
    }
    if let Some(p) = args.occupied_threshold {
        model.occupied_threshold = p;
    }
    if let Err(e) = model.validate() {
        usage!("{e}");
    }
    if let Some(r) = args.max_range
        && !(r.is_finite() && r > 0.0)
    {
        usage!("--max-range {r}: must be a positive finite number of metres");
    }
    if args.threads == Some(0) {
        usage!("--threads 0: need at least one thread");
    }
    match base {
        None => Ok(MapParams {
            structure: args.structure.unwrap_or(Structure::Octree),
            grid: grid.unwrap_or(Grid::cubic(0.1)?),
            model,
            rtree_anchor: args.rtree_anchor.unwrap_or_default(),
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
            Ok(MapParams { model, ..*b })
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
    match WriteFormat::from_path(path) {
        Some(f @ (WriteFormat::Csv | WriteFormat::PlyBinary)) => Ok(f),
        _ => usage!("--dump {}: the name must end in .csv or .ply", path.display()),
    }
}

/// Run `rmap insert`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let dump_fmt = args.dump.as_deref().map(dump_format).transpose()?;
    if args.voxels && dump_fmt != Some(WriteFormat::PlyBinary) {
        usage!("--voxels: the dump must be a .ply file");
    }
    if let Some(c) = args.voxel_color.as_deref()
        && c != "height"
        && c != "probability"
    {
        usage!("--voxel-color {c:?}: height or probability");
    }
    if args.voxel_depth.is_some_and(|d| d > 21) {
        usage!("--voxel-depth: 0 to 21");
    }
    let octomap_out = args.out.as_deref().is_some_and(|p| OctomapFormat::from_path(p).is_some());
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
        let map = OccupancyMap::load(out).context("--append")?;
        let params = params_from_flags(&args, Some(map.params()))?;
        if params.model != map.params().model {
            usage!("--append: sensor-model flags differ from the map's; the map keeps its own");
        }
        map
    } else {
        let params = params_from_flags(&args, None)?;
        OccupancyMap::new(params)?
    };
    let opts = InsertOptions {
        max_range: args.max_range,
        rays: !args.no_rays,
        arith: if args.octomap_arith { RayArith::OctoMapF32 } else { RayArith::F64 },
    };
    let pool = rmap_map::thread_pool(args.threads).context("starting worker threads")?;
    let origin = args.origin.map(Point3::from);

    let mut insert_secs = 0.0;
    let (mut scans, mut points) = (0u64, 0u64);
    for path in &args.inputs {
        let reader = Reader::from_path(path, &args.input.read_options())?;
        let name = reader.name().to_owned();
        let bar = progress(reader.scans().len() as u64, "insert");
        let mut skipped = 0;
        let mut scan_iter = reader.scans_iter();
        for scan in scan_iter.by_ref() {
            let scan = scan?;
            skipped += scan.skipped;
            let o = origin.unwrap_or(scan.info.origin);
            let t = Instant::now();
            pool.install(|| map.insert_scan(&o, &scan.points, &opts)).with_context(|| {
                format!("{name}: scan {} ({})", scan.info.index, scan.info.name)
            })?;
            insert_secs += t.elapsed().as_secs_f64();
            scans += 1;
            points += scan.points.len() as u64;
            bar.inc(1);
        }
        bar.finish_and_clear();
        warn_skipped(&name, skipped);
        print_warnings(scan_iter.take_warnings());
    }

    if let Some(out) = &args.out {
        if octomap_out {
            map.save_octomap(out, crop.as_ref())?;
        } else {
            map.save(out)?;
        }
    }
    if let (Some(path), Some(fmt)) = (&args.dump, dump_fmt) {
        if args.voxels {
            write_voxels(&map, path, args.voxel_color.as_deref(), args.voxel_depth)?;
        } else {
            write_dump(&map, path, fmt, args.dump_free)?;
        }
    }
    let counts = map.counts();
    let res = map.params().grid.cell_size();
    let resolution = if map.params().grid.is_cubic() {
        format!("{}", res[0])
    } else {
        format!("{}x{}x{}", res[0], res[1], res[2])
    };
    let row = format!(
        "{},{},{},{},{},{},{},{:.6},{}",
        map.params().structure,
        resolution,
        scans,
        points,
        counts.total(),
        counts.occupied,
        counts.free,
        insert_secs,
        map.memory_bytes()
    );
    match &args.metrics {
        Some(path) => write_metrics(path, &row)?,
        None => {
            let mut out = std::io::stdout().lock();
            writeln!(out, "{METRICS_HEADER}\n{row}")?;
            out.flush()?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The finest-level cells, sorted by key (z, y, x), as CSV or binary PLY.
fn write_dump(map: &OccupancyMap, path: &Path, fmt: WriteFormat, free: bool) -> anyhow::Result<()> {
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
    let mut w = TableWriter::create(path, fmt, cols, Some(cells.len() as u64))?;
    for (k, l) in cells {
        let c = grid.center(k);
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
    w.finish()?;
    Ok(())
}

/// The occupied cells (or blocks at `depth`) as a PLY mesh of cubes, coloured by height or
/// probability.
fn write_voxels(
    map: &OccupancyMap,
    path: &Path,
    color: Option<&str>,
    depth: Option<u32>,
) -> anyhow::Result<()> {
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
    let mins: Vec<Point3> = blocks
        .iter()
        .map(|(k, _)| grid.center(*k) - 0.5 * rmap_geom::Vector3::from(size))
        .collect();
    let (zmin, zmax) =
        mins.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.z), b.max(p.z)));
    let by_probability = color == Some("probability");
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
    rmap_io::write_voxel_ply(path, &voxels)?;
    Ok(())
}

/// Write (or append to, when it has the same header) a metrics CSV, atomically.
fn write_metrics(path: &Path, row: &str) -> anyhow::Result<()> {
    let mut text = match std::fs::read_to_string(path) {
        Ok(old) if old.lines().next() == Some(METRICS_HEADER) => {
            let mut t = old;
            if !t.ends_with('\n') {
                t.push('\n');
            }
            t
        }
        _ => format!("{METRICS_HEADER}\n"),
    };
    text.push_str(row);
    text.push('\n');
    let mut f = AtomicFile::create(path)?;
    f.write_all(text.as_bytes()).with_context(|| path.display().to_string())?;
    f.commit()?;
    Ok(())
}
