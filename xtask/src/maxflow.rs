//! `cargo xtask maxflow` (placeholder until its issue fills it).

/// Arguments of `cargo xtask maxflow`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs `cargo xtask maxflow`; returns the process exit code.
pub fn run(_args: Args) -> anyhow::Result<u8> {
    anyhow::bail!("cargo xtask maxflow is not built yet")
}
