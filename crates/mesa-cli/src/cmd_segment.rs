//! `mesa segment` (placeholder until its issue fills it).

/// Arguments of `mesa segment`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Input file.
    pub input: std::path::PathBuf,
}

/// Runs `mesa segment`.
pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::bail!("mesa segment is not built yet ({})", args.input.display())
}
