//! CLI tests of bad inputs (issue 9): they end, fail with one line naming the input, or
//! warn, instead of hanging, exiting 0 on nothing, or reading silently wrong.

use std::process::Output;
use std::time::Duration;

use crate::need_data;
use crate::util::*;

/// Run `rmap args...` with `stdin`, killed after 60 s (a hang fails the test).
fn run(args: &[&str], stdin: impl Into<Vec<u8>>) -> Output {
    let out = rmap_cmd()
        .args(args)
        .write_stdin(stdin.into())
        .timeout(Duration::from_secs(60))
        .output()
        .expect("run rmap");
    assert!(out.status.code().is_some(), "rmap {args:?} was killed (hangs?): {}", stderr(&out));
    out
}

/// The one stderr line, asserting there is exactly one.
#[track_caller]
fn one_line(o: &Output) -> String {
    let err = stderr(o);
    assert_eq!(err.lines().count(), 1, "not one line:\n{err}");
    err
}

fn ascii_ply(declared: usize, body: &str) -> String {
    format!(
        "ply\nformat ascii 1.0\nelement vertex {declared}\nproperty float x\nproperty float y\nproperty float z\nend_header\n{body}"
    )
}

#[test]
fn only_non_finite_points_end_and_fail_or_warn() {
    let dir = TestDir::new();
    let nan = dir.create("nan.xyz", "nan nan nan\ninf 0 0\n1 nan 2\n");
    let nan = nan.to_str().unwrap();
    let reason = format!("{nan}: no finite points (3 non-finite dropped)");
    // stats still prints its row, and warns.
    let o = run(&["stats", nan], "");
    let out = ok(&o);
    assert!(out.contains("points     0") && out.contains("skipped    3"), "{out}");
    assert!(stderr(&o).contains(&format!("rmap: warning: {reason}")), "{}", stderr(&o));
    // The commands that build something fail, and write nothing.
    let map = dir.join("m.rmap");
    let o = run(&["insert", nan, "--out", map.to_str().unwrap()], "");
    fails(&o, 1, &[&reason]);
    assert_eq!(one_line(&o), format!("rmap: error: {reason}\n"));
    assert!(!map.exists(), "insert wrote a map from no points");
    let cuboids = dir.join("c.csv");
    let o = run(&["approximate3d", nan, "--out", cuboids.to_str().unwrap()], "");
    fails(&o, 1, &[&reason]);
    one_line(&o);
    assert!(!cuboids.exists());
    // query --points, on a map made from one good point.
    let good = dir.create("good.xyz", "1 1 1\n");
    ok(&run(
        &["insert", "--origin", "0,0,0", good.to_str().unwrap(), "--out", map.to_str().unwrap()],
        "",
    ));
    let o = run(&["query", map.to_str().unwrap(), "--points", nan], "");
    fails(&o, 1, &[&reason]);
    one_line(&o);
    // From stdin too.
    let o = run(&["insert", "-", "--out", map.to_str().unwrap()], "nan nan nan\n");
    fails(&o, 1, &["<stdin>: no finite points (1 non-finite dropped)"]);
}

#[test]
fn a_folder_names_the_files_its_non_finite_points_came_from() {
    let dir = TestDir::new();
    let scans = dir.join("scans");
    std::fs::create_dir(&scans).unwrap();
    // The non-finite points of 1.xyz are its last lines: counted against it, not 2.xyz.
    for (name, body) in [
        ("0.xyz", "1 1 1\n"),
        ("1.xyz", "1 1 1\nnan 0 0\n0 inf 0\n"),
        ("2.xyz", "2 2 2\n"),
        ("3.xyz", "nan nan nan\n3 3 3\n"),
    ] {
        std::fs::write(scans.join(name), body).unwrap();
    }
    let s = scans.to_str().unwrap();
    let o = run(&["stats", s], "");
    ok(&o);
    let want = format!(
        "rmap: warning: {s}: dropped 3 non-finite points (NaN/Inf) in 2 of 4 scans: 1.xyz 2, 3.xyz 1; --strict rejects them\n"
    );
    assert_eq!(stderr(&o), want);
    // Commands that build from the points give the same line.
    let map = dir.join("m.rmap");
    let o = run(&["insert", s, "--no-rays", "--out", map.to_str().unwrap()], "");
    ok(&o);
    assert_eq!(stderr(&o), want);
}

