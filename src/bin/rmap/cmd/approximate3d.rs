//! `rmap approximate3d`: a registered cloud as axis-aligned cuboids (thesis §3.2, Fig. 3.5).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use rmap_approx::{Approx3dParams, RectSet, approximate3d, check_epsilon_omega};
use rmap_geom::{Aabb3, Point3};
use rmap_io::{AtomicFile, Chunk, CuboidRecord, ReadOptions, Reader, RectFormat};
use serde::Serialize;

use super::common::{InputArgs, PoseArgs, end_of_input};
use super::progress::{self, QuietArg};
use crate::usage;

/// Arguments of `rmap approximate3d`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Point-cloud files or scan folders, merged in the world frame through their poses.
    #[arg(required = true, value_name = "INPUT")]
    pub inputs: Vec<PathBuf>,
    #[command(flatten)]
    pub input: InputArgs,
    #[command(flatten)]
    pub poses: PoseArgs,
    /// Approximation threshold ε in [0, 1): β = initial density / (1 − ε); higher is finer.
    #[arg(long, default_value_t = 0.98, allow_negative_numbers = true)]
    pub epsilon: f64,
    /// Minimum volume ω in m³: smaller boxes are stored whatever their density.
    #[arg(long, default_value_t = 1e-9, allow_negative_numbers = true)]
    pub omega: f64,
    /// Write the cuboids here: `.csv` (min_x,min_y,min_z,max_x,max_y,max_z,points),
    /// `.json`, or `.ply` (a box mesh); `-` writes CSV to stdout.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Write the undefined points here: `.csv` (x,y,z) or `.ply`.
    #[arg(long, value_name = "FILE")]
    pub undefined: Option<PathBuf>,
    /// The summary on stdout: aligned text or one JSON object.
    #[arg(long, value_enum, default_value_t = SummaryFormat::Text)]
    pub format: SummaryFormat,
    /// Run on one thread (the output is the same either way).
    #[arg(long)]
    pub sequential: bool,
    #[command(flatten)]
    pub quiet: QuietArg,
}

/// How a summary is printed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SummaryFormat {
    /// `key value` lines.
    Text,
    /// One JSON object.
    Json,
}

/// The file format of an output path, or a usage error.
pub(crate) fn output_format(
    path: &Path,
    flag: &str,
    allow_json: bool,
) -> anyhow::Result<RectFormat> {
    if path == Path::new("-") {
        return Ok(RectFormat::Csv);
    }
    match RectFormat::from_path(path) {
        Some(RectFormat::Json) if !allow_json => {
            usage!("{flag} {}: points are written as .csv or .ply", path.display())
        }
        Some(f) => Ok(f),
        None => usage!("{flag} {}: unknown extension (use .csv, .json or .ply)", path.display()),
    }
}

/// Read and merge every input's points (world frame), with a spinner unless `quiet`.
pub(crate) fn read_points(
    inputs: &[PathBuf],
    input: &InputArgs,
    quiet: bool,
) -> anyhow::Result<Vec<Point3>> {
    read_points_with(inputs, &vec![input.read_options(); inputs.len()], quiet)
}

/// [`read_points`] with each input's own options (`--poses` gives each its share).
fn read_points_with(
    inputs: &[PathBuf],
    opts: &[ReadOptions],
    quiet: bool,
) -> anyhow::Result<Vec<Point3>> {
    let mut points = Vec::new();
    let mut chunk = Chunk::default();
    let spinner = progress::spinner("reading", quiet);
    for (path, opts) in inputs.iter().zip(opts) {
        let mut reader = Reader::from_path(path, opts)?;
        while reader.read_chunk(&mut chunk)? {
            points.extend_from_slice(&chunk.points);
            progress::points_read(&spinner, points.len() as u64);
        }
        let warnings = reader.take_warnings();
        spinner.suspend(|| end_of_input(&reader, warnings))?;
    }
    spinner.finish_and_clear();
    Ok(points)
}

