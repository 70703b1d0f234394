//! `rmap insert` (not built yet).

use std::process::ExitCode;

/// Arguments of `rmap insert`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Not built yet: fails with a clear message.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`rmap insert` is not built yet")
}
