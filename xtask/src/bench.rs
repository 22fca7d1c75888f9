//! `cargo xtask bench <target>`: benchmarks that compare against external implementations.
//! Each target lives in its own module.

#[path = "bench_graphcut.rs"]
mod bench_graphcut;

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
    /// Our BK max-flow vs PyMaxflow on grids, a segmentation grid and dense MESA-size MRFs.
    Graphcut(bench_graphcut::Args),
}

/// Runs the benchmark; returns the process exit code.
pub fn run(args: Args) -> anyhow::Result<u8> {
    match args.target {
        Target::Graphcut(a) => bench_graphcut::run(a),
    }
}
