//! `cargo xtask setup` (being written).

/// Arguments of `cargo xtask setup`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Runs setup.
pub fn run(_args: Args) -> anyhow::Result<u8> {
    anyhow::bail!("not yet")
}
