//! The bad-input corpus: every case of fixtures/bad/cases.tsv, run through the binary.
//!
//! A case is one tab-separated line: the fixture file, the arguments (`{}` is the fixture's
//! path, `{out}` a path in a fresh temp dir that must not exist after a failure), the
//! expected exit code, and the expected start of stderr's first line (`{}` again the
//! path). Lines starting with `#` are notes. Each case must also fail with exactly one
//! stderr line (warnings aside), no panic, and no output file left behind.

use crate::util::{TestDir, rmap};

const MANIFEST: &str = "fixtures/bad/cases.tsv";

struct Case {
    line: usize,
    /// A `#pending` case: rmap answers it wrongly today; checked for form, not run.
    pending: bool,
    file: String,
    args: String,
    code: i32,
    first_line: String,
}

fn cases() -> Vec<Case> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(MANIFEST);
    let text = std::fs::read_to_string(&path).expect("read the manifest");
    let mut out = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let (pending, raw) = match raw.strip_prefix("#pending\t") {
            Some(rest) => (true, rest),
            None => (false, raw),
        };
        if raw.trim().is_empty() || raw.starts_with('#') {
            continue;
        }
        let cols: Vec<&str> = raw.split('\t').collect();
        assert_eq!(cols.len(), 4, "{MANIFEST}:{}: expected 4 tab-separated columns", i + 1);
        out.push(Case {
            line: i + 1,
            pending,
            file: cols[0].to_owned(),
            args: cols[1].to_owned(),
            code: cols[2].parse().unwrap_or_else(|_| panic!("{MANIFEST}:{}: exit code", i + 1)),
            first_line: cols[3].to_owned(),
        });
    }
    out
}

#[test]
fn every_bad_input_fails_with_its_one_line_error() {
    let cases = cases();
    assert!(cases.len() >= 20, "the manifest lost cases: {}", cases.len());
    let mut failures = Vec::new();
    let mut ran = 0;
    for case in &cases {
        let fixture = format!("fixtures/bad/{}", case.file);
        assert!(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(&fixture).exists(),
            "{MANIFEST}:{}: no fixture {fixture}",
            case.line
        );
        if case.pending {
            continue;
        }
        ran += 1;
        let dir = TestDir::new();
        let out_path = dir.join("out").to_string_lossy().into_owned();
        let args: Vec<String> = case
            .args
            .split_whitespace()
            .map(|a| a.replace("{out}", &out_path).replace("{}", &fixture))
            .collect();
        let argv: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = rmap(&argv);
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        let errors: Vec<&str> = err.lines().filter(|l| !l.starts_with("rmap: warning: ")).collect();
        let want = case.first_line.replace("{}", &fixture);
        let mut why = Vec::new();
        if o.status.code() != Some(case.code) {
            why.push(format!("exit {:?}, expected {}", o.status.code(), case.code));
        }
        if !errors.first().is_some_and(|l| l.starts_with(&want)) {
            why.push(format!("first line does not start with {want:?}"));
        }
        if errors.len() != 1 {
            why.push(format!("{} error lines, expected 1", errors.len()));
        }
        if err.contains("panicked") {
            why.push("panicked".to_owned());
        }
        if std::path::Path::new(&out_path).exists() {
            why.push("left an output file".to_owned());
        }
        if !why.is_empty() {
            failures.push(format!(
                "{MANIFEST}:{} rmap {}: {}\n    stderr: {}",
                case.line,
                args.join(" "),
                why.join("; "),
                err.trim_end().replace('\n', "\n            ")
            ));
        }
    }
    assert!(failures.is_empty(), "{} of {ran} cases:\n{}", failures.len(), failures.join("\n"));
}
