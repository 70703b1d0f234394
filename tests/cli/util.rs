//! The CLI test harness: a temp dir per test, a command wrapper, real-data lookup.

#![allow(dead_code)]

pub use rmap_testdata::data_dir;
use std::path::{Path, PathBuf};
use std::process::Output;
use std::time::{Duration, Instant};

/// Every structure's `--structure` name, from the one list the binary takes them from.
pub fn structures() -> Vec<&'static str> {
    rmap_map::Structure::ALL.iter().map(|s| s.name()).collect()
}

/// A fresh temporary directory, removed when dropped.
pub struct TestDir {
    dir: tempfile::TempDir,
}

impl TestDir {
    /// A new empty directory.
    pub fn new() -> TestDir {
        TestDir { dir: tempfile::Builder::new().prefix("rmap-cli-").tempdir().expect("tempdir") }
    }

    /// The directory's path.
    pub fn path(&self) -> &Path {
        self.dir.path()
    }

    /// `name` inside the directory.
    pub fn join(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    /// Write `contents` to `name` and return its path.
    pub fn create(&self, name: &str, contents: impl AsRef<[u8]>) -> PathBuf {
        let p = self.join(name);
        if let Some(parent) = p.parent() {
            std::fs::create_dir_all(parent).expect("mkdir");
        }
        std::fs::write(&p, contents).expect("write");
        p
    }

    /// The names of the files in the directory, sorted.
    pub fn listing(&self) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(self.path())
            .expect("read_dir")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }
}

/// How long one `rmap` run may take before the harness kills it, so a hang fails the
/// test instead of stalling CI: `RMAP_TEST_TIMEOUT` seconds, 120 by default.
pub fn timeout() -> Duration {
    let secs = std::env::var("RMAP_TEST_TIMEOUT")
        .ok()
        .map(|v| v.trim().parse::<f64>().expect("RMAP_TEST_TIMEOUT is a number of seconds"))
        .unwrap_or(120.0);
    Duration::from_secs_f64(secs)
}

/// An `rmap` command, run from the workspace root, killed after [`timeout`].
///
/// Every CLI test goes through here: assert_cmd kills the child at the deadline and
/// reports it as killed by a signal, which [`ok`] and [`fails`] then name as a timeout.
pub fn rmap_cmd() -> assert_cmd::Command {
    rmap_cmd_with_timeout(timeout())
}

/// [`rmap_cmd`] with its own time limit.
pub fn rmap_cmd_with_timeout(limit: Duration) -> assert_cmd::Command {
    let mut c = assert_cmd::Command::new(env!("CARGO_BIN_EXE_rmap"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c.timeout(limit);
    c
}

/// Run `rmap args...`, returning its output (whatever the exit code). Panics, naming the
/// command, when it runs past [`timeout`].
#[track_caller]
pub fn rmap(args: &[&str]) -> Output {
    run_limited(args, timeout())
}

/// [`rmap`] with its own time limit.
#[track_caller]
pub fn run_limited(args: &[&str], limit: Duration) -> Output {
    finish(args, rmap_cmd_with_timeout(limit).args(args), limit)
}

/// [`rmap`] with `stdin` as its standard input.
#[track_caller]
pub fn rmap_with_stdin(args: &[&str], stdin: impl Into<Vec<u8>>) -> Output {
    let limit = timeout();
    finish(args, rmap_cmd_with_timeout(limit).args(args).write_stdin(stdin.into()), limit)
}

/// Run `cmd` (`rmap args...`), panicking when it ran past `limit`.
#[track_caller]
fn finish(args: &[&str], cmd: &mut assert_cmd::Command, limit: Duration) -> Output {
    let start = Instant::now();
    let out = cmd.output().expect("run rmap");
    if timed_out(&out, start.elapsed(), limit) {
        panic!(
            "rmap {} timed out after {:.0} s (a hang?)\n~~~ stderr ~~~\n{}",
            args.join(" "),
            limit.as_secs_f64(),
            stderr(&out)
        );
    }
    out
}

/// True when the run was killed (no exit code) at or after its deadline.
fn timed_out(out: &Output, elapsed: Duration, limit: Duration) -> bool {
    out.status.code().is_none() && elapsed >= limit
}

/// Describe how a run ended, for assertion messages: a code, or a kill (the harness
/// timeout kills with SIGKILL).
pub fn ending(o: &Output) -> String {
    match o.status.code() {
        Some(c) => format!("exit code {c}"),
        None => {
            format!("killed by a signal ({}): the harness timeout of {:?}?", o.status, timeout())
        }
    }
}

/// The command's stdout as UTF-8.
pub fn stdout(o: &Output) -> String {
    String::from_utf8(o.stdout.clone()).expect("stdout is UTF-8")
}

/// The command's stderr as UTF-8.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Assert success and return stdout; on failure show both streams.
#[track_caller]
pub fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "rmap failed ({})\n~~~ stderr ~~~\n{}\n~~~ stdout ~~~\n{}",
        ending(o),
        stderr(o),
        String::from_utf8_lossy(&o.stdout)
    );
    stdout(o)
}

/// Assert the exit code and a one-line stderr containing every needle; return stderr.
#[track_caller]
pub fn fails(o: &Output, code: i32, needles: &[&str]) -> String {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(code), "{}; stderr:\n{err}", ending(o));
    for n in needles {
        assert!(err.contains(n), "stderr lacks {n:?}:\n{err}");
    }
    assert!(!err.contains("panicked"), "panic:\n{err}");
    err
}

/// Compare two texts; on a difference show both between rulers.
#[track_caller]
pub fn eqnice(expected: &str, got: &str) {
    if expected != got {
        panic!(
            "\n~~~ expected ~~~\n{expected}\n~~~ got ~~~\n{got}\n~~~~~~~~~~~~~~~~\n{}",
            first_difference(expected, got)
        );
    }
}

fn first_difference(a: &str, b: &str) -> String {
    for (i, (la, lb)) in a.lines().zip(b.lines()).enumerate() {
        if la != lb {
            return format!("first difference at line {}:\n- {la}\n+ {lb}", i + 1);
        }
    }
    format!("line counts differ: {} vs {}", a.lines().count(), b.lines().count())
}

/// A file of the real data set, as a string path; `None` skips (see [`data_dir`]).
pub fn data(rel: &str) -> Option<String> {
    let p = data_dir()?.join(rel);
    assert!(p.exists(), "{} is missing from the data folder", p.display());
    Some(p.to_string_lossy().into_owned())
}

/// Skip the rest of the test when the real data are not there (outside CI).
#[macro_export]
macro_rules! need_data {
    ($rel:expr) => {
        match $crate::util::data($rel) {
            Some(p) => p,
            None => return,
        }
    };
}

/// The fixture `name` under `fixtures/`.
pub fn fixture(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures").join(name).to_string_lossy().into_owned()
}
