//! The outputs of `compare`: `results.csv`, `summary.json`, `report.md`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::measure::{COLUMNS, Row, RowSink, Spread, fmt_num, fmt_opt, series_key};

/// Write the tidy rows, columns in the fixed `COLUMNS` order, rows in measurement order; the file
/// appears when the caller commits it (with the other outputs, [`rmap_io::commit_all`]).
pub(crate) fn stage_results_csv(path: &Path, rows: &[Row]) -> Result<rmap_io::AtomicFile> {
    stage(path, |w| {
        writeln!(w, "{}", COLUMNS.join(","))?;
        for r in rows {
            writeln!(
                w,
                "{},{},{},{},{},{},{},{},{},{},{},{}",
                r.experiment,
                r.workload,
                csv_field(&r.input),
                csv_field(&r.structure),
                r.points,
                fmt_opt(r.extent),
                fmt_opt(r.resolution),
                fmt_opt(r.epsilon),
                r.metric,
                r.unit,
                r.repeat,
                fmt_num(r.value)
            )?;
        }
        Ok(())
    })
}

/// `results.csv` rewritten (atomically: a temporary file renamed over it) after every
/// finished measurement, so an interrupted or failed run keeps every row it measured.
#[derive(Debug)]
pub(crate) struct StreamingCsv {
    path: PathBuf,
    rows: Vec<Row>,
}

impl StreamingCsv {
    /// A sink writing to `path` (nothing is written before the first rows).
    pub(crate) fn new(path: &Path) -> StreamingCsv {
        StreamingCsv { path: path.to_path_buf(), rows: Vec::new() }
    }

    /// The rows so far, in measurement order.
    pub(crate) fn rows(&self) -> &[Row] {
        &self.rows
    }
}

impl RowSink for StreamingCsv {
    fn put(&mut self, rows: Vec<Row>) -> Result<()> {
        self.rows.extend(rows);
        Ok(stage_results_csv(&self.path, &self.rows)?.commit()?)
    }
}

/// The output folder of one `compare` run. `results.csv` is rewritten after every
/// measurement, so a run that stops keeps the rows measured before it; at the end
/// `results.csv`, `summary.json` and `report.md` appear together (the plots in `plots/`,
/// drawn before, each appear whole on their own).
#[derive(Debug)]
pub struct CompareOutput {
    dir: PathBuf,
    /// Whether the folder was there before the run: one that measures nothing removes only
    /// a folder it made.
    existed: bool,
    rows: StreamingCsv,
}

impl CompareOutput {
    /// Make `dir` for a run that reads `inputs`. The inputs are looked at first: a missing
    /// one makes no folder.
    pub fn create(dir: &Path, inputs: &[PathBuf]) -> Result<CompareOutput> {
        for input in inputs {
            std::fs::metadata(input)
                .map_err(|e| rmap_io::Error::io(&input.display().to_string(), e))?;
        }
        let existed = dir.exists();
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let rows = StreamingCsv::new(&dir.join("results.csv"));
        Ok(CompareOutput { dir: dir.to_path_buf(), existed, rows })
    }

    /// The rows measured so far, in measurement order.
    pub fn rows(&self) -> &[Row] {
        self.rows.rows()
    }

    /// The folder of the plots, made.
    pub fn plot_dir(&self) -> Result<PathBuf> {
        let dir = self.dir.join("plots");
        std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        Ok(dir)
    }

    /// The run stopped on `error`: what `results.csv` keeps, as the error's context. A folder
    /// this run made goes again when nothing was measured (and it is still empty).
    pub fn stopped(self, error: Error) -> Error {
        let kept = self.rows().len();
        if kept == 0 && !self.existed {
            let _ = std::fs::remove_dir(&self.dir);
        }
        Error::Stopped { kept, results: self.rows.path, source: Box::new(error) }
    }

    /// Write `results.csv`, `summary.json` and `report.md` (with `plots`, (title, file)
    /// pairs relative to the folder), committed together.
    pub fn finish(self, summary: &Summary, plots: &[(String, String)]) -> Result<()> {
        let results = stage_results_csv(&self.rows.path, self.rows())?;
        let summary_file = stage_summary(&self.dir.join("summary.json"), summary)?;
        let report = stage_report(&self.dir.join("report.md"), summary, plots)?;
        Ok(rmap_io::commit_all([results, summary_file, report])?)
    }
}

impl RowSink for CompareOutput {
    fn put(&mut self, rows: Vec<Row>) -> Result<()> {
        self.rows.put(rows)
    }
}

/// Quote a field when it holds a comma, quote or newline (file names may).
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_owned()
    }
}

