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
    #[arg(long, value_name = "MIN,MAX", value_parser = super::common::parse_clamp)]
    pub clamp: Option<super::common::Clamp>,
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
    let mut model = rmap_map::SensorModel::octomap();
    if let Some(c) = args.clamp {
        (model.clamp_min, model.clamp_max) = (c.min, c.max);
        if let Err(e) = model.validate() {
            usage!("--clamp: {e}");
        }
    }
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
        heap_counted: rmap_map::CountingAlloc::is_active(),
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

fn join<T: std::fmt::Display>(v: &[T]) -> String {
    v.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(",")
}
