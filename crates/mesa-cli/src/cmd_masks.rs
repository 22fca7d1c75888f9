//! `mesa masks` (placeholder until its issue fills it).

/// Arguments of `mesa masks`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Input file.
    pub input: std::path::PathBuf,
}

/// Runs `mesa masks`.
pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::bail!("mesa masks is not built yet ({})", args.input.display())
}
