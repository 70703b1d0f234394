//! Per-scan metrics (`rmap insert --metrics-per-scan`): reading them back and drawing how
//! time per scan and map size evolve over a drive.

use std::path::Path;

use crate::error::{Error, Result};
use crate::plots::{Line, Panel, draw_figure};

/// The columns of a per-scan CSV, in order. `seconds` and `cpu_seconds` are timing; the
/// others are deterministic for the same inputs and flags. `cpu_seconds` came last, after
/// the first seven, so that scripts that cut columns by position keep working; files
/// without it (older rmap, other tools) are read too.
pub const PER_SCAN_HEADER: &str = "scan,points,seconds,cells,occupied,free,bytes,cpu_seconds";

/// The header of per-scan files written before `cpu_seconds`.
const PER_SCAN_HEADER_V1: &str = "scan,points,seconds,cells,occupied,free,bytes";

/// CPU seconds the whole process (all its threads) has used so far, where the platform
/// has a process CPU clock (`clock_gettime(CLOCK_PROCESS_CPUTIME_ID)`).
///
/// On a shared machine a scan's wall time grows with the others' load; its CPU time much
/// less, so a per-scan trend read in CPU seconds shows the map, not the neighbours. Threads
/// that spin waiting for work count as busy.
#[allow(unsafe_code)] // one libc call writing a local timespec (ARCHITECTURE.md)
pub fn process_cpu_seconds() -> Option<f64> {
    #[cfg(unix)]
    {
        let mut t = libc::timespec { tv_sec: 0, tv_nsec: 0 };
        // SAFETY: `t` is a valid, writable timespec; the call writes it and nothing else.
        let rc = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut t) };
        (rc == 0).then_some(t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9)
    }
    #[cfg(not(unix))]
    {
        None
    }
}

/// One scan's row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerScanRow {
    /// Scan number, 0-based, in insertion order.
    pub scan: u64,
    /// Points of the scan.
    pub points: u64,
    /// Seconds its insertion took.
    pub seconds: f64,
    /// CPU seconds of all threads during its insertion, when the file has them.
    pub cpu_seconds: Option<f64>,
    /// Known finest-level cells of the map after it.
    pub cells: u64,
    /// Occupied cells after it.
    pub occupied: u64,
    /// Free cells after it.
    pub free: u64,
    /// Bytes the map's structure holds after it.
    pub bytes: u64,
}

/// The rows of one run, named for the plot's legend.
#[derive(Debug, Clone, PartialEq)]
pub struct PerScanRun {
    /// Legend name (the file's stem).
    pub name: String,
    /// Rows in scan order.
    pub rows: Vec<PerScanRow>,
}

/// Read a per-scan CSV; a bad header, a short row or a bad number is an error naming the
/// file and line.
pub fn read_per_scan(path: &Path) -> Result<PerScanRun> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned());
    let rows = parse_rows(&path.display().to_string(), &text)?;
    Ok(PerScanRun { name: stem.unwrap_or_else(|| path.display().to_string()), rows })
}

/// The rows of per-scan CSV `text` read from `name`.
fn parse_rows(name: &str, text: &str) -> Result<Vec<PerScanRow>> {
    let bad = |line: usize, what: String| Error::Invalid(format!("{name}: line {line}: {what}"));
    let mut lines = text.lines();
    let fields = match lines.next() {
        Some(h) if h.trim_end() == PER_SCAN_HEADER => 8,
        Some(h) if h.trim_end() == PER_SCAN_HEADER_V1 => 7,
        Some(h) => {
            return Err(bad(
                1,
                format!("header {h:?} is not the per-scan one ({PER_SCAN_HEADER})"),
            ));
        }
        None => return Err(Error::Invalid(format!("{name}: empty (no header)"))),
    };
    let mut rows = Vec::new();
    for (i, l) in lines.enumerate() {
        let line = i + 2;
        if l.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = l.split(',').map(str::trim).collect();
        if f.len() != fields {
            return Err(bad(line, format!("{} fields, expected {fields}", f.len())));
        }
        let int = |k: usize| {
            f[k].parse::<u64>().map_err(|_| bad(line, format!("{:?} is not a count", f[k])))
        };
        let secs = |k: usize| {
            f[k].parse::<f64>()
                .ok()
                .filter(|s| s.is_finite() && *s >= 0.0)
                .ok_or_else(|| bad(line, format!("{:?} is not a number of seconds", f[k])))
        };
        let seconds = secs(2)?;
        // Empty where the writer had no CPU clock.
        let cpu_seconds = match f.get(7) {
            Some(v) if !v.is_empty() => Some(secs(7)?),
            _ => None,
        };
        rows.push(PerScanRow {
            scan: int(0)?,
            points: int(1)?,
            seconds,
            cpu_seconds,
            cells: int(3)?,
            occupied: int(4)?,
            free: int(5)?,
            bytes: int(6)?,
        });
    }
    if rows.is_empty() {
        return Err(Error::Invalid(format!("{name}: no rows after the header")));
    }
    Ok(rows)
}

