//! `rmap compare`: the thesis's experiments (§2.3, §3.1, §3.2) in one command.

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use rmap_eval::{
    ApproxPlan, Integration, MapFactory, OccupancyPlan, Progress, RmapApproximator, Silent,
    SubjectFactory, Summary, UrbanSpec, Workload, measure_approx, measure_occupancy,
    random_workload, real_workload, urban_workload,
};

use super::simulate::UrbanArgs;
use crate::usage;

/// Arguments of `rmap compare`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Real inputs (files or scan folders rmap reads): adds the `real` workload, measured
    /// per file and in total.
    pub inputs: Vec<PathBuf>,
    /// Workloads to run, comma-separated: urban, random, real [default: urban,random; real
    /// alone when inputs are given].
    #[arg(long, value_delimiter = ',')]
    pub workload: Vec<String>,
    /// Structures, comma-separated [default: octree,hash,kdtree,rtree (+octomap with the peer)].
    #[arg(long, value_delimiter = ',')]
    pub structures: Vec<String>,
    /// Cell sizes (m) for the urban and real workloads, comma-separated [default: 0.25,0.5;
    /// --full: 0.05,0.1,0.2,0.5].
    #[arg(long, value_delimiter = ',')]
    pub res: Vec<f64>,
    /// Random workload: numbers of points [default: 30000,100000; --full: the thesis's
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
    /// The thesis's clamping 0.05,0.95 instead of OctoMap's 0.1192,0.971.
    #[arg(long, value_name = "MIN,MAX")]
    pub clamp: Option<String>,
    /// Repeats per measurement (median, min and max are reported).
    #[arg(long, default_value_t = 3)]
    pub repeat: u32,
    /// Output folder.
    #[arg(long, short, default_value = "rmap-out")]
    pub out: PathBuf,
    /// The thesis's whole grid (long: minutes to hours).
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
}

/// Progress on stderr through indicatif, only when stderr is a terminal.
struct Bar {
    bar: Option<indicatif::ProgressBar>,
}

impl Progress for Bar {
    fn stage(&mut self, name: &str, units: u64) {
        if let Some(b) = self.bar.take() {
            b.finish_and_clear();
        }
        let b = indicatif::ProgressBar::new(units);
        if let Ok(style) =
            indicatif::ProgressStyle::with_template("{prefix:>24} [{bar:30}] {pos}/{len} {elapsed}")
        {
            b.set_style(style.progress_chars("=> "));
        }
        b.set_prefix(name.to_owned());
        self.bar = Some(b);
    }
    fn tick(&mut self) {
        if let Some(b) = &self.bar {
            b.inc(1);
        }
    }
}

impl Drop for Bar {
    fn drop(&mut self) {
        if let Some(b) = self.bar.take() {
            b.finish_and_clear();
        }
    }
}

/// The default urban workload of `compare`: one street, a light sensor, a few scans.
fn small_urban() -> anyhow::Result<UrbanSpec> {
    let mut s = UrbanSpec::preset("street")?;
    s.lidar.beams = 16;
    s.lidar.step = 1.0;
    s.lidar.max_range = 40.0;
    s.drive.spacing = 8.0;
    s.drive.max_scans = Some(6);
    Ok(s)
}

