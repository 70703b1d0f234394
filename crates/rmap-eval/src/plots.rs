//! Plots laid out like the thesis's figures: side-by-side panels (a), (b), (c)…
//! of a metric against points, resolution, file or ε, one line per structure,
//! the median with a min–max whisker. Each figure is written as SVG and PNG.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};
use plotters::prelude::*;

use crate::error::{Error, Result};

/// One line of a panel: a structure's medians with their min–max.
#[derive(Debug, Clone, PartialEq)]
pub struct Line {
    /// Legend name.
    pub name: String,
    /// (x, median, min, max), sorted by x.
    pub points: Vec<(f64, f64, f64, f64)>,
}

/// One panel of a figure.
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    /// Caption, e.g. "(a) Insert time".
    pub caption: String,
    /// X axis label.
    pub x_label: String,
    /// Y axis label.
    pub y_label: String,
    /// Its lines.
    pub lines: Vec<Line>,
}

/// Fonts: plotters draws text through ab_glyph from a TrueType file found on
/// the system (DejaVu or Liberation, the usual Linux fonts) or named by
/// `RMAP_FONT`. Without one, plots are skipped with a note.
fn font_ready() -> bool {
    static READY: OnceLock<bool> = OnceLock::new();
    *READY.get_or_init(|| {
        let mut candidates: Vec<PathBuf> = Vec::new();
        if let Some(p) = std::env::var_os("RMAP_FONT") {
            candidates.push(p.into());
        }
        for p in [
            "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
            "/usr/share/fonts/TTF/DejaVuSans.ttf",
            "/usr/share/fonts/dejavu/DejaVuSans.ttf",
            "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
            "/usr/share/fonts/liberation/LiberationSans-Regular.ttf",
            "/System/Library/Fonts/Supplemental/Arial.ttf",
        ] {
            candidates.push(p.into());
        }
        for c in candidates {
            if let Ok(bytes) = std::fs::read(&c) {
                // Registered once for the process's lifetime: leaking it gives the 'static plotters needs.
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

/// Whether plots can be drawn (a font was found).
pub fn plots_available() -> bool {
    font_ready()
}

const COLORS: [RGBColor; 7] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
    RGBColor(127, 127, 127),
];

/// The colour of a structure, the same in every figure.
fn color_of(name: &str) -> RGBColor {
    let i = match name {
        "octree" => 0,
        "hash" => 1,
        "kdtree" => 2,
        "rtree" => 3,
        "octomap" => 4,
        "approx3d" => 5,
        // Other lines (the thesis figures' workloads) by a stable hash of the name, so two
        // lines of one figure are not both grey.
        _ => {
            name.bytes().fold(0usize, |h, b| h.wrapping_mul(31).wrapping_add(usize::from(b)))
                % COLORS.len()
        }
    };
    COLORS[i]
}

/// Draw `panels` side by side into `<stem>.svg` and `<stem>.png`; returns the SVG's file name.
/// `log_y` draws every panel's y axis logarithmically; a panel whose positive values span
/// more than two decades gets a log axis anyway (lines orders of magnitude apart are
/// unreadable on a linear one). Ticks on a log axis sit at powers of 10.
///
/// Each panel's `y_label` names its unit: `s` (drawn in ms when every value is below a
/// second), `bytes` (drawn in MiB), `share` (drawn in %), anything else as it is. One
/// legend for the whole figure sits below the panels, outside every plot area.
pub fn draw_figure(
    dir: &Path,
    stem: &str,
    title: &str,
    panels: &[Panel],
    log_y: bool,
) -> Result<String> {
    if !font_ready() {
        return Err(Error::Plot {
            path: dir.join(stem),
            message: "no TrueType font found (set RMAP_FONT)".into(),
        });
    }
    let w = 420 * panels.len().max(1) as u32;
    let h = 400;
    let svg = dir.join(format!("{stem}.svg"));
    let png = dir.join(format!("{stem}.png"));
    let err = |path: &Path| {
        let path = path.to_path_buf();
        move |e: String| Error::Plot { path: path.clone(), message: e }
    };
    // Draw to temporary names, then rename: no half-written figure on failure.
    let tmp_svg = dir.join(format!(".{stem}.svg.tmp"));
    let tmp_png = dir.join(format!(".{stem}.png.tmp.png"));
    {
        let root = SVGBackend::new(&tmp_svg, (w, h)).into_drawing_area();
        draw(&root, title, panels, log_y).map_err(err(&svg))?;
        root.present().map_err(|e| e.to_string()).map_err(err(&svg))?;
    }
    {
        let root = BitMapBackend::new(&tmp_png, (w, h)).into_drawing_area();
        draw(&root, title, panels, log_y).map_err(err(&png))?;
        root.present().map_err(|e| e.to_string()).map_err(err(&png))?;
    }
    std::fs::rename(&tmp_svg, &svg).map_err(|e| Error::io(&svg, e))?;
    std::fs::rename(&tmp_png, &png).map_err(|e| Error::io(&png, e))?;
    Ok(format!("{stem}.svg"))
}

/// A reference line (the occupancy grid beside approximate3d): drawn dashed.
fn is_reference(name: &str) -> bool {
    name.starts_with("grid-")
}

/// An axis as drawn: values are multiplied by `scale` (and, on a log axis, taken as log10)
/// into axis coordinates `lo..hi`, with ticks at `ticks` labelled `labels`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Axis {
    pub(crate) log: bool,
    pub(crate) scale: f64,
    pub(crate) label: String,
    pub(crate) lo: f64,
    pub(crate) hi: f64,
    pub(crate) ticks: Vec<f64>,
    pub(crate) labels: Vec<String>,
}

impl Axis {
    /// `v` in axis coordinates (a log axis puts values ≤ 0 on its floor).
    fn at(&self, v: f64) -> f64 {
        let v = v * self.scale;
        if self.log { if v > 0.0 { v.log10().max(self.lo) } else { self.lo } } else { v }
    }
}

/// A linear coordinate `lo..hi` whose mesh lines and labels sit exactly at `ticks`
/// (plotters' own key points are not powers of 10 on a log axis).
struct Ticked {
    lo: f64,
    hi: f64,
    ticks: Vec<f64>,
}

impl Ticked {
    fn of(a: &Axis) -> Ticked {
        Ticked { lo: a.lo, hi: a.hi, ticks: a.ticks.clone() }
    }
}

impl Ranged for Ticked {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        let f = (v - self.lo) / (self.hi - self.lo);
        let px = f64::from(limit.0) + f * f64::from(limit.1 - limit.0);
        px.clamp(-1e6, 1e6).round() as i32
    }

    fn key_points<H: KeyPointHint>(&self, hint: H) -> Vec<f64> {
        if hint.weight().allow_light_points() { Vec::new() } else { self.ticks.clone() }
    }

    fn range(&self) -> std::ops::Range<f64> {
        self.lo..self.hi
    }
}

/// The display scale and axis label of a unit, given the largest value.
fn unit_scale(unit: &str, max: f64) -> (f64, String) {
    match unit {
        "s" if max < 1.0 => (1e3, "time (ms)".into()),
        "s" => (1.0, "time (s)".into()),
        "bytes" => (1.0 / (1024.0 * 1024.0), "memory (MiB)".into()),
        "share" => (100.0, "share (%)".into()),
        other if max >= 1e7 => (1e-6, format!("{other} (millions)")),
        other if max >= 1e4 => (1e-3, format!("{other} (thousands)")),
        other => (1.0, other.to_owned()),
    }
}

/// An axis over data in `lo..=hi` (unscaled) of `unit`. `from_zero` starts a linear axis
/// at 0 (magnitudes); `log` asks for a logarithmic one (needs `lo > 0`).
pub(crate) fn axis(unit: &str, lo: f64, hi: f64, log: bool, from_zero: bool) -> Axis {
    let (scale, label) = match unit {
        // Powers of 10 label a log axis by themselves: no thousands/millions rescaling.
        u if log && !["s", "bytes", "share"].contains(&u) => (1.0, u.to_owned()),
        u => unit_scale(u, hi),
    };
    let (lo, hi) = (lo * scale, hi * scale);
    if log && lo > 0.0 {
        let (ticks, labels) = log_ticks(lo, hi);
        let (a, b) = (ticks[0], ticks[ticks.len() - 1]);
        return Axis { log: true, scale, label, lo: a, hi: b, ticks, labels };
    }
    let lo = if from_zero { lo.min(0.0) } else { lo };
    let (ticks, labels) = if unit == "file" {
        // Files are numbered: a tick per file.
        let t: Vec<f64> = (lo.ceil() as i64..=hi.floor() as i64).map(|i| i as f64).collect();
        let l = t.iter().map(|v| format!("{v:.0}")).collect();
        (t, l)
    } else {
        linear_ticks(lo, hi)
    };
    let (a, b) = if from_zero {
        (ticks[0], ticks[ticks.len() - 1])
    } else {
        // Data axes (x): a margin so the end markers are not cut; ticks stay inside the data.
        let pad = ((hi - lo).abs() * 0.05).max(1e-9 * hi.abs().max(1.0));
        (lo - pad, hi + pad)
    };
    let keep: Vec<usize> =
        (0..ticks.len()).filter(|&i| ticks[i] >= a - 1e-12 && ticks[i] <= b + 1e-12).collect();
    Axis {
        log: false,
        scale,
        label,
        lo: a,
        hi: b,
        ticks: keep.iter().map(|&i| ticks[i]).collect(),
        labels: keep.iter().map(|&i| labels[i].clone()).collect(),
    }
}

/// Ticks of a log axis over `lo..=hi` (both > 0), in log10 coordinates: every power of 10
/// from the one at or below `lo` to the one at or above `hi` (at least two). Labelled in
/// plain decimals (`0.001` … `100000`) or, when the axis reaches beyond those, all as `10ⁿ`.
pub(crate) fn log_ticks(lo: f64, hi: f64) -> (Vec<f64>, Vec<String>) {
    let a = lo.log10().floor() as i32;
    let b = (hi.log10().ceil() as i32).max(a + 1);
    let exps: Vec<i32> = (a..=b).collect();
    let plain = exps.iter().all(|e| (-3..=5).contains(e));
    let labels = exps
        .iter()
        .map(|&e| {
            if !plain {
                format!("10{}", superscript(e))
            } else if e < 0 {
                format!("{:.*}", (-e) as usize, 10f64.powi(e))
            } else {
                format!("{}", 10i64.pow(e as u32))
            }
        })
        .collect();
    (exps.iter().map(|&e| f64::from(e)).collect(), labels)
}

fn superscript(e: i32) -> String {
    const DIGITS: [char; 10] = ['⁰', '¹', '²', '³', '⁴', '⁵', '⁶', '⁷', '⁸', '⁹'];
    let mut out = String::new();
    if e < 0 {
        out.push('⁻');
    }
    for c in e.unsigned_abs().to_string().chars() {
        out.push(DIGITS[c.to_digit(10).unwrap_or(0) as usize]);
    }
    out
}

/// Ticks of a linear axis covering `lo..=hi`: a step of 1, 2 or 5 × 10ⁿ giving about five
/// intervals, every label with the same number of decimals.
pub(crate) fn linear_ticks(lo: f64, hi: f64) -> (Vec<f64>, Vec<String>) {
    let (lo, hi) = if hi > lo {
        (lo, hi)
    } else {
        (lo - 0.5 * lo.abs().max(1.0), hi + 0.5 * hi.abs().max(1.0))
    };
    let raw = (hi - lo) / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw * 0.999)
        .unwrap_or(10.0 * mag);
    let decimals = (-(step.log10().floor() as i32)).max(0) as usize;
    let first = (lo / step + 1e-9).floor() as i64;
    let last = (hi / step - 1e-9).ceil() as i64;
    let ticks: Vec<f64> = (first..=last).map(|i| i as f64 * step).collect();
    let labels = ticks
        .iter()
        .map(|t| {
            let s = format!("{t:.decimals$}");
            // "-0.0" is 0.
            if s.trim_start_matches('-').chars().all(|c| c == '0' || c == '.') {
                format!("{:.decimals$}", 0.0)
            } else {
                s
            }
        })
        .collect();
    (ticks, labels)
}

/// The legend's entries: every line name of the figure, in first-seen order.
fn legend_names(panels: &[Panel]) -> Vec<String> {
    let mut names: Vec<String> = Vec::new();
    for l in panels.iter().flat_map(|p| &p.lines) {
        if !names.contains(&l.name) {
            names.push(l.name.clone());
        }
    }
    names
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    panels: &[Panel],
    log_y: bool,
) -> std::result::Result<(), String>
where
    DB::ErrorType: 'static,
{
    let s = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(s)?;
    let root = root.titled(title, ("sans-serif", 18)).map_err(s)?;
    let (_, height) = root.dim_in_pixel();
    let (plots, legend) = root.split_vertically(height.saturating_sub(30));
    // The legend: one row under the panels, never over data.
    let mut x = 60i32;
    for name in legend_names(panels) {
        let c = color_of(&name);
        let y = 14i32;
        if is_reference(&name) {
            for k in 0..3 {
                legend
                    .draw(&PathElement::new(
                        vec![(x + k * 8, y), (x + k * 8 + 5, y)],
                        c.stroke_width(2),
                    ))
                    .map_err(s)?;
            }
        } else {
            legend
                .draw(&PathElement::new(vec![(x, y), (x + 22, y)], c.stroke_width(2)))
                .map_err(s)?;
            legend.draw(&Circle::new((x + 11, y), 3, c.filled())).map_err(s)?;
        }
        legend.draw(&Text::new(name.clone(), (x + 28, y - 7), ("sans-serif", 13))).map_err(s)?;
        x += 28 + 8 * name.chars().count() as i32 + 24;
    }
    let areas = plots.split_evenly((1, panels.len().max(1)));
    for (area, panel) in areas.iter().zip(panels) {
        let all: Vec<&(f64, f64, f64, f64)> =
            panel.lines.iter().flat_map(|l| l.points.iter()).collect();
        if all.is_empty() {
            continue;
        }
        let (x0, x1) = all.iter().fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.0), b.max(p.0)));
        let y_hi = all.iter().fold(f64::MIN, |a, p| a.max(p.3).max(p.1));
        let y_lo = all.iter().fold(f64::MAX, |a, p| a.min(p.2).min(p.1));
        let y_hi = if y_hi > 0.0 { y_hi } else { 1.0 };
        let wide = y_lo > 0.0 && y_hi / y_lo > 100.0;
        let logy = (log_y || wide) && y_lo > 0.0;
        let xa = axis(&panel.x_label, x0, x1, false, false);
        let ya = axis(&panel.y_label, y_lo.min(y_hi), y_hi, logy, true);
        let y_desc = if ya.log { format!("{} (log scale)", ya.label) } else { ya.label.clone() };
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.caption, ("sans-serif", 14))
            .margin(8)
            .x_label_area_size(40)
            .y_label_area_size(64)
            .build_cartesian_2d(Ticked::of(&xa), Ticked::of(&ya))
            .map_err(s)?;
        let label_of = |a: &Axis, v: f64| {
            a.ticks
                .iter()
                .position(|t| (t - v).abs() <= 1e-9 * t.abs().max(1.0))
                .map(|i| a.labels[i].clone())
                .unwrap_or_default()
        };
        let (xf, yf) = (|v: &f64| label_of(&xa, *v), |v: &f64| label_of(&ya, *v));
        chart
            .configure_mesh()
            .x_desc(xa.label.as_str())
            .y_desc(y_desc)
            .x_label_formatter(&xf)
            .y_label_formatter(&yf)
            .bold_line_style(RGBColor(225, 225, 225))
            .light_line_style(WHITE)
            .label_style(("sans-serif", 11))
            .draw()
            .map_err(s)?;
        for line in &panel.lines {
            let c = color_of(&line.name);
            let pts: Vec<(f64, f64)> =
                line.points.iter().map(|p| (xa.at(p.0), ya.at(p.1))).collect();
            if is_reference(&line.name) {
                // A flat reference across the panel: dashed, no markers.
                if let (Some(a), Some(b)) = (pts.first(), pts.last()) {
                    let n = 24;
                    for k in (0..n).step_by(2) {
                        let f = |t: f64| (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
                        chart
                            .draw_series(std::iter::once(PathElement::new(
                                vec![f(k as f64 / n as f64), f((k + 1) as f64 / n as f64)],
                                c.stroke_width(2),
                            )))
                            .map_err(s)?;
                    }
                }
                continue;
            }
            // Two points are not a trend: a line is drawn only through three or more.
            if pts.len() >= 3 {
                chart
                    .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)))
                    .map_err(s)?;
            }
            chart.draw_series(pts.iter().map(|p| Circle::new(*p, 3, c.filled()))).map_err(s)?;
            chart
                .draw_series(line.points.iter().filter(|p| p.3 > p.2).map(|p| {
                    ErrorBar::new_vertical(
                        xa.at(p.0),
                        ya.at(p.2),
                        ya.at(p.1),
                        ya.at(p.3),
                        c.stroke_width(1),
                        6,
                    )
                }))
                .map_err(s)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_ticks_are_powers_of_ten() {
        // The approximate3d panels of the old plots: 6.7e-3 … 1.2 s and 54 … 22k boxes.
        let (t, l) = log_ticks(0.0067, 1.2);
        assert_eq!(t, [-3.0, -2.0, -1.0, 0.0, 1.0]);
        assert_eq!(l, ["0.001", "0.01", "0.1", "1", "10"]);
        let (t, l) = log_ticks(54.598, 22030.0);
        assert_eq!(t, [1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(l, ["10", "100", "1000", "10000", "100000"]);
        // Within one decade: still the two powers around it.
        assert_eq!(log_ticks(2.0, 8.0).1, ["1", "10"]);
        assert_eq!(log_ticks(10.0, 100.0).1, ["10", "100"]);
        // Beyond plain decimals every label is a power.
        assert_eq!(
            log_ticks(3.0, 2.0e7).1,
            ["10⁰", "10¹", "10²", "10³", "10⁴", "10⁵", "10⁶", "10⁷", "10⁸"]
        );
        assert_eq!(log_ticks(2e-5, 0.5).1[0], "10⁻⁵");
        for (t, l) in log_ticks(0.003, 4e4).0.iter().zip(log_ticks(0.003, 4e4).1) {
            let v: f64 = l.parse().unwrap();
            assert!((v.log10() - t).abs() < 1e-12, "{l} at {t}");
        }
    }

    #[test]
    fn linear_ticks_share_one_format() {
        let (t, l) = linear_ticks(0.0, 7.0);
        assert_eq!(t, [0.0, 2.0, 4.0, 6.0, 8.0]);
        assert_eq!(l, ["0", "2", "4", "6", "8"]);
        let (_, l) = linear_ticks(0.25, 1.0);
        assert_eq!(l, ["0.2", "0.4", "0.6", "0.8", "1.0"]);
        let (_, l) = linear_ticks(0.0, 0.065);
        assert_eq!(l, ["0.00", "0.02", "0.04", "0.06", "0.08"]);
        // A single value still gets an axis around it.
        assert!(linear_ticks(3.0, 3.0).0.len() >= 2);
    }

    #[test]
    fn units_as_the_tables_give_them() {
        // Sub-second times in ms, longer ones in s; bytes in MiB; shares in %.
        let a = axis("s", 0.0, 0.7, false, true);
        assert_eq!((a.scale, a.label.as_str()), (1e3, "time (ms)"));
        assert_eq!(a.labels, ["0", "200", "400", "600", "800"]);
        assert_eq!(axis("s", 0.0, 7.0, false, true).label, "time (s)");
        let m = axis("bytes", 0.0, 27.0 * 1024.0 * 1024.0, false, true);
        assert_eq!(m.label, "memory (MiB)");
        assert_eq!(m.labels, ["0", "10", "20", "30"]);
        assert_eq!(axis("share", 0.0, 0.52, false, true).label, "share (%)");
        assert_eq!(axis("points", 10_000.0, 100_000.0, false, false).label, "points (thousands)");
        // A log axis in ms: powers of 10 of the display unit.
        let l = axis("s", 0.0067, 0.9, true, true);
        assert!(l.log);
        assert_eq!(l.labels, ["1", "10", "100", "1000"]);
        assert_eq!(l.at(0.01), 1.0);
    }
}
