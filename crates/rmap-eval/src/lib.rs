/*!
Evaluation for rmap: workloads, the experiment plans and the measurements behind
`rmap compare` (the thesis's §2.3, §3.1 and §3.2 experiments).

# Overview
* Workloads are the clouds the structures are measured on: seeded random points, the
  simulated city of `rmap-sim` scanned along its streets, or real inputs read through
  rmap-io.
* compare's own runs are one value, [`ComparePlan`]; the thesis's figures are data
  ([`thesis_plan`], one [`Experiment`] per figure) and [`run_thesis`] measures them.
*/
// A dependency no target uses is a warning (CI: an error); dev-dependencies that only the
// integration tests or benches use are named in `#[cfg(test)] use x as _;` below.
#![warn(unused_crate_dependencies)]
#![deny(missing_docs)]

mod backends;
mod compare;
mod error;
mod figures;
mod formula;
mod measure;
mod output;
mod per_scan;
mod plan;
mod plots;
mod subject;
mod thesis;
mod workload;

// What the binary and the tests use, and the types their signatures name.
pub use backends::{Integration, MapFactory};
pub use compare::{ApproxSweep, ComparePlan, CompareWorkload, RandomGrid, RandomRun};
pub use error::{Error, Result};
pub use figures::draw_figures;
pub use measure::{Progress, Row, RowSink, Spread};
pub use output::{CompareOutput, Machine, Series, Summary, series};
pub use per_scan::{
    PER_SCAN_HEADER, PerScanRun, draw_per_scan, process_cpu_seconds, read_per_scan,
};
pub use plan::{Experiment, Scale, Structure, thesis_plan};
pub use plots::plots_available;
pub use subject::{Subject, SubjectFactory, SubjectStats};
pub use thesis::{ThesisRun, Verdict, run_thesis};
pub use workload::{WorkScan, Workload, random_workload};
