//! Which figures a run draws, from its series: the thesis's Figs 2.7–2.9
//! (random points), 2.11–2.12 and 3.4 (scans against resolution), per-file
//! insertion, and 3.13–3.14 (approx3d against ε beside an occupancy grid).

use std::path::Path;

use crate::error::Result;
use crate::measure::fmt_num;
use crate::output::Series;
use crate::plots::{Line, Panel, draw_figure};

/// Lines of `metric` over the series `keep` selects, x from `x_of`, one per structure.
fn lines(
    series: &[Series],
    metric: &str,
    keep: &dyn Fn(&Series) -> bool,
    x_of: &dyn Fn(&Series) -> Option<f64>,
) -> Vec<Line> {
    let mut out: Vec<Line> = Vec::new();
    for s in series.iter().filter(|s| s.metric == metric && keep(s)) {
        let Some(x) = x_of(s) else { continue };
        let p = (x, s.spread.median, s.spread.min, s.spread.max);
        match out.iter_mut().find(|l| l.name == s.structure) {
            Some(l) => l.points.push(p),
            None => out.push(Line { name: s.structure.clone(), points: vec![p] }),
        }
    }
    for l in &mut out {
        l.points.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    out
}

/// Memory lines: the live heap where it was counted (rmap's structures), else what the
/// structure reports of itself (OctoMap's `memoryUsage()`).
fn memory_lines(
    series: &[Series],
    keep: &dyn Fn(&Series) -> bool,
    x_of: &dyn Fn(&Series) -> Option<f64>,
) -> Vec<Line> {
    let mut out = lines(series, "heap_bytes", keep, x_of);
    for l in lines(series, "memory_bytes", keep, x_of) {
        if !out.iter().any(|h| h.name == l.name) {
            out.push(l);
        }
    }
    out
}

fn distinct<T: PartialEq + Clone>(it: impl Iterator<Item = T>) -> Vec<T> {
    let mut v = Vec::new();
    for x in it {
        if !v.contains(&x) {
            v.push(x);
        }
    }
    v
}

fn panel(caption: &str, x: &str, y: &str, lines: Vec<Line>) -> Panel {
    Panel { caption: caption.into(), x_label: x.into(), y_label: y.into(), lines }
}

/// Draw every figure the series support into `dir`; returns (title, file) pairs.
pub fn draw_figures(dir: &Path, series: &[Series]) -> Result<Vec<(String, String)>> {
    let mut out = Vec::new();
    let occ: Vec<&Series> = series.iter().filter(|s| s.experiment == "occupancy").collect();

    // Random points: time and memory against points, per cube and resolution (Figs 2.7, 2.8, 3.3).
    let random: Vec<Series> =
        occ.iter().filter(|s| s.workload == "random").map(|s| (*s).clone()).collect();
    for extent in distinct(random.iter().map(|s| s.extent.map(fmt_num))) {
        for res in distinct(
            random
                .iter()
                .filter(|s| s.extent.map(fmt_num) == extent)
                .map(|s| s.resolution.map(fmt_num)),
        ) {
            let keep =
                |s: &Series| s.extent.map(fmt_num) == extent && s.resolution.map(fmt_num) == res;
            let xs = distinct(random.iter().filter(|s| keep(s)).map(|s| s.points));
            if xs.len() < 2 {
                continue;
            }
            let x = |s: &Series| Some(s.points as f64);
            let (e, r) = (extent.clone().unwrap_or_default(), res.clone().unwrap_or_default());
            let title = format!("Random points in [−{e}, {e}] m, {r} m cells");
            let panels = [
                panel("(a) Insert time", "points", "s", lines(&random, "insert_s", &keep, &x)),
                panel(
                    "(b) Access time (every point)",
                    "points",
                    "s",
                    lines(&random, "lookup_s", &keep, &x),
                ),
                panel(
                    "(c) Access time (occupied cells)",
                    "points",
                    "s",
                    lines(&random, "visit_s", &keep, &x),
                ),
                panel("(d) Memory", "points", "bytes", memory_lines(&random, &keep, &x)),
            ];
            let stem = format!("random_points_cube{e}_res{r}");
            out.push((title.clone(), draw_figure(dir, &stem, &title, &panels, false)?));
        }
        // Against resolution at a fixed number of points (Fig. 2.9).
        for n in
            distinct(random.iter().filter(|s| s.extent.map(fmt_num) == extent).map(|s| s.points))
        {
            let keep = |s: &Series| s.extent.map(fmt_num) == extent && s.points == n;
            if distinct(random.iter().filter(|s| keep(s)).map(|s| s.resolution.map(fmt_num))).len()
                < 2
            {
                continue;
            }
            let x = |s: &Series| s.resolution;
            let e = extent.clone().unwrap_or_default();
            let title = format!("{n} random points in [−{e}, {e}] m against resolution");
            let panels = [
                panel(
                    "(a) Insert time",
                    "resolution (m)",
                    "s",
                    lines(&random, "insert_s", &keep, &x),
                ),
                panel(
                    "(b) Access time (every point)",
                    "resolution (m)",
                    "s",
                    lines(&random, "lookup_s", &keep, &x),
                ),
                panel("(c) Memory", "resolution (m)", "bytes", memory_lines(&random, &keep, &x)),
            ];
            let stem = format!("random_resolution_cube{e}_n{n}");
            out.push((title.clone(), draw_figure(dir, &stem, &title, &panels, false)?));
        }
    }

    // Scans (urban, real): against resolution (Figs 2.11, 2.12, 3.4) and per file.
    let scans: Vec<Series> =
        occ.iter().filter(|s| s.workload != "random").map(|s| (*s).clone()).collect();
    for wl in distinct(scans.iter().map(|s| s.workload)) {
        let keep = |s: &Series| s.workload == wl && s.input == "all";
        let x = |s: &Series| s.resolution;
        let n_res =
            distinct(scans.iter().filter(|s| keep(s)).map(|s| s.resolution.map(fmt_num))).len();
        if n_res >= 2 {
            let title = format!("{wl} scans against resolution");
            let panels = [
                panel(
                    "(a) Insert time per scan",
                    "resolution (m)",
                    "s",
                    lines(&scans, "insert_per_scan_s", &keep, &x),
                ),
                panel(
                    "(b) Access time (every point)",
                    "resolution (m)",
                    "s",
                    lines(&scans, "lookup_s", &keep, &x),
                ),
                panel(
                    "(c) Access time (occupied cells)",
                    "resolution (m)",
                    "s",
                    lines(&scans, "visit_s", &keep, &x),
                ),
                panel("(d) Memory", "resolution (m)", "bytes", memory_lines(&scans, &keep, &x)),
            ];
            out.push((
                title.clone(),
                draw_figure(dir, &format!("{wl}_resolution"), &title, &panels, false)?,
            ));
        }
        let inputs = distinct(
            scans.iter().filter(|s| s.workload == wl && s.input != "all").map(|s| s.input.clone()),
        );
        if inputs.len() >= 2 {
            let first_res =
                scans.iter().find(|s| s.workload == wl).and_then(|s| s.resolution.map(fmt_num));
            let keep = |s: &Series| {
                s.workload == wl && s.input != "all" && s.resolution.map(fmt_num) == first_res
            };
            let x = |s: &Series| inputs.iter().position(|i| *i == s.input).map(|p| (p + 1) as f64);
            let r = first_res.clone().unwrap_or_default();
            let title = format!("{wl}: insertion per file at {r} m (files in input order)");
            let panels = [
                panel(
                    "(a) Insert time per file",
                    "file",
                    "s",
                    lines(&scans, "insert_s", &keep, &x),
                ),
                panel(
                    "(b) Insert time per scan",
                    "file",
                    "s",
                    lines(&scans, "insert_per_scan_s", &keep, &x),
                ),
            ];
            out.push((
                title.clone(),
                draw_figure(dir, &format!("{wl}_per_file"), &title, &panels, false)?,
            ));
        }
    }

    // approx3d against ε, the occupancy grid of the same cloud as a flat line (Figs 3.13, 3.14).
    let approx: Vec<Series> =
        series.iter().filter(|s| s.experiment == "approx3d").cloned().collect();
    for wl in distinct(approx.iter().map(|s| s.workload)) {
        let eps: Vec<f64> =
            approx.iter().filter(|s| s.workload == wl).filter_map(|s| s.epsilon).collect();
        if eps.is_empty() {
            continue;
        }
        let (e0, e1) = eps.iter().fold((f64::MAX, f64::MIN), |(a, b), &e| (a.min(e), b.max(e)));
        let keep = |s: &Series| s.workload == wl;
        let with_grid = |metric: &str, grid_metric: &str| {
            let mut l = lines(&approx, metric, &|s| keep(s) && s.epsilon.is_some(), &|s| s.epsilon);
            for g in
                approx.iter().filter(|s| keep(s) && s.epsilon.is_none() && s.metric == grid_metric)
            {
                let sp = g.spread;
                let name =
                    format!("{} {} m", g.structure, g.resolution.map(fmt_num).unwrap_or_default());
                l.push(Line {
                    name,
                    points: vec![(e0, sp.median, sp.min, sp.max), (e1, sp.median, sp.min, sp.max)],
                });
            }
            l
        };
        let only = |metric: &str| {
            lines(&approx, metric, &|s| keep(s) && s.epsilon.is_some(), &|s| s.epsilon)
        };
        // The live heap where it was counted, else what the structures report.
        let memory = if approx.iter().any(|s| keep(s) && s.metric == "heap_bytes") {
            "heap_bytes"
        } else {
            "memory_bytes"
        };
        let title = format!("approximate3d on the {wl} cloud against ε");
        let panels = [
            panel("(a) Approximation time", "ε", "s", only("approx_s")),
            panel("(b) Rectangles", "ε", "count", only("rectangles")),
            panel(
                "(c) Undefined points (share of the cloud)",
                "ε",
                "share",
                only("undefined_share"),
            ),
            panel(
                "(d) Memory",
                "ε",
                "bytes",
                memory_lines(&approx, &|s| keep(s) && s.epsilon.is_some(), &|s| s.epsilon),
            ),
        ];
        out.push((
            title.clone(),
            draw_figure(dir, &format!("{wl}_approx3d"), &title, &panels, false)?,
        ));
        if approx.iter().any(|s| keep(s) && s.epsilon.is_none()) {
            let title = format!("approximate3d against an occupancy grid of the same {wl} points");
            let panels = [
                panel("(a) Time (grid: insertion)", "ε", "s", with_grid("approx_s", "insert_s")),
                panel(
                    "(b) Rectangles (grid: occupied cells)",
                    "ε",
                    "count",
                    with_grid("rectangles", "rectangles"),
                ),
                panel("(c) Memory", "ε", "bytes", with_grid(memory, memory)),
            ];
            out.push((
                title.clone(),
                draw_figure(dir, &format!("{wl}_approx3d_vs_grid"), &title, &panels, true)?,
            ));
        }
    }
    Ok(out)
}
