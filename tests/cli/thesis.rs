//! CLI tests of `rmap compare --thesis` / `--experiment`: the thesis's figures, each with
//! its quote, rmap's measurement and a verdict, written figure by figure.

#[allow(unused_imports)]
use crate::util::*;

/// A data folder holding only the bunny (linked from the real data): figures on the bunny
/// run, figures on the 3DTK scans fail for want of data.
fn bunny_only(d: &TestDir) -> Option<String> {
    let bunny = data("stanford_bunny/bun_zipper.ply")?;
    let dir = d.join("data/stanford_bunny");
    std::fs::create_dir_all(&dir).unwrap();
    std::os::unix::fs::symlink(bunny, dir.join("bun_zipper.ply")).unwrap();
    Some(d.join("data").to_string_lossy().into_owned())
}

fn section<'a>(report: &'a str, figure: &str) -> &'a str {
    let start = report
        .find(&format!("\n## {figure} — "))
        .unwrap_or_else(|| panic!("no section for {figure} in:\n{report}"));
    let rest = &report[start + 1..];
    let end = rest[1..].find("\n## ").map_or(rest.len(), |i| i + 1);
    &rest[..end]
}

#[test]
fn selection_keeps_every_figure_that_ran_when_one_fails() {
    let d = TestDir::new();
    let Some(data_dir) = bunny_only(&d) else { return };
    let out = d.join("o").to_string_lossy().into_owned();
    // fig3.13 needs the 3DTK scans, absent here: it fails between figures that run.
    let o = rmap(&[
        "compare",
        "--experiment",
        "fig2.7,fig3.13,fig3.7,fig4.4",
        "--quick",
        "--repeat",
        "1",
        "--no-plots",
        "--data",
        &data_dir,
        "--out",
        &out,
    ]);
    let err = fails(&o, 1, &["fig3.13", "data not found", "uos_3dtk"]);
    assert!(err.contains("4 figures"), "{err}");
    let report = std::fs::read_to_string(d.join("o/report.md")).unwrap();
    // The thesis's own words (chapter 2, 3.2 and 4.1), quoted.
    for (figure, quote) in [
        ("Fig. 2.7", "The insert times for the hash table are remarkably low"),
        ("Fig. 3.7", "leading from a coarse to a finer approximation"),
        ("Fig. 4.4", "the time increases linearly with respect to the number of circles"),
    ] {
        let s = section(&report, figure);
        assert!(s.contains("**Thesis:** “") && s.contains(quote), "{figure}: no quote in\n{s}");
        assert!(
            s.contains("**Verdict: agrees**") || s.contains("**Verdict: differs**"),
            "{figure}: no verdict in\n{s}"
        );
        // Every check says which predicate was checked and whether it held.
        assert!(s.contains("Checked: "), "{figure}: no predicate in\n{s}");
        assert!(s.contains(" holds.") || s.contains("does not hold."), "{figure}\n{s}");
    }
    // The measurements: the quick sweeps' values as table rows.
    assert!(section(&report, "Fig. 2.7").contains("| octree | 10000 |"), "{report}");
    assert!(section(&report, "Fig. 3.7").contains("| bunny | 0.98 |"), "{report}");
    assert!(section(&report, "Fig. 4.4").contains("| γ = 10 mm² | 20 |"), "{report}");
    let failed = section(&report, "Fig. 3.13");
    assert!(failed.contains("**Verdict: not measured** — data not found"), "{failed}");
    assert!(report.contains("| Fig. 3.13 | not measured"), "summary table:\n{report}");

    // The rows of the figures that ran, none of the one that failed.
    let csv = std::fs::read_to_string(d.join("o/thesis.csv")).unwrap();
    assert_eq!(csv.lines().next(), Some("figure,line,parameter,x,metric,unit,repeat,value"));
    for (fig, probe) in [
        ("fig2.7", "fig2.7,octree,points,10000,insert_s,s,1,"),
        ("fig3.7", "fig3.7,bunny,epsilon,0.98,rectangles,count,1,"),
        ("fig4.4", "fig4.4,γ = 10 mm²,circles,20,approx_s,s,1,"),
    ] {
        assert!(csv.lines().any(|l| l.starts_with(probe)), "{fig}: no {probe} in\n{csv}");
    }
    assert!(!csv.lines().any(|l| l.starts_with("fig3.13,")), "{csv}");
    // The bunny's rectangle count is the one approximate3d gives for the same ε and ω.
    let bunny = data("stanford_bunny/bun_zipper.ply").unwrap();
    let a = ok(&rmap(&["approximate3d", &bunny, "--epsilon", "0.98", "--omega", "1e-9"]));
    let count: String = csv
        .lines()
        .find(|l| l.starts_with("fig3.7,bunny,epsilon,0.98,rectangles,"))
        .and_then(|l| l.rsplit(',').next())
        .unwrap()
        .to_owned();
    let theirs = a
        .lines()
        .find_map(|l| l.strip_prefix("rectangles"))
        .map(|v| v.trim().to_owned())
        .unwrap_or_else(|| panic!("no rectangles line in\n{a}"));
    assert_eq!(count, theirs, "thesis.csv against approximate3d");
}

#[test]
fn bad_thesis_flags_are_usage_errors() {
    let d = TestDir::new();
    let out = d.join("o").to_string_lossy().into_owned();
    fails(&rmap(&["compare", "--experiment", "fig9.9", "--out", &out]), 2, &["fig9.9", "fig2.7"]);
    fails(&rmap(&["compare", "--quick", "--out", &out]), 2, &["--thesis"]);
    fails(&rmap(&["compare", "--thesis", "--quick", "--full", "--out", &out]), 2, &["--full"]);
    fails(&rmap(&["compare", "--thesis", "--res", "0.2", "--out", &out]), 2, &["--res"]);
    assert!(!d.join("o").exists(), "a usage error writes nothing");
}
