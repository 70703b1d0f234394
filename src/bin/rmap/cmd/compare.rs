//! `rmap compare`: the thesis's experiments (§2.3, §3.1, §3.2) in one command.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use rmap_eval::{
    ApproxSweep, CompareOutput, ComparePlan, CompareWorkload, Integration, MapFactory, Progress,
    Structure, SubjectFactory, Summary,
};
use rmap_map::RTreeBuild;

use super::common::PoseArgs;
use super::simulate::UrbanArgs;
use crate::usage;

/// Arguments of `rmap compare`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Real inputs (files or scan folders rmap reads): adds the `real` workload, measured
    /// per file and in total.
    pub inputs: Vec<PathBuf>,
    /// Poses for the real inputs' scans (see `rmap insert --help`).
    #[command(flatten)]
    pub poses: PoseArgs,
    /// Workloads to run, comma-separated: urban, random, real [default: urban,random; real
    /// alone when inputs are given].
    #[arg(long, value_delimiter = ',')]
    pub workload: Vec<String>,
    /// Structures, comma-separated [default: octree,hash,kdtree,rtree (+octomap with the peer)].
    #[arg(long, value_delimiter = ',')]
    pub structures: Vec<String>,
    /// Cell sizes (m) for the urban and real workloads, comma-separated [default: 0.25,0.5,1;
    /// --full: 0.2,0.5,1].
    #[arg(long, value_delimiter = ',')]
    pub res: Vec<f64>,
    /// Random workload: numbers of points [default: 10000,30000,100000; --full: the thesis's
    /// 30k,70k,100k,300k,500k].
    #[arg(long, value_delimiter = ',')]
    pub points: Vec<usize>,
    /// Random workload: cube half-sizes (m) [default: 150; --full: 1000,150].
    #[arg(long, value_delimiter = ',')]
    pub cube: Vec<f64>,
    /// Random workload: cell sizes (m) [default: 0.1].
    #[arg(long, value_delimiter = ',')]
    pub random_res: Vec<f64>,
    /// approximate3d thresholds ε, comma-separated [default: 0.5,0.8,0.9,0.95,0.98,0.99].
    #[arg(long, value_delimiter = ',')]
    pub epsilon: Vec<f64>,
    /// approximate3d ω (m³).
    #[arg(long, default_value_t = 1e-9)]
    pub omega: f64,
    /// Skip approximate3d.
    #[arg(long)]
    pub no_approx: bool,
    /// Insert endpoints only (no rays). The thesis's §2.3 casts rays; this is for comparing
    /// the structures on the same cells without free space.
    #[arg(long)]
    pub no_rays: bool,
    /// Rays longer than this clear space up to it and add no hit (m).
    #[arg(long)]
    pub max_range: Option<f64>,
    /// Free space: `full` (OctoMap's: every cell a ray crosses is updated, created when
    /// unknown) or `dynamic` (RMAP's, thesis §3.1: rays lower only cells points fell into),
    /// for every structure, as `rmap insert --free-space` [default: full].
    #[arg(long, value_name = "full|dynamic")]
    pub free_space: Option<rmap_map::FreeSpace>,
    /// R-tree only: cuboids on the grid or centred on their points (thesis §3.1), as `rmap
    /// insert --rtree-anchor` [default: grid].
    #[arg(long, value_name = "grid|point")]
    pub rtree_anchor: Option<rmap_map::RTreeAnchor>,
    /// The sensor model (OctoMap's by default; `--clamp 0.05,0.95` is the thesis's).
    #[command(flatten)]
    pub model: super::common::SensorModelArgs,
    /// How the R-tree takes in new cuboids: `bulk` (packed, the default) or `incremental` (one
    /// at a time with rstar's R* insertion, the thesis's Fig. 3.3).
    #[arg(long, value_name = "bulk|incremental", default_value_t = RTreeBuild::Bulk)]
    pub rtree_build: RTreeBuild,
    /// Repeats per measurement (median, min and max are reported).
    #[arg(long, default_value_t = 3)]
    pub repeat: u32,
    /// Output folder.
    #[arg(long, short, default_value = "rmap-out")]
    pub out: PathBuf,
    /// The thesis's random grid and a 40-scan block city at 0.2,0.5,1 m, 3 repeats (about 7
    /// minutes of CPU; see docs/GUIDE.md for its size).
    #[arg(long)]
    pub full: bool,
    /// Skip the plots.
    #[arg(long)]
    pub no_plots: bool,
    /// Run every figure of the thesis's chapters 2–4 (Figs 2.7–2.12, 3.3–3.14, 4.2–4.12)
    /// with its parameters, each with the thesis's claim, rmap's measurement and a verdict
    /// in report.md (minutes; --quick: seconds; --full: the thesis's whole sweeps).
    #[arg(long)]
    pub thesis: bool,
    /// Run these figures only, comma-separated (e.g. fig2.7,fig3.8,fig4.4).
    #[arg(long, value_delimiter = ',', value_name = "FIG")]
    pub experiment: Vec<String>,
    /// With --thesis/--experiment: small sweeps (seconds per figure), for a first look and tests.
    #[arg(long)]
    pub quick: bool,
    /// With --thesis/--experiment: the data folder [default: $RMAP_DATA, else ../shared/data].
    #[arg(long, value_name = "DIR")]
    pub data: Option<PathBuf>,
    #[command(flatten)]
    pub urban: UrbanArgs,
    /// Per-scan CSVs of `rmap insert --metrics-per-scan` (comma-separated): plotted as
    /// plots/per_scan.svg, one line per file named by its stem. Alone (no inputs, no
    /// --workload), only this plot is drawn.
    #[arg(long, value_delimiter = ',', value_name = "CSV,...")]
    pub per_scan: Vec<PathBuf>,
    #[command(flatten)]
    pub quiet: super::progress::QuietArg,
}

