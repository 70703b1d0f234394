//! `rmap query` (not built yet).

use std::process::ExitCode;

/// Arguments of `rmap query`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Not built yet: fails with a clear message.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`rmap query` is not built yet")
}
