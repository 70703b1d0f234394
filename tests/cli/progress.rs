//! Long runs: `insert --metrics-per-scan`, progress bars on a terminal only, `--quiet`; and
//! what a terminal is not sent (a binary map).

use crate::util::*;

const PER_SCAN_HEADER: &str = "scan,points,seconds,cells,occupied,free,bytes,cpu_seconds";

/// A small simulated drive (3DTK folder) in `dir/drive`; returns the folder and the
/// simulator's own points per scan (its stdout, independent of rmap's reader).
fn drive(dir: &TestDir, scans: usize) -> (String, Vec<u64>) {
    let out = dir.join("drive");
    let n = scans.to_string();
    let table = ok(&rmap(&[
        "simulate",
        "--out",
        out.to_str().unwrap(),
        "--scans",
        &n,
        "--beams",
        "8",
        "--step",
        "2",
        "--range",
        "30",
    ]));
    // scan,x,y,z,heading_deg,rays,misses,points
    let points = table.lines().skip(1).map(|l| l.rsplit(',').next().unwrap().parse().unwrap());
    (out.to_str().unwrap().to_owned(), points.collect())
}

/// The rows of a per-scan CSV, after checking its header.
fn per_scan_rows(text: &str) -> Vec<Vec<String>> {
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(PER_SCAN_HEADER));
    lines.map(|l| l.split(',').map(str::to_owned).collect()).collect()
}

/// Every column but `seconds` and `cpu_seconds` (the timing columns).
fn without_seconds(rows: &[Vec<String>]) -> Vec<Vec<String>> {
    rows.iter()
        .map(|r| {
            r.iter()
                .enumerate()
                .filter(|(i, _)| ![2, 7].contains(i))
                .map(|(_, v)| v.clone())
                .collect()
        })
        .collect()
}

#[test]
fn metrics_per_scan_has_a_row_per_scan_ending_at_the_final_map() {
    let dir = TestDir::new();
    let (drive, sim_points) = drive(&dir, 5);
    assert_eq!(sim_points.len(), 5);
    let per_scan = dir.join("per_scan.csv");
    let metrics = dir.join("m.csv");
    let dump = dir.join("cells.csv");
    let run = |per_scan: &std::path::Path| {
        ok(&rmap(&[
            "insert",
            &drive,
            "--res",
            "0.5",
            "--structure",
            "hash",
            "--metrics-per-scan",
            per_scan.to_str().unwrap(),
            "--metrics",
            metrics.to_str().unwrap(),
            "--dump",
            dump.to_str().unwrap(),
            "--dump-free",
        ]))
    };
    run(&per_scan);
    let rows = per_scan_rows(&std::fs::read_to_string(&per_scan).unwrap());
    assert_eq!(rows.len(), 5, "one row per scan");
    let int = |r: &Vec<String>, i: usize| r[i].parse::<u64>().unwrap();
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r.len(), 8);
        assert_eq!(int(r, 0), i as u64);
        assert_eq!(int(r, 1), sim_points[i], "scan {i}: the simulator's point count");
        // Fixed formatting: six decimals, wall and CPU seconds.
        for c in [2, 7] {
            assert_eq!(r[c].split('.').nth(1).map(str::len), Some(6), "{}", r[c]);
        }
        assert_eq!(int(r, 3), int(r, 4) + int(r, 5), "cells = occupied + free");
    }
    // Full free space only adds cells: the map grows (or stays) scan by scan.
    assert!(rows.windows(2).all(|w| int(&w[1], 3) >= int(&w[0], 3)));
    // The last row is the final map: its cells are the dump's rows (free ones included)
    // and agree with the run's metrics row.
    let last = rows.last().unwrap();
    let dump_text = std::fs::read_to_string(&dump).unwrap();
    let dumped = dump_text.lines().count() as u64 - 1;
    let occupied_dumped = dump_text.lines().filter(|l| l.ends_with(",occupied")).count() as u64;
    assert_eq!(int(last, 3), dumped);
    assert_eq!(int(last, 4), occupied_dumped);
    let m = std::fs::read_to_string(&metrics).unwrap();
    // structure,resolution,scans,points,cells,occupied,free,insert_seconds,memory_bytes
    let m: Vec<&str> = m.lines().nth(1).unwrap().split(',').collect();
    assert_eq!(m[2], "5");
    assert_eq!(m[3].parse::<u64>().unwrap(), sim_points.iter().sum::<u64>());
    assert_eq!(&m[4..7], &last[3..6]);
    assert_eq!(m[8], last[6], "bytes");
    // Deterministic but for the seconds column.
    let again = dir.join("again.csv");
    run(&again);
    let rows2 = per_scan_rows(&std::fs::read_to_string(&again).unwrap());
    assert_eq!(without_seconds(&rows), without_seconds(&rows2));
}

