//! `rmap query MAP`: ask an occupancy map about points, a box, a ray or a coarse level.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use rmap_geom::{Aabb3, CellKey, KEY_BITS, Point3, Vector3};
use rmap_io::Reader;
use rmap_map::{CellState, OccupancyMap, RayCast, probability};
use serde_json::json;

use super::common::{InputArgs, OutArg, parse_floats, parse_vec3};
use super::printer::{Field, Table, TableFormat};
use crate::usage;

/// Arguments of `rmap query`.
#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("what").required(true).multiple(true)
    .args(["at", "points", "box_", "ray", "depth"])))]
pub struct Args {
    /// The map file: `.rmap` (`rmap insert --out`), or OctoMap's `.bt`/`.ot`; `-` reads it
    /// from stdin.
    #[arg(value_name = "MAP")]
    pub map: PathBuf,
    /// Points `x,y,z` to look up (repeatable): state and probability of each one's cell.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub at: Vec<[f64; 3]>,
    /// A point-cloud file whose points to look up.
    #[arg(long, value_name = "FILE")]
    pub points: Option<PathBuf>,
    #[command(flatten)]
    pub input: InputArgs,
    /// A box `x0,y0,z0,x1,y1,z1`: the known cells inside it and the counts by state.
    #[arg(long = "box", value_name = "X0,Y0,Z0,X1,Y1,Z1", value_parser = parse_box, allow_hyphen_values = true)]
    pub box_: Option<Aabb3>,
    /// A ray `ox,oy,oz,dx,dy,dz`: the first occupied cell it hits (OctoMap's castRay).
    #[arg(long, value_name = "OX,OY,OZ,DX,DY,DZ", value_parser = parse_ray, allow_hyphen_values = true)]
    pub ray: Option<(Point3, Vector3)>,
    /// Ray only: stop after this many metres.
    #[arg(long, value_name = "METRES", requires = "ray")]
    pub max_range: Option<f64>,
    /// Ray only: pass through unknown cells (by default an unknown cell stops the ray).
    #[arg(long, requires = "ray")]
    pub ignore_unknown: bool,
    /// All occupied cells at octree depth D (0 = root … 21 = finest); blocks of
    /// 2^(21−D) cells per axis holding the maximum of their cells. Alone: the other
    /// questions (--at/--points, --box, --ray) combine, answered in that order.
    #[arg(long, value_name = "D", conflicts_with_all = ["at", "points", "box_", "ray"])]
    pub depth: Option<u32>,
    /// Output: CSV (a table a question, a blank line between) or JSON (a document a line).
    #[arg(long, value_enum, default_value_t = TableFormat::Csv)]
    pub format: TableFormat,
    #[command(flatten)]
    pub out: OutArg,
    /// For rectangle sets: grow every rectangle by this many metres first (the thesis's
    /// inflated obstacles, for collision checks with a robot's radius).
    #[arg(long, value_name = "METRES", default_value_t = 0.0)]
    pub inflate: f64,
}

fn parse_box(s: &str) -> Result<Aabb3, String> {
    let v = parse_floats(s, 6)?;
    let b = Aabb3::new(Point3::new(v[0], v[1], v[2]), Point3::new(v[3], v[4], v[5]));
    if b.is_empty() {
        return Err("the box's first corner must not exceed its second".into());
    }
    Ok(b)
}

fn parse_ray(s: &str) -> Result<(Point3, Vector3), String> {
    let v = parse_floats(s, 6)?;
    let d = Vector3::new(v[3], v[4], v[5]);
    if d.norm() == 0.0 {
        return Err("the ray's direction must not be zero".into());
    }
    Ok((Point3::new(v[0], v[1], v[2]), d))
}

fn state_fields(map: &OccupancyMap, l: Option<f32>) -> [Field; 3] {
    let state = Field::text(map.state(l).as_str());
    match l {
        Some(l) => [state, Field::F64(probability(l)), Field::F32(l)],
        None => [state, Field::Empty, Field::Empty],
    }
}

