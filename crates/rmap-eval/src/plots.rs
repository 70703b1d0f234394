//! Plots laid out like the thesis's figures: side-by-side panels (a), (b), (c)…
//! of a metric against points, resolution, file or ε, one line per structure,
//! the median with a min–max whisker. Each figure is written as SVG and PNG.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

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
/// `log_y` draws every panel's y axis logarithmically (for lines orders of magnitude apart).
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
    let h = 380;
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
    let areas = root.split_evenly((1, panels.len().max(1)));
    for (area, panel) in areas.iter().zip(panels) {
        let all: Vec<&(f64, f64, f64, f64)> =
            panel.lines.iter().flat_map(|l| l.points.iter()).collect();
        if all.is_empty() {
            continue;
        }
        let (mut x0, mut x1) =
            all.iter().fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.0), b.max(p.0)));
        if x0 == x1 {
            x0 -= x0.abs().max(1.0) * 0.1;
            x1 += x1.abs().max(1.0) * 0.1;
        }
        let pad = (x1 - x0) * 0.04;
        let (x0, x1) = (x0 - pad, x1 + pad);
        let y_hi = all.iter().fold(0.0f64, |a, p| a.max(p.3)).max(1e-12);
        let y_lo = all.iter().map(|p| p.2).filter(|v| *v > 0.0).fold(f64::MAX, f64::min);
        let logy = log_y && y_lo < f64::MAX;
        let (y0, y1) =
            if logy { ((y_lo * 0.7).ln(), (y_hi * 1.4).ln()) } else { (0.0, y_hi * 1.08) };
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.caption, ("sans-serif", 14))
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(64)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(s)?;
        let fmt_y = move |v: &f64| short(if logy { v.exp() } else { *v });
        let y_desc = if logy { format!("{} (log)", panel.y_label) } else { panel.y_label.clone() };
        chart
            .configure_mesh()
            .x_desc(panel.x_label.as_str())
            .y_desc(y_desc)
            .x_label_formatter(&|v| short(*v))
            .y_label_formatter(&fmt_y)
            .x_labels(6)
            .y_labels(6)
            .light_line_style(WHITE)
            .label_style(("sans-serif", 11))
            .draw()
            .map_err(s)?;
        // Non-positive values cannot sit on a log axis: clamp them to its floor.
        let ty = move |y: f64| if logy { y.max(y_lo * 0.7).ln() } else { y };
        for line in &panel.lines {
            let c = color_of(&line.name);
            chart
                .draw_series(LineSeries::new(
                    line.points.iter().map(|p| (p.0, ty(p.1))),
                    c.stroke_width(2),
                ))
                .map_err(s)?
                .label(line.name.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2))
                });
            chart
                .draw_series(line.points.iter().map(|p| Circle::new((p.0, ty(p.1)), 3, c.filled())))
                .map_err(s)?;
            chart
                .draw_series(line.points.iter().filter(|p| p.3 > p.2).map(|p| {
                    ErrorBar::new_vertical(p.0, ty(p.2), ty(p.1), ty(p.3), c.stroke_width(1), 6)
                }))
                .map_err(s)?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 11))
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(s)?;
    }
    Ok(())
}

/// A compact axis number: 30k, 1.5M, 0.05, 2e-6.
fn short(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if a >= 1e9 {
        format!("{:.3}G", v / 1e9).trim_end_matches('0').trim_end_matches('.').to_owned() + ""
    } else if a >= 1e6 {
        trim(format!("{:.2}", v / 1e6)) + "M"
    } else if a >= 1e3 {
        trim(format!("{:.2}", v / 1e3)) + "k"
    } else if a >= 0.01 {
        trim(format!("{v:.3}"))
    } else {
        format!("{v:.1e}")
    }
}

fn trim(s: String) -> String {
    if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_owned() } else { s }
}
