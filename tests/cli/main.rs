//! The CLI tests: one test binary, one module per subcommand.

mod util;

mod approximate3d;
mod approximate_poly;
mod bad_corpus;
mod bad_input;
mod compare;
mod help;
mod insert;
mod merge;
mod octomap;
mod origins;
mod outputs;
mod poses;
mod progress;
mod query;
mod stats;
mod thesis;
