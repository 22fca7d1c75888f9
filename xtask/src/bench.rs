//! `cargo xtask bench <target>`: benchmarks that compare against external implementations.

/// Arguments of `cargo xtask bench`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// What to benchmark.
    #[command(subcommand)]
    pub target: Target,
}

/// Benchmark targets.
#[derive(clap::Subcommand, Debug)]
pub enum Target {
    /// Placeholder.
    None,
}

/// Runs the benchmark; returns the process exit code.
pub fn run(args: Args) -> anyhow::Result<u8> {
    match args.target {
        Target::None => Ok(0),
    }
}
