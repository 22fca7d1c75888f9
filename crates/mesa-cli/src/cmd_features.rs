//! `mesa features` (placeholder until its issue fills it).

/// Arguments of `mesa features`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Input file.
    pub input: std::path::PathBuf,
}

/// Runs `mesa features`.
pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::bail!("mesa features is not built yet ({})", args.input.display())
}
