//! `rmap diff A B`: how two maps differ, cell by cell — for people and for CI gates.

use std::path::PathBuf;
use std::process::ExitCode;

use rmap_map::{CellState, OccupancyMap, Structure, probability};

use super::UsageError;
use super::common::{FormatArg, OutArg};
use super::convert::read_map_file;
use super::printer::{Field, Printer, Record, Shown};
use crate::usage;

/// Arguments of `rmap diff`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The first map (`.rmap`, `.bt`, `.ot`; `-` reads stdin).
    #[arg(value_name = "A")]
    pub a: PathBuf,
    /// The second map, of the same resolution (`-` reads stdin).
    #[arg(value_name = "B")]
    pub b: PathBuf,
    #[command(flatten)]
    pub print: FormatArg,
    #[command(flatten)]
    pub out: OutArg,
    /// The maps agree when no cell changes state and no log-odds differ by more than this.
    #[arg(long, value_name = "LOGODDS", default_value_t = 0.0)]
    pub tolerance: f64,
}

const STATES: [CellState; 3] = [CellState::Occupied, CellState::Free, CellState::Unknown];

#[derive(Debug)]
struct Diff {
    a: String,
    b: String,
    resolution: f64,
    /// `counts[i][j]`: cells in state `STATES[i]` in A and `STATES[j]` in B (unknown in
    /// both is not counted).
    counts: [[u64; 3]; 3],
    /// Cells known in both.
    both_known: u64,
    max_abs_delta_log_odds: f64,
    /// compare_octrees's sum over A's cells known in B.
    kld_sum: f64,
    agree: bool,
}

fn load(p: &std::path::Path) -> anyhow::Result<OccupancyMap> {
    read_map_file(p)
        .and_then(|m| m.into_map(Structure::Octree))
        .map_err(|e| anyhow::Error::new(UsageError(format!("{e:#}"))))
}

/// compare_octrees's per-cell Kullback–Leibler divergence of `p2` from `p1`.
fn kld(p1: f64, p2: f64) -> f64 {
    if p1 < 0.0001 {
        ((1.0 - p1) / (1.0 - p2)).ln() * (1.0 - p1)
    } else if p1 > 0.9999 {
        (p1 / p2).ln() * p1
    } else {
        (p1 / p2).ln() * p1 + ((1.0 - p1) / (1.0 - p2)).ln() * (1.0 - p1)
    }
}

/// Run `rmap diff`: exit 0 when the maps agree, 1 when they differ, 2 on bad input.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if !(args.tolerance.is_finite() && args.tolerance >= 0.0) {
        usage!("--tolerance {}: must be a finite number ≥ 0", args.tolerance);
    }
    if args.a == std::path::Path::new("-") && args.b == args.a {
        usage!("A and B both read stdin: name a file for one of them");
    }
    // Opened (so checked) before the maps are read.
    let out = args.out.open([args.a.as_path(), args.b.as_path()])?;
    let a = load(&args.a)?;
    let b = load(&args.b)?;
    let (ga, gb) = (a.params().grid, b.params().grid);
    if ga.cell_size() != gb.cell_size() {
        usage!(
            "{} and {}: the cells differ ({:?} vs {:?} m); diff compares maps of one resolution",
            args.a.display(),
            args.b.display(),
            ga.cell_size(),
            gb.cell_size()
        );
    }
    let (ca, cb) = (a.cells_sorted(), b.cells_sorted());
    let idx = |s: CellState| STATES.iter().position(|&x| x == s).unwrap_or(2);
    let mut d = Diff {
        a: args.a.display().to_string(),
        b: args.b.display().to_string(),
        resolution: ga.cell_size()[0],
        counts: [[0; 3]; 3],
        both_known: 0,
        max_abs_delta_log_odds: 0.0,
        kld_sum: 0.0,
        agree: true,
    };
    let (mut i, mut j) = (0, 0);
    while i < ca.len() || j < cb.len() {
        let (la, lb) = match (ca.get(i), cb.get(j)) {
            (Some(x), Some(y)) if x.0 == y.0 => {
                i += 1;
                j += 1;
                (Some(x.1), Some(y.1))
            }
            (Some(x), Some(y)) if x.0 < y.0 => {
                i += 1;
                (Some(x.1), None)
            }
            (Some(x), None) => {
                i += 1;
                (Some(x.1), None)
            }
            (_, Some(y)) => {
                j += 1;
                (None, Some(y.1))
            }
            (None, None) => break,
        };
        let (sa, sb) = (a.state(la), b.state(lb));
        d.counts[idx(sa)][idx(sb)] += 1;
        if let (Some(x), Some(y)) = (la, lb) {
            d.both_known += 1;
            d.max_abs_delta_log_odds = d.max_abs_delta_log_odds.max((x as f64 - y as f64).abs());
            d.kld_sum += kld(probability(x), probability(y));
        }
    }
    let changed: u64 = (0..3)
        .flat_map(|r| (0..3).map(move |c| (r, c)))
        .filter(|(r, c)| r != c)
        .map(|(r, c)| d.counts[r][c])
        .sum();
    d.agree = changed == 0 && d.max_abs_delta_log_odds <= args.tolerance;
    let mut printer = Printer::new(out, args.print.format);
    printer.print(&record(&d)?)?;
    printer.into_inner().commit()?;
    Ok(if d.agree { ExitCode::SUCCESS } else { ExitCode::from(1) })
}

/// The diff as the printer shows it: JSON nests the counts (`counts[i][j]`, A's state `i`,
/// B's `j`: occupied, free, unknown), CSV has a column a pair of states (`occupied_free`, ...)
/// and the table a matrix.
fn record(d: &Diff) -> serde_json::Result<Record> {
    let mut r = Record::with_key_width(24);
    r.push("a", Field::text(d.a.clone()))
        .push("b", Field::text(d.b.clone()))
        .push("resolution", Field::F64(d.resolution))
        .push_in(Shown::JSON, "counts", Field::json_of(&d.counts)?);
    for (i, sa) in STATES.iter().enumerate() {
        for (j, sb) in STATES.iter().enumerate() {
            if i == 2 && j == 2 {
                continue;
            }
            r.push_in(Shown::CSV, format!("{sa}_{sb}"), Field::U64(d.counts[i][j]));
        }
    }
    let line = |c: [String; 3]| Field::text(format!("{:>12} {:>12} {:>12}", c[0], c[1], c[2]));
    r.push_in(Shown::TABLE, "cells (A \\ B)", line(STATES.map(|s| s.as_str().to_owned())));
    for (i, sa) in STATES.iter().enumerate() {
        let cell =
            |j: usize| if i == 2 && j == 2 { "-".to_owned() } else { d.counts[i][j].to_string() };
        r.push_in(Shown::TABLE, sa.as_str(), line([cell(0), cell(1), cell(2)]));
    }
    r.push("both_known", Field::U64(d.both_known))
        .push("max_abs_delta_log_odds", Field::F64(d.max_abs_delta_log_odds))
        .push("kld_sum", Field::F64(d.kld_sum))
        .push("agree", Field::Bool(d.agree));
    Ok(r)
}