/// Run the experiments and write results.csv, summary.json, plots and report.md.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let started = Instant::now();
    if args.repeat == 0 || args.repeat > 100 {
        usage!("--repeat must be 1..=100, got {}", args.repeat);
    }
    if args.thesis || !args.experiment.is_empty() {
        return run_thesis(&args, started);
    }
    if args.quick || args.data.is_some() {
        usage!("--quick and --data go with --thesis or --experiment");
    }
    let per_scan_only = !args.per_scan.is_empty() && args.inputs.is_empty();
    let workloads: Vec<CompareWorkload> = if args.workload.is_empty() {
        if per_scan_only {
            Vec::new()
        } else if args.inputs.is_empty() {
            vec![CompareWorkload::Urban, CompareWorkload::Random]
        } else {
            vec![CompareWorkload::Real]
        }
    } else {
        let mut v = Vec::new();
        for w in &args.workload {
            match w.parse() {
                Ok(w) => v.push(w),
                Err(e) => usage!("--workload {w:?}: {e}"),
            }
        }
        v
    };
    let real = workloads.contains(&CompareWorkload::Real);
    if real && args.inputs.is_empty() {
        usage!("the real workload needs inputs: rmap compare FILE... --workload real");
    }
    if args.poses.poses.is_some() && !real {
        usage!("--poses places the real workload's scans: add --workload real");
    }
    // Read and paired before the output folder is made: a bad poses file writes nothing.
    let read_options = args.poses.read_options(&args.inputs, rmap_io::ReadOptions::default())?;
    // Read (so checked) before the measurements, drawn with the other plots.
    let per_scan_runs =
        args.per_scan.iter().map(|f| rmap_eval::read_per_scan(f)).collect::<Result<Vec<_>, _>>()?;
    let factory = map_factory(&args)?;
    let mut plan = ComparePlan::new(args.full, &factory)?;
    plan.workloads = workloads;
    if !args.structures.is_empty() {
        let known = factory.structures();
        plan.structures.clear();
        for s in &args.structures {
            let parsed = s.parse::<Structure>().ok();
            if let Some(why) = parsed.and_then(|p| factory.unavailable(p)) {
                usage!("--structures {s}: {why}");
            }
            match parsed.filter(|p| known.contains(p)) {
                Some(p) => plan.structures.push(p),
                None => usage!(
                    "--structures {s:?}: expected one of {}",
                    known.iter().map(|k| k.name()).collect::<Vec<_>>().join(", ")
                ),
            }
        }
    }
    override_with(&mut plan.resolutions, &args.res);
    override_with(&mut plan.random.resolutions, &args.random_res);
    override_with(&mut plan.random.points, &args.points);
    override_with(&mut plan.random.cubes, &args.cube);
    let mut epsilons = plan.approx.take().map(|a| a.epsilons).unwrap_or_default();
    override_with(&mut epsilons, &args.epsilon);
    for &r in plan.resolutions.iter().chain(&plan.random.resolutions) {
        if !(r.is_finite() && r > 0.0) {
            usage!("resolutions must be > 0, got {r}");
        }
    }
    for &e in &epsilons {
        if !(0.0..1.0).contains(&e) {
            usage!("--epsilon {e}: ε must lie in [0, 1)");
        }
    }
    for &c in &plan.random.cubes {
        if !(c.is_finite() && c > 0.0) {
            usage!("--cube {c}: must be > 0");
        }
    }
    plan.approx = (!args.no_approx).then_some(ApproxSweep { epsilons, omega: args.omega });
    plan.urban = args.urban.spec(plan.urban)?;
    plan.inputs = args.inputs.clone();
    plan.read_options = read_options;
    plan.repeat = args.repeat;
    let seed = plan.urban.seed;
    let mut parameters = plan.parameters(&factory);

    let mut output = CompareOutput::create(&args.out, &plan.inputs)?;
    let mut progress: Box<dyn Progress> = Box::new(super::progress::Stages::new(args.quiet.quiet));
    let measured = plan.measure(&factory, progress.as_mut(), &mut parameters, &mut output);
    drop(progress);
    if let Err(e) = measured {
        return Err(output.stopped(e).into());
    }
    let series = rmap_eval::series(output.rows());
    let mut plots = Vec::new();
    if !args.no_plots {
        if rmap_eval::plots_available() {
            let dir = output.plot_dir()?;
            plots = rmap_eval::draw_figures(&dir, &series)?
                .into_iter()
                .map(|(title, file)| (title, format!("plots/{file}")))
                .collect();
            if let Some(p) = per_scan_plot(&dir, &per_scan_runs)? {
                plots.push(p);
            }
        } else {
            eprintln!("rmap compare: no TrueType font found (set RMAP_FONT): plots skipped");
        }
    }
    let rows = output.rows().len();
    let summary = Summary {
        version: env!("CARGO_PKG_VERSION"),
        machine: rmap_eval::Machine::detect(),
        seed,
        repeat: args.repeat,
        parameters,
        heap_counted: rmap_map::CountingAlloc::is_active(),
        wall_s: started.elapsed().as_secs_f64(),
        series,
    };
    output.finish(&summary, &plots)?;
    if args.quiet.quiet {
        return Ok(ExitCode::SUCCESS);
    }
    eprintln!(
        "rmap compare: {} rows, {} plots in {} ({:.1} s)",
        rows,
        plots.len(),
        args.out.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(ExitCode::SUCCESS)
}

