//! `rmap`: 3D environment representation for robot mapping.
//!
//! A thin main: parse the command line, dispatch to a subcommand, map the
//! outcome to an exit code (0 ok, 1 runtime error, 2 usage error).

// A dependency no target uses is a warning (CI: an error).
#![warn(unused_crate_dependencies)]

use std::io::Write;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

// Used by the CLI tests (tests/cli) only.
#[cfg(test)]
use {assert_cmd as _, rmap_testdata as _};

mod cmd;
mod help;

// Counts live heap bytes so `rmap compare` can report them beside each structure's own
// figure (two relaxed atomic adds per allocation; nothing else changes).
#[global_allocator]
static ALLOC: rmap_map::CountingAlloc = rmap_map::CountingAlloc;

/// 3D environment representation for robot mapping: occupancy grids on four
/// structures (octree, hash, k-d tree, R-tree) and RMAP rectangle approximation.
#[derive(Debug, Parser)]
#[command(name = "rmap", version, about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Describe point-cloud files (format, counts, bounds, density, poses) and map files.
    #[command(after_help = help::STATS, mut_arg("paths", |a| a.help(
        "Point-cloud files, scan folders, `.graph` files, rmap maps (`.rmap`) or OctoMap maps \
         (`-` reads stdin; a map there is told by its first bytes)."
    )))]
    Stats(cmd::stats::Args),
    /// Integrate scans into a probabilistic occupancy map.
    #[command(after_help = help::INSERT, mut_arg("paths", |a| a.help(
        "Scans to integrate: files, scan folders, `.graph` files (`-` = stdin), with their poses."
    )))]
    Insert(cmd::insert::Args),
    /// Query an occupancy map or a rectangle set.
    #[command(after_help = help::QUERY)]
    Query(cmd::query::Args),
    /// Approximate a registered cloud by axis-aligned cuboids (RMAP, thesis §3.2).
    #[command(name = "approximate3d", after_help = help::APPROXIMATE3D, mut_arg("paths", |a| a.help(
        "Point-cloud files or scan folders, merged in the world frame through their poses."
    )))]
    Approximate3d(cmd::approximate3d::Args),
    /// Approximate planar polygons or planar segments by rectangles (thesis ch. 4).
    #[command(after_help = help::APPROXIMATE_POLY)]
    ApproximatePoly(cmd::approximate_poly::Args),
    /// Run the thesis's experiments: structures side by side on workloads.
    // compare starts from a smaller city and sensor than simulate (compare.rs, small_urban):
    // its own defaults are the ones shown.
    #[command(
        after_help = help::COMPARE,
        mut_arg("size", help::default_shown("street; --full: block")),
        mut_arg("beams", help::default_shown("16")),
        mut_arg("step", help::default_shown("1")),
        mut_arg("range", help::default_shown("40")),
        mut_arg("max_scans", help::default_shown("6; --full: 40")),
    )]
    Compare(cmd::compare::Args),
    /// Write the simulated urban LiDAR scene as scan files.
    #[command(
        after_help = help::SIMULATE,
        mut_arg("size", help::default_shown("street")),
        mut_arg("beams", help::default_shown("32")),
        mut_arg("step", help::default_shown("0.4")),
        mut_arg("range", help::default_shown("60")),
        mut_arg("max_scans", help::default_shown("the whole trajectory")),
    )]
    Simulate(cmd::simulate::Args),
    /// Convert a map between .rmap and OctoMap's .bt and .ot.
    #[command(after_help = help::CONVERT)]
    Convert(cmd::convert::Args),
    /// Compare two maps cell by cell (exit 0 agree, 1 differ, 2 bad input).
    #[command(after_help = help::DIFF)]
    Diff(cmd::diff::Args),
    /// Merge maps of one resolution (sum, max or newer per cell; tiles exactly).
    Merge(cmd::merge::Args),
}

/// On SIGINT, SIGTERM or SIGHUP: remove the temporary files of the outputs being
/// written (their targets keep what they held), then end as the signal would have.
fn remove_temp_files_on_signal() {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    let Ok(mut signals) = signal_hook::iterator::Signals::new([SIGINT, SIGTERM, SIGHUP]) else {
        return;
    };
    std::thread::spawn(move || {
        if let Some(sig) = signals.forever().next() {
            rmap_io::remove_temp_files();
            let _ = signal_hook::low_level::emulate_default_handler(sig);
            std::process::exit(128 + sig);
        }
    });
}

fn main() -> ExitCode {
    remove_temp_files_on_signal();
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if e.use_stderr() => {
            // A usage error: one line (clap's message without its usage block), exit 2.
            let text = e.render().to_string();
            let message = text.split("Usage:").next().unwrap_or(&text);
            let message = message.split("For more information").next().unwrap_or(message);
            let message = one_line(message.trim_start_matches("error:"));
            eprintln!("rmap: error: {message} (see --help)");
            return ExitCode::from(2);
        }
        Err(e) => {
            // --help and --version go to stdout.
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
    };
    let result = match cli.command {
        Command::Stats(a) => cmd::stats::run(a),
        Command::Insert(a) => cmd::insert::run(a),
        Command::Query(a) => cmd::query::run(a),
        Command::Approximate3d(a) => cmd::approximate3d::run(a),
        Command::ApproximatePoly(a) => cmd::approximate_poly::run(a),
        Command::Compare(a) => cmd::compare::run(a),
        Command::Simulate(a) => cmd::simulate::run(a),
        Command::Convert(a) => cmd::convert::run(a),
        Command::Diff(a) => cmd::diff::run(a),
        Command::Merge(a) => cmd::merge::run(a),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            // A closed pipe (`rmap ... | head`) is not an error.
            if err.chain().any(|c| {
                c.downcast_ref::<std::io::Error>()
                    .is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe)
            }) {
                return ExitCode::SUCCESS;
            }
            let code = if err.downcast_ref::<cmd::UsageError>().is_some() { 2 } else { 1 };
            let mut stderr = std::io::stderr().lock();
            let _ = writeln!(stderr, "rmap: error: {}", one_line(&render(&err)));
            ExitCode::from(code)
        }
    }
}

/// The error and its causes, outermost first, joined by `: `. A cause whose message an
/// outer one already contains is left out (library errors often show their source too).
fn render(err: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in err.chain() {
        let msg = cause.to_string();
        if out.contains(&msg) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&msg);
    }
    out
}

/// Errors are one line: join whatever a source put on several.
fn one_line(s: &str) -> String {
    s.lines().map(str::trim).filter(|l| !l.is_empty()).collect::<Vec<_>>().join(" ")
}
