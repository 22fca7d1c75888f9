//! `mesa points` (placeholder until its issue fills it).

/// Arguments of `mesa points`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Input file.
    pub input: std::path::PathBuf,
}

/// Runs `mesa points`.
pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::bail!("mesa points is not built yet ({})", args.input.display())
}
