//! Progress on stderr in one style for every subcommand (insert, stats, approximate3d,
//! compare): `    what [=====>    ] done/total  rate  elapsed, ETA`.
//!
//! Bars draw through indicatif's default target, stderr, which indicatif hides when stderr
//! is not a terminal (`ProgressDrawTarget::term`: "if the terminal is not user attended the
//! entire progress bar will be hidden"), so a pipe or a log file gets nothing from here;
//! `--quiet` hides them on a terminal too.

use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressFinish, ProgressStyle};

/// `--quiet`, for every subcommand that reports progress.
#[derive(Debug, Clone, Copy, Default, clap::Args)]
pub struct QuietArg {
    /// No progress bar, and no closing summary line on stderr (warnings and errors still
    /// print). Off a terminal no bar is drawn anyway.
    #[arg(long)]
    pub quiet: bool,
}

/// The one layout; `counts` is what the bar counts (scans, points, stages...).
fn style(counts: &str) -> ProgressStyle {
    let template = format!("{{prefix:>12}} [{{bar:30}}] {counts} {{msg}} {{elapsed}}, ETA {{eta}}");
    ProgressStyle::with_template(&template)
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ")
}

/// A bar of `len` items named `what`, hidden with `quiet`.
pub fn bar(len: u64, what: &str, quiet: bool) -> ProgressBar {
    bar_counting(len, what, quiet, "{human_pos}/{human_len}")
}

fn bar_counting(len: u64, what: &str, quiet: bool, counts: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    // Cleared when dropped, also on an error: the error line is then the last thing shown.
    ProgressBar::new(len)
        .with_style(style(counts))
        .with_prefix(what.to_owned())
        .with_finish(ProgressFinish::AndClear)
}

/// Work of unknown length (a cloud being read, an approximation running): what is done so
/// far, ticking by itself so that a long step still shows it is alive.
pub fn spinner(what: &str, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let style = ProgressStyle::with_template("{prefix:>12} {spinner} {msg} {elapsed}")
        .unwrap_or_else(|_| ProgressStyle::default_spinner());
    let b = ProgressBar::new_spinner()
        .with_style(style)
        .with_prefix(what.to_owned())
        .with_finish(ProgressFinish::AndClear);
    b.enable_steady_tick(Duration::from_millis(200));
    b
}

/// Show on a [`spinner`] that `n` points were read so far.
pub fn points_read(spinner: &ProgressBar, n: u64) {
    if !spinner.is_hidden() {
        spinner.set_message(format!("{} points", human(n as f64)));
    }
}

/// `rmap insert`'s bar: scans done of the scans known so far, points per second of wall
/// time, ETA from the scans' pace.
pub struct ScanBar {
    bar: ProgressBar,
    started: Instant,
    points: u64,
}

impl ScanBar {
    /// A bar for `scans` scans (more can be added as inputs are opened).
    pub fn new(scans: u64, quiet: bool) -> ScanBar {
        let bar = bar(scans, "insert", quiet).with_message("scans,");
        ScanBar { bar, started: Instant::now(), points: 0 }
    }

    /// The total is now `scans`.
    pub fn set_total(&self, scans: u64) {
        self.bar.set_length(scans);
    }

    /// One scan of `points` points inserted.
    pub fn scan_done(&mut self, points: u64) {
        self.points += points;
        let secs = self.started.elapsed().as_secs_f64();
        if secs > 0.0 {
            self.bar.set_message(format!("scans, {} points/s,", human(self.points as f64 / secs)));
        }
        // Inputs that meet their scans as they read (a .graph file) count one until then.
        if self.bar.length().is_some_and(|len| self.bar.position() >= len) {
            self.bar.inc_length(1);
        }
        self.bar.inc(1);
    }

    /// Run `f` (which prints to stderr) with the bar out of the way.
    pub fn suspend<R>(&self, f: impl FnOnce() -> R) -> R {
        self.bar.suspend(f)
    }
}

/// `rmap compare`'s stages: one bar per stage, replaced by the next.
pub struct Stages {
    bar: Option<ProgressBar>,
    quiet: bool,
}

impl Stages {
    /// Stages hidden with `quiet` (and off a terminal).
    pub fn new(quiet: bool) -> Stages {
        Stages { bar: None, quiet }
    }
}

impl rmap_eval::Progress for Stages {
    fn stage(&mut self, name: &str, units: u64) {
        if let Some(b) = self.bar.take() {
            b.finish_and_clear();
        }
        self.bar = Some(bar(units, name, self.quiet));
    }
    fn tick(&mut self) {
        if let Some(b) = &self.bar {
            b.inc(1);
        }
    }
    fn note(&mut self, what: &str) {
        if let Some(b) = &self.bar {
            b.set_message(what.to_owned());
        }
    }
}

/// 1234567 as `1.23M`.
fn human(v: f64) -> String {
    match v {
        v if v >= 1e9 => format!("{:.2}G", v / 1e9),
        v if v >= 1e6 => format!("{:.2}M", v / 1e6),
        v if v >= 1e3 => format!("{:.1}k", v / 1e3),
        v => format!("{v:.0}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quiet_bars_are_hidden() {
        assert!(bar(3, "x", true).is_hidden());
        assert!(spinner("x", true).is_hidden());
        assert!(ScanBar::new(3, true).bar.is_hidden());
    }

    #[test]
    fn rates_are_short() {
        assert_eq!(human(950.0), "950");
        assert_eq!(human(12_345.0), "12.3k");
        assert_eq!(human(2_500_000.0), "2.50M");
    }
}