fn cell_row(map: &OccupancyMap, k: CellKey, l: Option<f32>) -> Vec<Field> {
    let c = map.world_center(k);
    let mut r = vec![Field::F64(c.x), Field::F64(c.y), Field::F64(c.z)];
    r.extend(state_fields(map, l));
    r
}

/// The columns of a cell's answer (`--at`, `--points`, `--box`).
const CELL_HEADER: [&str; 6] = ["x", "y", "z", "state", "probability", "log_odds"];

/// Run `rmap query`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    // A rectangle set (the CSV/JSON output of approximate3d / approximate-poly) is
    // answered through its own R-tree.
    if super::rect_query::is_rect_file(&args.map) {
        if args.ray.is_some() || args.depth.is_some() {
            usage!("--ray and --depth apply to occupancy maps, not to rectangle sets");
        }
        return super::rect_query::run_rect_query(super::rect_query::RectQuery {
            rects: &args.map,
            at: &args.at,
            points: args.points.as_deref(),
            input: &args.input,
            bbox: args.box_,
            inflate: args.inflate,
            format: args.format,
            out: &args.out,
        });
    }
    if args.inflate != 0.0 {
        usage!("--inflate applies to rectangle sets (.csv/.json), not to occupancy maps");
    }
    let stdin = std::path::Path::new("-");
    if args.map == stdin && args.points.as_deref() == Some(stdin) {
        usage!("MAP and --points both read stdin: name a file for one of them");
    }
    if let Some(d) = args.depth
        && d > KEY_BITS
    {
        usage!("--depth {d}: must be 0..={KEY_BITS}");
    }
    if let Some(r) = args.max_range
        && !(r.is_finite() && r > 0.0)
    {
        usage!("--max-range {r}: must be a positive finite number of metres");
    }
    // Opened (so checked) before the work.
    let mut out =
        args.out.open([Some(args.map.as_path()), args.points.as_deref()].into_iter().flatten())?;
    // `.rmap`, or OctoMap's `.bt`/`.ot` (as an octree).
    let map = super::convert::read_map_file(&args.map)?.into_map(rmap_map::Structure::Octree)?;
    // Each question asked gets its table, in this order: points, box, ray (or the depth).
    let mut tables = Vec::new();
    if !args.at.is_empty() || args.points.is_some() {
        let mut pts: Vec<Point3> = args.at.iter().map(|&p| Point3::from(p)).collect();
        // (scan, index within it) of each point read from --points, for error messages.
        let mut origin_of: Vec<(usize, usize)> = Vec::new();
        if let Some(path) = &args.points {
            let mut reader = Reader::from_path(path, &args.input.read_options())?;
            let mut chunk = rmap_io::Chunk::default();
            let mut per_scan = std::collections::BTreeMap::<usize, usize>::new();
            while reader.read_chunk(&mut chunk)? {
                let seen = per_scan.entry(chunk.scan).or_default();
                origin_of.extend((0..chunk.points.len()).map(|i| (chunk.scan, *seen + i)));
                *seen += chunk.points.len();
                pts.append(&mut chunk.points);
            }
            let warnings = reader.take_warnings();
            super::common::end_of_input(&reader, warnings)?;
        }
        let mut rows = Vec::with_capacity(pts.len());
        for (i, p) in pts.into_iter().enumerate() {
            let l = match map.log_odds_at(&p) {
                Ok(l) => l,
                Err(e) => {
                    let Some(&(scan, index)) = i.checked_sub(args.at.len()).map(|j| &origin_of[j])
                    else {
                        anyhow::bail!("--at {},{},{}: {e}", p.x, p.y, p.z);
                    };
                    let path = args.points.as_deref().unwrap_or(std::path::Path::new("-"));
                    let at = rmap_io::locate_point(path, &args.input.read_options(), scan, index)
                        .ok()
                        .flatten()
                        .map_or_else(|| format!(": scan {scan}, point {index}"), |l| l.to_string());
                    anyhow::bail!("{}{at}: query point: {e}", path.display());
                }
            };
            let mut r = vec![Field::F64(p.x), Field::F64(p.y), Field::F64(p.z)];
            r.extend(state_fields(&map, l));
            rows.push(r);
        }
        tables.push(Table { rows, ..Table::new(CELL_HEADER.to_vec()) });
    }
    if let Some(b) = &args.box_ {
        let cells = map.cells_in_box(b).context("--box")?;
        let (lo, hi) = (map.key(&b.min)?, map.key(&b.max)?);
        let total: u128 = (0..3).map(|a| (hi.axis(a) - lo.axis(a) + 1) as u128).product();
        let occupied = cells.iter().filter(|c| map.state(Some(c.1)) == CellState::Occupied).count();
        let free = cells.len() - occupied;
        let unknown = total - cells.len() as u128;
        let rows = cells.iter().map(|&(k, l)| cell_row(&map, k, Some(l))).collect();
        eprintln!("rmap: box: {occupied} occupied, {free} free, {unknown} unknown cells");
        let counts = json!({"occupied": occupied, "free": free, "unknown": u64::try_from(unknown).unwrap_or(u64::MAX)});
        tables.push(Table {
            rows,
            extra: vec![("counts", counts)],
            ..Table::new(CELL_HEADER.to_vec())
        });
    }
    if let Some((o, d)) = &args.ray {
        let hit = map.cast_ray(o, d, args.max_range, args.ignore_unknown).context("--ray")?;
        let header = vec!["hit", "x", "y", "z", "distance", "state", "probability", "log_odds"];
        let row = match hit {
            RayCast::Occupied(k, dist) | RayCast::Unknown(k, dist) => {
                let l = map.store().get(k);
                let c = map.world_center(k);
                let what =
                    if matches!(hit, RayCast::Occupied(..)) { "occupied" } else { "unknown" };
                let mut r = vec![
                    Field::text(what),
                    Field::F64(c.x),
                    Field::F64(c.y),
                    Field::F64(c.z),
                    Field::F64(dist),
                ];
                r.extend(state_fields(&map, l));
                r
            }
            RayCast::Nothing => {
                let mut r = vec![Field::text("none")];
                r.extend(std::iter::repeat_n(Field::Empty, 7));
                r
            }
        };
        tables.push(Table { rows: vec![row], ..Table::new(header) });
    }
    if let Some(depth) = args.depth {
        let level = KEY_BITS - depth;
        let grid = map.params().grid;
        let threshold = map.params().model.threshold_log();
        let rows = map
            .coarse_cells(level)
            .into_iter()
            .filter(|(_, l)| *l >= threshold)
            .map(|(k, l)| {
                // Centre (k + n/2)·size and edge n·size: the finest level's formulas.
                let n = (1u64 << level) as f64;
                let size = grid.cell_size();
                let c = map.world_block_center(k.min, level);
                let mut r: Vec<Field> = (0..3).map(|a| Field::F64(c[a])).collect();
                r.extend((0..3).map(|a| Field::F64(n * size[a])));
                r.extend([Field::F64(probability(l)), Field::F32(l)]);
                r
            })
            .collect();
        let header = vec!["x", "y", "z", "size_x", "size_y", "size_z", "probability", "log_odds"];
        tables.push(Table { rows, extra: vec![("depth", json!(depth))], ..Table::new(header) });
    }
    // CSV: the tables one after the other, a blank line between; JSON: a document a line.
    for (i, table) in tables.iter().enumerate() {
        if i > 0 && args.format == TableFormat::Csv {
            writeln!(out)?;
        }
        table.write(&mut out, args.format)?;
    }
    out.commit()?;
    // As in insert: the loaded map's memory goes back with the process, not block by block.
    std::mem::forget(map);
    Ok(ExitCode::SUCCESS)
}