/// One measurement over its repeats.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Series {
    /// Experiment.
    pub experiment: &'static str,
    /// Workload.
    pub workload: &'static str,
    /// Input.
    pub input: String,
    /// Structure.
    pub structure: String,
    /// Points.
    pub points: u64,
    /// Random cube half-size.
    pub extent: Option<f64>,
    /// Cell size.
    pub resolution: Option<f64>,
    /// ε.
    pub epsilon: Option<f64>,
    /// Metric.
    pub metric: &'static str,
    /// Unit.
    pub unit: &'static str,
    /// Median, min, max.
    #[serde(flatten)]
    pub spread: Spread,
    /// Every repeat's value, in repeat order.
    pub values: Vec<f64>,
}

/// Group rows into series (first-seen order).
pub fn series(rows: &[Row]) -> Vec<Series> {
    let mut order: Vec<String> = Vec::new();
    let mut groups: BTreeMap<String, Vec<&Row>> = BTreeMap::new();
    for r in rows {
        let k = series_key(r);
        if !groups.contains_key(&k) {
            order.push(k.clone());
        }
        groups.entry(k).or_default().push(r);
    }
    order
        .iter()
        .filter_map(|k| {
            let g = groups.get(k)?;
            let first = g.first()?;
            let values: Vec<f64> = g.iter().map(|r| r.value).collect();
            Some(Series {
                experiment: first.experiment,
                workload: first.workload,
                input: first.input.clone(),
                structure: first.structure.clone(),
                points: first.points,
                extent: first.extent,
                resolution: first.resolution,
                epsilon: first.epsilon,
                metric: first.metric,
                unit: first.unit,
                spread: Spread::of(&values)?,
                values,
            })
        })
        .collect()
}

/// The machine a run was made on.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Machine {
    /// OS and architecture.
    pub os: String,
    /// CPU model (from /proc/cpuinfo where available).
    pub cpu: String,
    /// Logical CPUs available.
    pub cpus: usize,
    /// Worker threads used.
    pub threads: usize,
    /// Total memory (from /proc/meminfo where available).
    pub memory: String,
}

impl Machine {
    /// Describe this machine.
    pub fn detect() -> Machine {
        let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let cpu = cpuinfo
            .lines()
            .find_map(|l| {
                l.strip_prefix("model name")
                    .and_then(|r| r.split_once(':'))
                    .map(|(_, v)| v.trim().to_owned())
            })
            .unwrap_or_else(|| "unknown".into());
        let memory = std::fs::read_to_string("/proc/meminfo")
            .ok()
            .and_then(|m| {
                m.lines().next().map(|l| l.trim_start_matches("MemTotal:").trim().to_owned())
            })
            .unwrap_or_else(|| "unknown".into());
        Machine {
            os: format!("{} {}", std::env::consts::OS, std::env::consts::ARCH),
            cpu,
            cpus: std::thread::available_parallelism().map_or(1, |n| n.get()),
            threads: rayon::current_num_threads(),
            memory,
        }
    }
}

/// Everything `summary.json` states.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary {
    /// rmap-eval's version.
    pub version: &'static str,
    /// The machine.
    pub machine: Machine,
    /// The seed.
    pub seed: u64,
    /// Repeats per measurement.
    pub repeat: u32,
    /// Named parameters of the run (workloads, resolutions, ε, sensor…).
    pub parameters: BTreeMap<String, String>,
    /// Whether live heap bytes were counted (the counting allocator is registered).
    pub heap_counted: bool,
    /// Wall time of the whole run (s).
    pub wall_s: f64,
    /// Every measurement.
    pub series: Vec<Series>,
}

/// Write `summary.json` (pretty, keys in a fixed order), not committed.
pub(crate) fn stage_summary(path: &Path, summary: &Summary) -> Result<rmap_io::AtomicFile> {
    let text = serde_json::to_string_pretty(summary)?;
    stage(path, |w| writeln!(w, "{text}"))
}

/// Human-readable value with its unit.
pub fn human(v: f64, unit: &str) -> String {
    match unit {
        "s" if v < 1e-3 => format!("{:.1} µs", v * 1e6),
        "s" if v < 1.0 => format!("{:.2} ms", v * 1e3),
        "s" => format!("{v:.3} s"),
        "bytes" if v >= 1024.0 * 1024.0 => format!("{:.2} MiB", v / (1024.0 * 1024.0)),
        "bytes" if v >= 1024.0 => format!("{:.1} KiB", v / 1024.0),
        "bytes" => format!("{v} B"),
        "share" => format!("{:.1} %", v * 100.0),
        _ => fmt_num(v),
    }
}

/// Share of undefined points above which an ε ≥ 0.95 run is flagged in the report.
pub const UNDEFINED_FLAG_SHARE: f64 = 0.1;