#[test]
fn metrics_per_scan_to_stdout_moves_the_summary_to_stderr() {
    let dir = TestDir::new();
    let (drive, _) = drive(&dir, 2);
    let o = rmap(&["insert", &drive, "--res", "0.5", "--metrics-per-scan", "-"]);
    let out = ok(&o);
    assert_eq!(per_scan_rows(&out).len(), 2, "{out}");
    let err = stderr(&o);
    assert!(err.starts_with("structure,resolution,scans,"), "{err}");
    // With --quiet that summary goes too.
    let o = rmap(&["insert", &drive, "--res", "0.5", "--metrics-per-scan", "-", "--quiet"]);
    assert_eq!(per_scan_rows(&ok(&o)).len(), 2);
    assert_eq!(stderr(&o), "");
    // Two outputs on stdout cannot both be read.
    let map = dir.join("m.rmap");
    let o = rmap(&["insert", &drive, "--out", "-", "--metrics-per-scan", "-"]);
    fails(&o, 2, &["--metrics-per-scan", "-"]);
    assert!(o.stdout.is_empty());
    let o = rmap(&[
        "insert",
        &drive,
        "--out",
        map.to_str().unwrap(),
        "--metrics-per-scan",
        map.to_str().unwrap(),
    ]);
    fails(&o, 2, &["both write"]);
    assert!(!map.exists());
}

#[test]
fn a_failed_insert_leaves_no_per_scan_file() {
    let dir = TestDir::new();
    let (drive, _) = drive(&dir, 2);
    let per_scan = dir.join("p.csv");
    // A far point needs --offset: the run fails after reading, before any output appears.
    let far = dir.create("far.xyz", "1 2 3\n1e9 0 0\n");
    let o = rmap(&[
        "insert",
        &drive,
        far.to_str().unwrap(),
        "--origin",
        "0,0,0",
        "--metrics-per-scan",
        per_scan.to_str().unwrap(),
    ]);
    fails(&o, 1, &["far.xyz"]);
    assert!(!per_scan.exists());
}

#[test]
fn piped_runs_print_nothing_on_stderr() {
    let dir = TestDir::new();
    let (drive, _) = drive(&dir, 3);
    let map = dir.join("m.rmap");
    // The test harness pipes stderr: no bar, no escape sequence, nothing at all.
    for args in [
        vec!["insert", &drive, "--res", "0.5", "--out", map.to_str().unwrap()],
        vec!["stats", &drive],
        vec!["approximate3d", &drive],
    ] {
        let o = rmap(&args);
        ok(&o);
        assert_eq!(stderr(&o), "", "rmap {}", args.join(" "));
    }
}

