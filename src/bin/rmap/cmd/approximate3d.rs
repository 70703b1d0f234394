//! `rmap approximate3d` (not built yet).

use std::process::ExitCode;

/// Arguments of `rmap approximate3d`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Not built yet: fails with a clear message.
pub fn run(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`rmap approximate3d` is not built yet")
}
