//! What a new user sees first: `--help` with examples and value lists, each subcommand's
//! own defaults, the renamed `--scans` flags (old spelling kept for one release), a folder
//! of point files, and whether the real-data tests ran.

use crate::util::*;

const SUBCOMMANDS: [&str; 9] = [
    "stats",
    "insert",
    "query",
    "approximate3d",
    "approximate-poly",
    "compare",
    "simulate",
    "convert",
    "diff",
];

fn help(sub: &str) -> String {
    ok(&rmap(&[sub, "--help"]))
}

/// The `--help` line of `flag` (its help text follows on the same line in short help).
fn flag_line(text: &str, flag: &str) -> String {
    let at = text.find(flag).unwrap_or_else(|| panic!("{flag} not in help:\n{text}"));
    text[at..].lines().next().unwrap_or_default().to_owned()
}

#[test]
fn every_subcommand_shows_examples_that_parse() {
    for sub in SUBCOMMANDS {
        let text = help(sub);
        let examples: Vec<&str> = text
            .split("Examples:")
            .nth(1)
            .unwrap_or_else(|| panic!("{sub} --help has no examples:\n{text}"))
            .lines()
            .filter(|l| l.trim_start().starts_with(&format!("rmap {sub} ")))
            .collect();
        assert!(examples.len() >= 2, "{sub}: {examples:?}");
        for e in examples {
            // Each example is a valid command line: clap accepts its flags (`--help` appended
            // stops before any file is read).
            let words: Vec<&str> = e
                .split_whitespace()
                .skip(1)
                .take_while(|w| *w != ">" && !w.starts_with('('))
                .collect();
            let mut args = words.clone();
            args.push("--help");
            ok(&rmap(&args));
        }
    }
}

#[test]
fn structures_are_listed_where_one_is_chosen() {
    for sub in ["insert", "convert"] {
        let text = help(sub);
        assert!(text.contains("[possible values: octree, hash, kdtree, rtree]"), "{sub}:\n{text}");
    }
    fails(&rmap(&["insert", "x.xyz", "--structure", "btree"]), 2, &["btree", "octree"]);
}

#[test]
fn compare_shows_its_own_defaults_not_the_simulators() {
    let compare = ok(&rmap(&["compare", "-h"]));
    let simulate = ok(&rmap(&["simulate", "-h"]));
    assert!(flag_line(&compare, "--beams").contains("[default: 16]"), "{compare}");
    assert!(flag_line(&simulate, "--beams").contains("[default: 32]"), "{simulate}");
    assert!(flag_line(&compare, "--max-scans").contains("[default: 6; --full: 40]"));
    assert!(flag_line(&simulate, "--range").contains("[default: 60]"));
    assert!(!compare.contains("simulate:"), "{compare}");
}

#[test]
fn the_old_scans_spelling_still_works_for_one_release() {
    // A count in simulate (now --max-scans): the same scans either way.
    let dir = TestDir::new();
    let (a, b) = (dir.join("a"), dir.join("b"));
    let sim = |out: &std::path::Path, flag: &str| {
        ok(&rmap(&["simulate", "--out", out.to_str().unwrap(), flag, "1", "--beams", "8"]))
    };
    assert_eq!(sim(&a, "--scans"), sim(&b, "--max-scans"));
    assert_eq!(dir.listing(), ["a", "b"]);
    // A range in stats (now --scan-range).
    let xyz = dir.create("p.xyz", "0 0 0\n1 1 1\n");
    assert_eq!(
        ok(&rmap(&["stats", xyz.to_str().unwrap(), "--scans", "0"])),
        ok(&rmap(&["stats", xyz.to_str().unwrap(), "--scan-range", "0"]))
    );
    // The new names are the ones shown.
    assert!(help("stats").contains("--scan-range <A..B>") && !help("stats").contains("--scans "));
    assert!(help("simulate").contains("--max-scans <N>"));
}

#[test]
fn a_folder_of_point_files_is_one_csv_row_after_one_header() {
    let dir = TestDir::new();
    dir.create("clouds/a.xyz", "0 0 0\n1 2 3\n");
    dir.create("clouds/b.xyz", "4 4 4\n");
    let folder = format!("{}/", dir.join("clouds").display());
    let out = ok(&rmap(&["stats", &folder, "--format", "csv"]));
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), 2, "{out}");
    assert!(lines[0].starts_with("path,format,points,skipped,scans,"), "{out}");
    // Both files read: 3 points in 2 scans, bounds over both.
    assert!(
        lines[1].starts_with(&format!(
            "{folder},xyz,3,0,2,0.000000,0.000000,0.000000,4.000000,4.000000,4.000000,"
        )),
        "{out}"
    );
}

/// Shown as `ignored, real data missing ...` in `cargo test`'s output (and counted in its
/// summary line) when the build found no real data: every test that needs it passed
/// without checking anything. build.rs sets the cfg; CI fails instead (rmap-testdata).
#[test]
#[cfg_attr(
    rmap_data_missing,
    ignore = "real data missing (set RMAP_DATA): the real-data tests of this binary returned early"
)]
fn real_data_tests_ran() {
    assert!(data_dir().is_some(), "build.rs found the real data; the tests do not");
}

#[test]
fn an_input_that_fails_leaves_no_csv_header_behind() {
    // Before, the header was printed first and then the folder was rejected.
    let dir = TestDir::new();
    dir.create("docs/readme.md", "not a scan\n");
    let folder = dir.join("docs");
    let o = rmap(&["stats", folder.to_str().unwrap(), "--format", "csv"]);
    fails(&o, 1, &["holds no scans"]);
    assert_eq!(stdout(&o), "", "a header without rows");
}