#[test]
fn compare_plots_per_scan_files_and_is_quiet_when_asked() {
    let dir = TestDir::new();
    let (drive, _) = drive(&dir, 3);
    let per_scan = dir.join("hash.csv");
    ok(&rmap(&[
        "insert",
        &drive,
        "--res",
        "0.5",
        "--structure",
        "hash",
        "--metrics-per-scan",
        per_scan.to_str().unwrap(),
    ]));
    let out = dir.join("cmp");
    let o = rmap(&[
        "compare",
        "--per-scan",
        per_scan.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    ok(&o);
    assert_eq!(stderr(&o), "");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    if report.contains("plots/per_scan.svg") {
        let svg = std::fs::read_to_string(out.join("plots/per_scan.svg")).unwrap();
        assert!(svg.contains("hash") && svg.contains("Insert time per scan"));
    } else {
        // No font on this machine: the plot is skipped (and, being quiet, not said).
        assert!(!out.join("plots/per_scan.svg").exists());
    }
    // A per-scan file that is not one fails before any work, naming file and line.
    let bad = dir.create("bad.csv", "scan,points\n");
    let o = rmap(&["compare", "--per-scan", bad.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    fails(&o, 1, &["bad.csv", "line 1"]);
}

/// Run `rmap args...` on a pseudo-terminal (util-linux `script`), asserting success and
/// returning everything it drew there; `None` where `script` is missing.
fn on_terminal(args: &[&str]) -> Option<String> {
    let (code, shown) = ended_on_terminal(args)?;
    assert_eq!(code, Some(0), "{shown}");
    Some(shown)
}

/// [`on_terminal`] whatever the exit code: the code (`script -e` passes it on) and what was
/// drawn.
fn ended_on_terminal(args: &[&str]) -> Option<(Option<i32>, String)> {
    let bin = env!("CARGO_BIN_EXE_rmap");
    let command = std::iter::once(bin)
        .chain(args.iter().copied())
        .map(|a| format!("'{}'", a.replace('\'', r"'\''")))
        .collect::<Vec<_>>()
        .join(" ");
    // The pseudo-terminal has no size until given one (a bar is cut to the width: none).
    let command = format!("stty cols 120 rows 40; exec {command}");
    let o = std::process::Command::new("script")
        .args(["-qec", &command, "/dev/null"])
        .env("TERM", "xterm")
        .output()
        .ok()?;
    Some((o.status.code(), String::from_utf8_lossy(&o.stdout).into_owned()))
}

#[test]
fn a_terminal_gets_a_bar_unless_quiet() {
    let dir = TestDir::new();
    let (drive, _) = drive(&dir, 4);
    let map = dir.join("m.rmap");
    let args = ["insert", &drive, "--res", "0.5", "--out", map.to_str().unwrap(), "--threads", "1"];
    let Some(shown) = on_terminal(&args) else {
        eprintln!("skipped: no `script` to run rmap on a terminal");
        return;
    };
    // The bar counts scans of the total (drawn at least once before it is cleared).
    assert!(shown.contains("/4 scans"), "{shown:?}");
    let mut quiet = args.to_vec();
    quiet.push("--quiet");
    let shown = on_terminal(&quiet).unwrap();
    assert!(!shown.contains("/4 scans") && !shown.contains('\x1b'), "{shown:?}");
    // What is left is the summary row on the terminal's stdout.
    assert!(shown.starts_with("structure,resolution,"), "{shown:?}");
}

#[test]
fn a_map_is_not_written_to_a_terminal() {
    let dir = TestDir::new();
    let (drive, _) = drive(&dir, 2);
    let Some((code, shown)) = ended_on_terminal(&["insert", &drive, "--res", "0.5", "--out", "-"])
    else {
        eprintln!("skipped: no `script` to run rmap on a terminal");
        return;
    };
    assert_eq!(code, Some(2), "{shown}");
    assert!(shown.contains("--out -: the map is binary and stdout is a terminal"), "{shown}");
    assert!(!shown.contains("RMAPOCC"), "{shown:?}");
    // Off a terminal the same command writes the map.
    let o = rmap(&["insert", &drive, "--res", "0.5", "--out", "-"]);
    assert!(o.status.success() && o.stdout.starts_with(b"RMAPOCC\0"), "{}", stderr(&o));
}
