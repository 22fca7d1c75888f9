//! `cargo xtask demo` (placeholder until its issue fills it).

/// Arguments of `cargo xtask demo`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs `cargo xtask demo`; returns the process exit code.
pub fn run(_args: Args) -> anyhow::Result<u8> {
    anyhow::bail!("cargo xtask demo is not built yet")
}
