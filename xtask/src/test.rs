//! `cargo xtask test` (being written).

/// Arguments of `cargo xtask test`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs test.
pub fn run(_args: Args) -> anyhow::Result<u8> {
    anyhow::bail!("not yet")
}