fn or_default<T: Clone>(given: &[T], default: &[T]) -> Vec<T> {
    if given.is_empty() { default.to_vec() } else { given.to_vec() }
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
    let workloads = if args.workload.is_empty() {
        if args.inputs.is_empty() {
            vec!["urban".to_owned(), "random".to_owned()]
        } else {
            vec!["real".to_owned()]
        }
    } else {
        args.workload.clone()
    };
    for w in &workloads {
        if !["urban", "random", "real"].contains(&w.as_str()) {
            usage!("--workload {w:?}: expected urban, random or real");
        }
    }
    if workloads.iter().any(|w| w == "real") && args.inputs.is_empty() {
        usage!("the real workload needs inputs: rmap compare FILE... --workload real");
    }
    let model = sensor_model(&args)?;
    let factory = MapFactory {
        integration: Integration { rays: !args.no_rays, max_range: args.max_range, model },
    };
    let known = factory.structures();
    let structures = or_default(&args.structures, &known);
    for s in &structures {
        if !known.contains(s) {
            usage!("--structures {s:?}: expected one of {}", known.join(", "));
        }
    }
    let full = args.full;
    let res = or_default(&args.res, if full { &[0.05, 0.1, 0.2, 0.5] } else { &[0.25, 0.5] });
    let random_res = or_default(&args.random_res, &[0.1]);
    let points = or_default(
        &args.points,
        if full { &[30_000, 70_000, 100_000, 300_000, 500_000] } else { &[30_000, 100_000] },
    );
    let cubes = or_default(&args.cube, if full { &[1000.0, 150.0] } else { &[150.0] });
    let epsilons = or_default(&args.epsilon, &[0.5, 0.8, 0.9, 0.95, 0.98, 0.99]);
    for &r in res.iter().chain(&random_res) {
        if !(r.is_finite() && r > 0.0) {
            usage!("resolutions must be > 0, got {r}");
        }
    }
    for &e in &epsilons {
        if !(0.0..1.0).contains(&e) {
            usage!("--epsilon {e}: ε must lie in [0, 1)");
        }
    }
    for &c in &cubes {
        if !(c.is_finite() && c > 0.0) {
            usage!("--cube {c}: must be > 0");
        }
    }
    let base = if full {
        let mut s = UrbanSpec::preset("block")?;
        s.drive.max_scans = Some(40);
        s
    } else {
        small_urban()?
    };
    let spec = args.urban.spec(base)?;
    let seed = spec.seed;

    let mut parameters: BTreeMap<String, String> = BTreeMap::new();
    parameters.insert("workloads".into(), workloads.join(","));
    parameters.insert("structures".into(), structures.join(","));
    parameters.insert(
        "integration".into(),
        if args.no_rays {
            "endpoints only".into()
        } else {
            "rays from the sensor origin where the input gives one (endpoints only for the random workload and for real inputs without a known origin)".into()
        },
    );
    parameters
        .insert("max_range".into(), args.max_range.map_or("none".into(), |r| format!("{r} m")));
    parameters.insert(
        "sensor_model".into(),
        format!(
            "p_hit {} p_miss {} clamp {}..{} occupied ≥ {}",
            model.p_hit, model.p_miss, model.clamp_min, model.clamp_max, model.occupied_threshold
        ),
    );
    parameters.insert("full".into(), full.to_string());

    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut progress: Box<dyn Progress> = if std::io::stderr().is_terminal() {
        Box::new(Bar { bar: None })
    } else {
        Box::new(Silent)
    };
    let mut rows = Vec::new();
    let mut approx_clouds: Vec<Workload> = Vec::new();

    for w in &workloads {
        match w.as_str() {
            "urban" => {
                parameters.insert("urban".into(), spec.describe());
                parameters.insert("urban_resolutions".into(), join(&res));
                let wl = urban_workload(&spec)?;
                let plan = OccupancyPlan {
                    workload: wl.clone(),
                    extent: None,
                    resolutions: res.clone(),
                    structures: structures.clone(),
                };
                measure_occupancy(&plan, &factory, args.repeat, progress.as_mut(), &mut rows)?;
                approx_clouds.push(wl);
            }
            "random" => {
                parameters.insert(
                    "random".into(),
                    format!("points {} in cubes ±{} m, seed {seed}", join(&points), join(&cubes)),
                );
                parameters.insert("random_resolutions".into(), join(&random_res));
                for &cube in &cubes {
                    for &n in &points {
                        let wl = random_workload(n, cube, seed)?;
                        let plan = OccupancyPlan {
                            workload: wl,
                            extent: Some(cube),
                            resolutions: random_res.clone(),
                            structures: structures.clone(),
                        };
                        measure_occupancy(
                            &plan,
                            &factory,
                            args.repeat,
                            progress.as_mut(),
                            &mut rows,
                        )?;
                    }
                }
                if full {
                    // Fig. 2.9: the octree against resolution at 500k points in ±1000 m;
                    // Fig. 3.3: the R-tree against the octree at 20 cm.
                    let wl = random_workload(500_000, 1000.0, seed)?;
                    let plan = OccupancyPlan {
                        workload: wl,
                        extent: Some(1000.0),
                        resolutions: vec![0.05, 0.2, 0.5, 1.0],
                        structures: vec!["octree".into()],
                    };
                    measure_occupancy(&plan, &factory, args.repeat, progress.as_mut(), &mut rows)?;
                    for n in [30_000, 70_000, 100_000, 300_000] {
                        let wl = random_workload(n, 1000.0, seed)?;
                        let plan = OccupancyPlan {
                            workload: wl,
                            extent: Some(1000.0),
                            resolutions: vec![0.2],
                            structures: vec!["octree".into(), "rtree".into()],
                        };
                        measure_occupancy(
                            &plan,
                            &factory,
                            args.repeat,
                            progress.as_mut(),
                            &mut rows,
                        )?;
                    }
                }
            }
            _ => {
                parameters.insert(
                    "real".into(),
                    args.inputs
                        .iter()
                        .map(|p| p.display().to_string())
                        .collect::<Vec<_>>()
                        .join(" "),
                );
                parameters.insert("real_resolutions".into(), join(&res));
                let wl = real_workload(&args.inputs)?;
                let plan = OccupancyPlan {
                    workload: wl.clone(),
                    extent: None,
                    resolutions: res.clone(),
                    structures: structures.clone(),
                };
                measure_occupancy(&plan, &factory, args.repeat, progress.as_mut(), &mut rows)?;
                approx_clouds.push(wl);
            }
        }
    }
    if !args.no_approx {
        parameters.insert("approx3d".into(), format!("ε {} ω {} m³, beside an rtree occupancy grid of the same points (endpoints) at {} m", join(&epsilons), args.omega, res[0]));
        for wl in approx_clouds {
            let plan = ApproxPlan {
                workload: wl,
                epsilons: epsilons.clone(),
                omega: args.omega,
                grid: Some(("rtree".into(), res[0])),
            };
            measure_approx(
                &plan,
                &RmapApproximator::default(),
                &factory,
                args.repeat,
                progress.as_mut(),
                &mut rows,
            )?;
        }
    }
    drop(progress);

    // results.csv, summary.json and report.md appear together (the plots, drawn between,
    // each appear whole on their own).
    let results = rmap_eval::stage_results_csv(&args.out.join("results.csv"), &rows)?;
    let series = rmap_eval::series(&rows);
    let mut plots = Vec::new();
    if !args.no_plots {
        if rmap_eval::plots_available() {
            let dir = args.out.join("plots");
            std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
            plots = rmap_eval::draw_figures(&dir, &series)?
                .into_iter()
                .map(|(title, file)| (title, format!("plots/{file}")))
                .collect();
        } else {
            eprintln!("rmap compare: no TrueType font found (set RMAP_FONT): plots skipped");
        }
    }
    let summary = Summary {
        version: env!("CARGO_PKG_VERSION"),
        machine: rmap_eval::Machine::detect(),
        seed,
        repeat: args.repeat,
        parameters,
        heap_counted: rmap_eval::CountingAlloc::is_active(),
        wall_s: started.elapsed().as_secs_f64(),
        series,
    };
    let summary_file = rmap_eval::stage_summary(&args.out.join("summary.json"), &summary)?;
    let report = rmap_eval::stage_report(&args.out.join("report.md"), &summary, &plots)?;
    rmap_io::commit_all([results, summary_file, report])?;
    eprintln!(
        "rmap compare: {} rows, {} plots in {} ({:.1} s)",
        rows.len(),
        plots.len(),
        args.out.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(ExitCode::SUCCESS)
}

/// The sensor model: OctoMap's, or the clamping `--clamp` gives.
fn sensor_model(args: &Args) -> anyhow::Result<rmap_map::SensorModel> {
    let mut model = rmap_map::SensorModel::octomap();
    if let Some(c) = &args.clamp {
        let parsed = c
            .split_once(',')
            .and_then(|(a, b)| Some((a.trim().parse().ok()?, b.trim().parse().ok()?)));
        let Some((lo, hi)) = parsed else { usage!("--clamp {c:?}: expected MIN,MAX") };
        model.clamp_min = lo;
        model.clamp_max = hi;
        if let Err(e) = model.validate() {
            usage!("--clamp: {e}");
        }
    }
    Ok(model)
}

/// `--thesis` / `--experiment`: the figures of rmap_eval's plan, report.md rewritten after each.
fn run_thesis(args: &Args, started: Instant) -> anyhow::Result<ExitCode> {
    use rmap_eval::plan::{Scale, thesis_plan};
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
                Some(e) if !chosen.iter().any(|c: &rmap_eval::plan::Experiment| c.id == e.id) => {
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
    let factory = MapFactory {
        integration: Integration {
            rays: !args.no_rays,
            max_range: args.max_range,
            model: sensor_model(args)?,
        },
    };
    let command: Vec<String> = std::env::args().collect();
    let run = rmap_eval::ThesisRun {
        data_root,
        out: args.out.clone(),
        repeat: args.repeat,
        seed: args.urban.seed.unwrap_or(1),
        factory: &factory,
        // The settings of issue 13 this build provides (none yet: --rtree-build,
        // --rtree-anchor point and --free-space dynamic land on other branches; wire them
        // into `factory` and list them here).
        provided: vec![],
        plots: !args.no_plots,
        command: command.join(" "),
    };
    let mut progress: Box<dyn Progress> = if std::io::stderr().is_terminal() {
        Box::new(Bar { bar: None })
    } else {
        Box::new(Silent)
    };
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

fn join<T: std::fmt::Display>(v: &[T]) -> String {
    v.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(",")
}