/// The approximate3d runs at ε ≥ 0.95 whose median undefined share is at least
/// [`UNDEFINED_FLAG_SHARE`], as `workload ε: share`.
fn sparse_regime(series: &[Series]) -> Vec<String> {
    series
        .iter()
        .filter(|s| {
            s.metric == "undefined_share"
                && s.epsilon.is_some_and(|e| e >= 0.95)
                && s.spread.median >= UNDEFINED_FLAG_SHARE
        })
        .map(|s| {
            format!(
                "{} at ε {}: {} undefined",
                s.workload,
                fmt_opt(s.epsilon),
                human(s.spread.median, s.unit)
            )
        })
        .collect()
}

/// Write `report.md`: machine, parameters, seed, the plots and tables of medians (min–max),
/// not committed.
pub(crate) fn stage_report(
    path: &Path,
    summary: &Summary,
    plots: &[(String, String)],
) -> Result<rmap_io::AtomicFile> {
    let mut md = String::new();
    md.push_str("# rmap compare\n\n");
    md.push_str(&format!(
        "- machine: {} — {} ({} logical CPUs, {} worker threads), memory {}\n",
        summary.machine.os,
        summary.machine.cpu,
        summary.machine.cpus,
        summary.machine.threads,
        summary.machine.memory
    ));
    md.push_str(&format!(
        "- seed: {}\n- repeats: {} (tables give the median, min–max in brackets)\n",
        summary.seed, summary.repeat
    ));
    md.push_str(&format!(
        "- live heap bytes: {}\n",
        if summary.heap_counted {
            "counted by rmap_map::CountingAlloc"
        } else {
            "not counted (the counting allocator is not registered in this binary)"
        }
    ));
    md.push_str(&format!("- wall time: {:.1} s\n", summary.wall_s));
    for (k, v) in &summary.parameters {
        md.push_str(&format!("- {k}: {v}\n"));
    }
    md.push_str(
        "\nTimings are noisy on a shared machine: compare structures within one run, as ratios.\n\
         Memory: `heap_bytes` is the live heap the structure holds (counted by the allocator) and \
         is what the plots show where it was counted (OctoMap's C++ heap is not: its own \
         `memoryUsage()` is plotted); `memory_bytes` is what the structure reports of itself; \
         `formula_bytes` is the thesis's memory formula (§2.3, §3.1) for the same cells — an estimate \
         of the thesis's C implementations, not of rmap's.\n\
         `depth` is measured on each built tree: levels from the root to the deepest cell (octree: \
         21 less the lowest leaf's level; k-d tree: nodes on the longest path; R-tree: node levels \
         above the cuboids). `fitted_depth` is the depth of an octree whose root just covers the \
         cells, as the thesis sized its tree.\n",
    );
    let flagged = sparse_regime(&summary.series);
    if !flagged.is_empty() {
        md.push_str(&format!(
            "\n**ε ≥ 0.95 on a sparse cloud:** approximate3d leaves many points undefined there, and \
             the rectangle count falls with them rather than because the cloud is covered by fewer \
             boxes: {}. Read the rectangle counts beside `undefined_share`.\n",
            flagged.join("; ")
        ));
    }
    if !plots.is_empty() {
        md.push_str("\n## Plots\n\n");
        for (title, file) in plots {
            md.push_str(&format!("### {title}\n\n![{title}]({file})\n\n"));
        }
    }
    md.push_str("\n## Tables\n");
    // One table per (experiment, workload, input, extent): rows are structure × parameter.
    let mut tables: Vec<(String, Vec<&Series>)> = Vec::new();
    for s in &summary.series {
        let title = format!(
            "{} — {}{}{}",
            s.experiment,
            s.workload,
            if s.input == "all" { String::new() } else { format!(" — {}", s.input) },
            s.extent.map(|e| format!(" — cube ±{} m", fmt_num(e))).unwrap_or_default()
        );
        match tables.iter_mut().find(|(t, _)| *t == title) {
            Some((_, v)) => v.push(s),
            None => tables.push((title, vec![s])),
        }
    }
    for (title, ss) in tables {
        let mut metrics: Vec<&str> = Vec::new();
        for s in &ss {
            if !metrics.contains(&s.metric) {
                metrics.push(s.metric);
            }
        }
        md.push_str(&format!("\n### {title}\n\n| structure | points | resolution | ε |"));
        for m in &metrics {
            md.push_str(&format!(" {m} |"));
        }
        md.push_str("\n|---|---:|---:|---:|");
        md.push_str(&"---:|".repeat(metrics.len()));
        md.push('\n');
        let mut keys: Vec<(String, u64, String, String)> = Vec::new();
        for s in &ss {
            let k = (s.structure.clone(), s.points, fmt_opt(s.resolution), fmt_opt(s.epsilon));
            if !keys.contains(&k) {
                keys.push(k);
            }
        }
        for k in keys {
            md.push_str(&format!("| {} | {} | {} | {} |", k.0, k.1, k.2, k.3));
            for m in &metrics {
                let cell = ss
                    .iter()
                    .find(|s| {
                        s.structure == k.0
                            && s.points == k.1
                            && fmt_opt(s.resolution) == k.2
                            && fmt_opt(s.epsilon) == k.3
                            && s.metric == *m
                    })
                    .map(|s| {
                        let sp = s.spread;
                        if sp.min == sp.max {
                            human(sp.median, s.unit)
                        } else {
                            format!(
                                "{} ({}–{})",
                                human(sp.median, s.unit),
                                human(sp.min, s.unit),
                                human(sp.max, s.unit)
                            )
                        }
                    })
                    .unwrap_or_default();
                md.push_str(&format!(" {cell} |"));
            }
            md.push('\n');
        }
    }
    stage(path, |w| w.write_all(md.as_bytes()))
}