/// Draw `per_scan.svg` (and `.png`) into `dir`: (a) seconds per scan and (b) the map's
/// bytes against the scan number, one line per run. The time axis is logarithmic when the
/// runs' median times lie more than 10× apart (rmap beside OctoMap). Returns the SVG's name.
pub fn draw_per_scan(dir: &Path, runs: &[PerScanRun]) -> Result<String> {
    let line = |r: &PerScanRun, y: &dyn Fn(&PerScanRow) -> f64| Line {
        name: r.name.clone(),
        points: r.rows.iter().map(|p| (p.scan as f64, y(p), y(p), y(p))).collect(),
    };
    let medians: Vec<f64> = runs
        .iter()
        .map(|r| {
            let mut s: Vec<f64> = r.rows.iter().map(|p| p.seconds).collect();
            s.sort_by(f64::total_cmp);
            s.get(s.len() / 2).copied().unwrap_or(0.0)
        })
        .filter(|m| *m > 0.0)
        .collect();
    let (lo, hi) = medians.iter().fold((f64::MAX, 0.0f64), |(a, b), m| (a.min(*m), b.max(*m)));
    let log_y = hi > 10.0 * lo;
    let mut panels = vec![Panel {
        caption: "(a) Insert time per scan".into(),
        x_label: "scan".into(),
        y_label: "s".into(),
        lines: runs.iter().map(|r| line(r, &|p| p.seconds)).collect(),
    }];
    // CPU seconds when every run has them (older files and other tools may not).
    if runs.iter().all(|r| r.rows.iter().all(|p| p.cpu_seconds.is_some())) {
        panels.push(Panel {
            caption: "(b) Insert CPU time per scan, all threads".into(),
            x_label: "scan".into(),
            y_label: "CPU s".into(),
            lines: runs.iter().map(|r| line(r, &|p| p.cpu_seconds.unwrap_or(0.0))).collect(),
        });
    }
    panels.push(Panel {
        caption: format!("({}) Map size after each scan", ["b", "c"][panels.len() - 1]),
        x_label: "scan".into(),
        y_label: "bytes".into(),
        lines: runs.iter().map(|r| line(r, &|p| p.bytes as f64)).collect(),
    });
    draw_figure(dir, "per_scan", "Per-scan insertion over a drive", &panels, log_y)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_rows_and_names_bad_lines() {
        let parse = |body: &str| parse_rows("m.csv", &format!("{PER_SCAN_HEADER}\n{body}"));
        let rows = parse("0,10,0.5,7,3,4,100,0.9\n1,11,0.25,9,4,5,120,\n").unwrap();
        assert_eq!(rows.len(), 2);
        let row1 = PerScanRow {
            scan: 1,
            points: 11,
            seconds: 0.25,
            cpu_seconds: None,
            cells: 9,
            occupied: 4,
            free: 5,
            bytes: 120,
        };
        assert_eq!(rows[1], row1);
        assert_eq!(rows[0].cpu_seconds, Some(0.9));
        let e = parse("0,10,0.5,7,3,4,1\n").unwrap_err().to_string();
        assert!(e.contains("m.csv: line 2") && e.contains("7 fields, expected 8"), "{e}");
        let e = parse("0,10,0.5,7,3,4,1,0\n1,10,nan,7,3,4,1,0\n").unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("seconds"), "{e}");
        let e = parse("0,10,0.5,7,3,4,1,-1\n").unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("\"-1\""), "{e}");
        // Files from before `cpu_seconds` (and OctoMap's example of that time) still read.
        let old = parse_rows("o.csv", &format!("{PER_SCAN_HEADER_V1}\n1,11,0.25,9,4,5,120\n"));
        assert_eq!(old.unwrap(), vec![row1]);
        assert!(parse("").unwrap_err().to_string().contains("no rows"));
        let e = parse_rows("m.csv", "a,b\n").unwrap_err().to_string();
        assert!(e.contains("line 1"), "{e}");
    }

    #[test]
    fn the_process_cpu_clock_counts_work() {
        let before = process_cpu_seconds().expect("a CPU clock on this platform");
        // Spin until the clock moves: a stopped clock would spin to the test's timeout.
        let mut x = 0u64;
        while process_cpu_seconds().unwrap() <= before {
            x = std::hint::black_box(x.wrapping_mul(31).wrapping_add(7));
        }
        assert!(process_cpu_seconds().unwrap() > before);
    }
}
