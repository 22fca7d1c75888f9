//! `mesa graph` (placeholder until its issue fills it).

/// Arguments of `mesa graph`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Input file.
    pub input: std::path::PathBuf,
}

/// Runs `mesa graph`.
pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::bail!("mesa graph is not built yet ({})", args.input.display())
}