#[test]
fn a_scan_range_that_selects_nothing_fails_or_warns() {
    let graph = need_data!("octomap/spherical_scan.graph");
    let dir = TestDir::new();
    let map = dir.join("m.rmap");
    let want = format!("--scan-range 5..6 selects no scan of {graph} (it has 1)");
    let o = run(&["insert", &graph, "--scan-range", "5", "--out", map.to_str().unwrap()], "");
    fails(&o, 1, &[&want]);
    one_line(&o);
    assert!(!map.exists());
    let o = run(&["approximate3d", &graph, "--scan-range", "5"], "");
    fails(&o, 1, &[&want]);
    // `--scans`, the old spelling, still reads as `--scan-range` for this release.
    let o = run(&["stats", &graph, "--scans", "5"], "");
    let out = ok(&o);
    assert!(out.contains("points     0") && out.contains("scans      0"), "{out}");
    assert!(stderr(&o).contains(&format!("rmap: warning: {want}")), "{}", stderr(&o));
    // The range that holds the node reads it.
    let out = ok(&run(&["stats", &graph, "--scan-range", "0"], ""));
    assert!(out.contains("points     10201"), "{out}");
}

#[test]
fn headers_that_under_declare_warn_or_fail_under_strict() {
    let dir = TestDir::new();
    let ply = dir.create("lie.ply", ascii_ply(1, "1 2 3\n4 5 6\n"));
    let ply = ply.to_str().unwrap();
    let o = run(&["stats", ply], "");
    let out = ok(&o);
    assert!(out.contains("points     1"), "{out}");
    let err = one_line(&o);
    assert!(
        err.starts_with(&format!("rmap: warning: {ply}: line 9: "))
            && err.contains("declares 1 vertex records, the file holds 2"),
        "{err}"
    );
    let o = run(&["stats", "--strict", ply], "");
    fails(&o, 1, &[&format!("{ply}: line 9: "), "declares 1 vertex", "--strict"]);
    one_line(&o);
    // The --strict help says so.
    let help = ok(&run(&["stats", "--help"], ""));
    assert!(help.contains("fewer records than the file holds"), "{help}");
}

#[test]
fn first_lines_boms_and_headers() {
    let dir = TestDir::new();
    let bom = dir.create("bom.xyz", "\u{feff}1 2 3\n4 5 6\n");
    let out = ok(&run(&["stats", bom.to_str().unwrap()], ""));
    assert!(out.contains("points     2"), "{out}");
    let bad = dir.create("bad.xyz", "1.0 2.0 abc\n1 2 3\n");
    let o = run(&["stats", bad.to_str().unwrap()], "");
    fails(&o, 1, &[&format!("{}: line 1: ", bad.display()), "not a header"]);
    let named = dir.create("named.csv", "X,Y,Z,intensity\n1,2,3,4\n");
    let out = ok(&run(&["stats", named.to_str().unwrap()], ""));
    assert!(out.contains("points     1") && out.contains("header: X,Y,Z,intensity"), "{out}");
}

#[test]
fn endless_lines_are_an_error_not_a_memory_hog() {
    let o = run(&["stats", "-"], vec![0u8; 3 << 20]);
    fails(&o, 1, &["<stdin>: line 1: binary data"]);
    one_line(&o);
    let o = run(&["stats", "-"], vec![b'5'; 3 << 20]);
    fails(&o, 1, &["<stdin>: line 1: line longer than 1048576 bytes"]);
    one_line(&o);
}

#[test]
fn a_graph_on_stdin_is_spilled_and_cleaned_up() {
    let graph = need_data!("octomap/spherical_scan.graph");
    let bytes = std::fs::read(&graph).unwrap();
    let tmp = TestDir::new();
    let o = rmap_cmd()
        .args(["stats", "--input-format", "graph", "-"])
        .env("TMPDIR", tmp.path())
        .write_stdin(bytes)
        .timeout(Duration::from_secs(60))
        .output()
        .unwrap();
    let out = ok(&o);
    assert!(out.contains("points     10201") && out.contains("path       <stdin>"), "{out}");
    assert_eq!(tmp.listing(), Vec::<String>::new(), "the spilled copy is left behind");
}

#[cfg(unix)]
#[test]
fn missing_files_and_symlink_loops_are_told_apart() {
    let dir = TestDir::new();
    let missing = dir.join("missing.xyz");
    let o = run(&["stats", missing.to_str().unwrap()], "");
    fails(&o, 1, &[&format!("{}: no such file or directory", missing.display())]);
    assert!(!stderr(&o).contains("entity not found"));
    let (a, b) = (dir.join("a.xyz"), dir.join("b.xyz"));
    std::os::unix::fs::symlink(&b, &a).unwrap();
    std::os::unix::fs::symlink(&a, &b).unwrap();
    let o = run(&["insert", a.to_str().unwrap()], "");
    fails(&o, 1, &[&format!("{}: too many levels of symbolic links", a.display()), "symlink loop"]);
    one_line(&o);
}

#[test]
fn a_3dmatch_log_is_named() {
    let dir = TestDir::new();
    let log = dir.create("poses.log", "0 1 60\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n");
    let o = run(&["stats", log.to_str().unwrap()], "");
    fails(&o, 1, &["not an OctoMap log (it looks like a 3DMatch/Redwood pose log"]);
    one_line(&o);
}