/// Open `path` through rmap-io's [`rmap_io::AtomicFile`] and write it with `body`; it
/// appears when committed (every output of compare goes this one way).
pub(crate) fn stage(
    path: &Path,
    body: impl FnOnce(&mut dyn std::io::Write) -> std::io::Result<()>,
) -> Result<rmap_io::AtomicFile> {
    Ok(rmap_io::AtomicFile::create_with(path, body)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_that_measures_nothing_leaves_no_folder_it_made() {
        let root = std::env::temp_dir().join(format!("rmap-eval-output-{}", std::process::id()));
        let dir = root.join("out");
        let missing = [root.join("missing.xyz")];
        assert!(CompareOutput::create(&dir, &missing).is_err());
        assert!(!dir.exists(), "a missing input made the folder");
        let e = CompareOutput::create(&dir, &[]).unwrap().stopped(Error::Invalid("x".into()));
        assert_eq!(e.to_string(), "compare: nothing was measured");
        assert!(!dir.exists(), "the folder this run made stayed");
        // A folder that was there stays, and a run that measured says what it kept.
        std::fs::create_dir_all(&dir).unwrap();
        let mut out = CompareOutput::create(&dir, &[]).unwrap();
        let row = Row {
            experiment: "occupancy",
            workload: "random",
            input: "all".into(),
            structure: "hash".into(),
            points: 1,
            extent: None,
            resolution: Some(0.1),
            epsilon: None,
            metric: "time_s",
            unit: "s",
            repeat: 1,
            value: 0.5,
        };
        out.put(vec![row.clone(), row]).unwrap();
        let e = out.stopped(Error::Invalid("x".into()));
        assert!(e.to_string().ends_with("results.csv keeps the 2 rows measured before"), "{e}");
        assert!(dir.join("results.csv").exists());
        std::fs::remove_dir_all(&root).unwrap();
    }

    fn share(eps: f64, values: &[f64]) -> Series {
        Series {
            experiment: "approx3d",
            workload: "real",
            input: "all".into(),
            structure: "approx3d".into(),
            points: 35_947,
            extent: None,
            resolution: None,
            epsilon: Some(eps),
            metric: "undefined_share",
            unit: "share",
            spread: Spread::of(values).unwrap(),
            values: values.to_vec(),
        }
    }

    #[test]
    fn a_high_epsilon_with_many_undefined_points_is_flagged() {
        // The bunny's shares: 1 % at 0.9, 24 % at 0.98, 52 % at 0.99; a dense cloud's 1.4 %.
        let series = [
            share(0.9, &[0.01]),
            share(0.98, &[0.244, 0.244]),
            share(0.99, &[0.518]),
            Series { workload: "urban", ..share(0.99, &[0.014]) },
            Series { metric: "undefined", unit: "count", ..share(0.99, &[18_634.0]) },
        ];
        assert_eq!(
            sparse_regime(&series),
            ["real at ε 0.98: 24.4 % undefined", "real at ε 0.99: 51.8 % undefined"]
        );
        let summary = Summary {
            version: "0",
            machine: Machine::detect(),
            seed: 1,
            repeat: 1,
            parameters: BTreeMap::new(),
            heap_counted: false,
            wall_s: 0.0,
            series: series.to_vec(),
        };
        let dir = std::env::temp_dir().join(format!("rmap-eval-report-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("report.md");
        stage_report(&path, &summary, &[]).unwrap().commit().unwrap();
        let md = std::fs::read_to_string(&path).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(md.contains("**ε ≥ 0.95 on a sparse cloud:**"), "{md}");
        assert!(md.contains("real at ε 0.99: 51.8 % undefined"));
        assert!(md.contains("| 51.8 % |"), "the share in its table: {md}");
    }
}