/// The per-scan figure of the `--per-scan` runs, as a (title, file) pair for the report.
fn per_scan_plot(
    dir: &std::path::Path,
    runs: &[rmap_eval::PerScanRun],
) -> anyhow::Result<Option<(String, String)>> {
    if runs.is_empty() {
        return Ok(None);
    }
    let file = rmap_eval::draw_per_scan(dir, runs)?;
    Ok(Some(("Per-scan insertion over a drive".to_owned(), format!("plots/{file}"))))
}

/// The structures' factory the flags describe: the sensor model (OctoMap's, changed by the
/// model flags), rays, range, free space, the R-tree's anchor and build.
fn map_factory(args: &Args) -> anyhow::Result<MapFactory> {
    let model = args.model.apply(rmap_map::SensorModel::octomap())?;
    Ok(MapFactory {
        integration: Integration {
            rays: !args.no_rays,
            max_range: args.max_range,
            model,
            free_space: args.free_space.unwrap_or_default(),
            rtree_anchor: args.rtree_anchor.unwrap_or_default(),
        },
        rtree_build: args.rtree_build,
    })
}

/// A list flag replaces the plan's default when given.
fn override_with<T: Clone>(default: &mut Vec<T>, given: &[T]) {
    if !given.is_empty() {
        *default = given.to_vec();
    }
}

