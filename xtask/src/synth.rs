//! `cargo xtask synth` (placeholder until its issue fills it).

/// Arguments of `cargo xtask synth`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs `cargo xtask synth`; returns the process exit code.
pub fn run(_args: Args) -> anyhow::Result<u8> {
    anyhow::bail!("cargo xtask synth is not built yet")
}