/// Write one output opened before (see `Outputs`) with `write`; a file appears only at
/// the commit.
pub(crate) fn write_output(
    file: Option<AtomicFile>,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> anyhow::Result<Option<AtomicFile>> {
    let Some(mut file) = file else { return Ok(None) };
    write(&mut file).map_err(|e| rmap_io::Error::io(file.name(), e))?;
    Ok(Some(file))
}

#[derive(Debug, Serialize)]
struct Summary {
    inputs: Vec<String>,
    points: usize,
    epsilon: f64,
    omega: f64,
    initial_density: Option<f64>,
    beta: Option<f64>,
    rectangles: usize,
    undefined: usize,
    undefined_percent: f64,
    covered_volume_m3: f64,
    bbox_volume_m3: f64,
    time_s: f64,
    rtree_bytes: usize,
}

/// Print `key value` lines, keys padded to one width.
pub(crate) fn print_text(out: &mut dyn Write, value: &serde_json::Value) -> std::io::Result<()> {
    if let serde_json::Value::Object(map) = value {
        let width = map.keys().map(String::len).max().unwrap_or(0);
        for (k, v) in map {
            let shown = match v {
                serde_json::Value::String(s) => s.clone(),
                serde_json::Value::Array(a) => a
                    .iter()
                    .map(|x| x.as_str().map_or_else(|| x.to_string(), str::to_owned))
                    .collect::<Vec<_>>()
                    .join(" "),
                serde_json::Value::Null => "-".to_owned(),
                other => other.to_string(),
            };
            writeln!(out, "{k:width$} {shown}")?;
        }
    }
    Ok(())
}

/// Print a summary on stdout (or stderr when stdout carries the rectangles).
pub(crate) fn print_summary(
    summary: &impl Serialize,
    format: SummaryFormat,
    to_stderr: bool,
) -> anyhow::Result<()> {
    let value = serde_json::to_value(summary)?;
    let mut buf = Vec::new();
    match format {
        SummaryFormat::Json => writeln!(buf, "{value}")?,
        SummaryFormat::Text => print_text(&mut buf, &value)?,
    }
    if to_stderr {
        std::io::stderr().write_all(&buf)?;
    } else {
        let mut out = super::outputs::stdout();
        out.write_all(&buf)?;
        out.commit()?;
    }
    Ok(())
}

/// Run `rmap approximate3d`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if let Err(e) = check_epsilon_omega(args.epsilon, args.omega) {
        usage!("{e}");
    }
    let out_format = args.out.as_deref().map(|p| output_format(p, "--out", true)).transpose()?;
    let undef_format =
        args.undefined.as_deref().map(|p| output_format(p, "--undefined", false)).transpose()?;
    // Opened (so checked) before the work, committed together after it.
    let mut outputs = super::outputs::Outputs::default();
    let rect_file = outputs.open_opt("--out", args.out.as_deref())?;
    let undef_file = outputs.open_opt("--undefined", args.undefined.as_deref())?;

    let read_opts = args.poses.read_options(&args.inputs, args.input.read_options())?;
    let points = read_points_with(&args.inputs, &read_opts, args.quiet.quiet)?;
    let names: Vec<String> = args.inputs.iter().map(|p| p.display().to_string()).collect();
    if points.is_empty() {
        anyhow::bail!("{}: the point cloud is empty (no finite point)", names.join(", "));
    }
    let params =
        Approx3dParams { epsilon: args.epsilon, omega: args.omega, parallel: !args.sequential };
    let start = Instant::now();
    let spinner = progress::spinner("approximate", args.quiet.quiet);
    progress::points_read(&spinner, points.len() as u64);
    let approx = approximate3d(&points, &params);
    spinner.finish_and_clear();
    let approx = approx?;
    let time_s = start.elapsed().as_secs_f64();
    let set = RectSet::new(approx.cuboids.iter().map(|c| c.bounds).collect());

    // Both files are written before either appears.
    let rect_file = match out_format {
        Some(f) => {
            let records: Vec<CuboidRecord> = approx
                .cuboids
                .iter()
                .map(|c| CuboidRecord { bounds: c.bounds, points: c.points })
                .collect();
            write_output(rect_file, |w| rmap_io::write_cuboids(w, &records, f))?
        }
        None => None,
    };
    let undef_file = match undef_format {
        Some(f) => {
            write_output(undef_file, |w| rmap_io::write_undefined_points(w, &approx.undefined, f))?
        }
        None => None,
    };
    super::outputs::commit_all([rect_file, undef_file])?;

    let finite = |x: f64| x.is_finite().then_some(x);
    let summary = Summary {
        inputs: names,
        points: points.len(),
        epsilon: args.epsilon,
        omega: args.omega,
        initial_density: finite(approx.initial_density),
        beta: finite(approx.beta),
        rectangles: approx.cuboids.len(),
        undefined: approx.undefined.len(),
        undefined_percent: 100.0 * approx.undefined_fraction(),
        covered_volume_m3: approx.covered_volume(),
        bbox_volume_m3: Aabb3::from_points(points.iter()).volume(),
        time_s,
        rtree_bytes: set.memory_bytes(),
    };
    let to_stderr =
        [&args.out, &args.undefined].iter().any(|p| p.as_deref() == Some(Path::new("-")));
    print_summary(&summary, args.format, to_stderr)?;
    Ok(ExitCode::SUCCESS)
}