/// `--thesis` / `--experiment`: the figures of rmap_eval's plan, report.md rewritten after each.
fn run_thesis(args: &Args, started: Instant) -> anyhow::Result<ExitCode> {
    use rmap_eval::{Scale, thesis_plan};
    if args.quick && args.full {
        usage!("--quick and --full exclude each other");
    }
    // The plan fixes workloads and sweeps: flags that would change them are refused, not ignored.
    let plan_flags = [
        ("--workload", !args.workload.is_empty()),
        ("--structures", !args.structures.is_empty()),
        ("--res", !args.res.is_empty()),
        ("--points", !args.points.is_empty()),
        ("--cube", !args.cube.is_empty()),
        ("--random-res", !args.random_res.is_empty()),
        ("--epsilon", !args.epsilon.is_empty()),
        ("inputs", !args.inputs.is_empty()),
    ];
    if let Some((flag, _)) = plan_flags.iter().find(|(_, given)| *given) {
        usage!(
            "{flag} does not go with --thesis/--experiment: the figures fix their own workloads and sweeps"
        );
    }
    let scale = if args.quick {
        Scale::Quick
    } else if args.full {
        Scale::Full
    } else {
        Scale::Default
    };
    let all = thesis_plan(scale);
    let experiments: Vec<_> = if args.experiment.is_empty() {
        all
    } else {
        let mut chosen = Vec::new();
        for id in &args.experiment {
            let id = id.trim().to_ascii_lowercase();
            let id = if id.starts_with("fig") { id } else { format!("fig{id}") };
            match all.iter().find(|e| e.id == id) {
                Some(e) if !chosen.iter().any(|c: &rmap_eval::Experiment| c.id == e.id) => {
                    chosen.push(e.clone())
                }
                Some(_) => {}
                None => usage!(
                    "--experiment {id:?}: expected one of {}",
                    all.iter().map(|e| e.id).collect::<Vec<_>>().join(", ")
                ),
            }
        }
        chosen
    };
    let data_root = match &args.data {
        Some(d) => d.clone(),
        None => std::env::var_os("RMAP_DATA")
            .map_or_else(|| PathBuf::from("../shared/data"), PathBuf::from),
    };
    let factory = map_factory(args)?;
    let command: Vec<String> = std::env::args().collect();
    let run = rmap_eval::ThesisRun {
        data_root,
        out: args.out.clone(),
        repeat: args.repeat,
        seed: args.urban.seed.unwrap_or(1),
        factory,
        plots: !args.no_plots,
        command: command.join(" "),
    };
    let mut progress: Box<dyn Progress> = Box::new(super::progress::Stages::new(args.quiet.quiet));
    let finished = rmap_eval::run_thesis(&run, &experiments, progress.as_mut())?;
    drop(progress);
    let failed: Vec<String> = finished
        .iter()
        .filter_map(|f| f.error.as_ref().map(|e| format!("{}: {e}", f.id)))
        .collect();
    let count = |v: rmap_eval::Verdict| finished.iter().filter(|f| f.verdict == v).count();
    eprintln!(
        "rmap compare: {} figures in {}: {} agree, {} differ, {} not checked, {} not measured ({:.1} s)",
        finished.len(),
        args.out.join("report.md").display(),
        count(rmap_eval::Verdict::Agrees),
        count(rmap_eval::Verdict::Differs),
        count(rmap_eval::Verdict::NotChecked),
        failed.len(),
        started.elapsed().as_secs_f64()
    );
    if failed.is_empty() {
        Ok(ExitCode::SUCCESS)
    } else {
        for f in &failed {
            eprintln!("rmap: {f}");
        }
        Ok(ExitCode::from(1))
    }
}
