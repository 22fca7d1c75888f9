//! `cargo xtask bench <target>`: benchmarks (against external implementations, or of our own
//! pipeline's stages).
//! Each target lives in its own module.

#[path = "bench_graphcut.rs"]
mod bench_graphcut;
#[path = "bench_match.rs"]
mod bench_match;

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
    /// `mesa match` stage timings on a 640×480 pair with given masks, per similarity backend.
    Match(bench_match::Args),
}

/// Runs the benchmark; returns the process exit code.
pub fn run(args: Args) -> anyhow::Result<u8> {
    match args.target {
        Target::Graphcut(a) => bench_graphcut::run(a),
        Target::Match(a) => bench_match::run(a),
    }
}
