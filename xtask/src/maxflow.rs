//! `cargo xtask maxflow FILE`: solve a DIMACS max-flow file with our Boykov–Kolmogorov solver.
//!
//! Prints `flow <value>` and `source_side <count>` (nodes on the source side of the minimum cut
//! read with BK's rule, the source itself included) on stdout, the solve time on stderr.
//! Integer capacities are solved exactly in `i64`; a file with fractional capacities is solved
//! in `f64`. A malformed file gives `FILE: line N: problem` and exit code 2.

use std::path::PathBuf;
use std::time::Instant;

use mesa_graphcut::dimacs::{self, DimacsError, DimacsProblem};
use mesa_graphcut::Capacity;

/// Arguments of `cargo xtask maxflow`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// DIMACS max-flow file (`p max N M`, `n ID s|t`, `a U V CAP`).
    pub file: PathBuf,
}

fn read<C: Capacity>(args: &Args) -> Result<DimacsProblem<C>, DimacsError> {
    let file = std::fs::File::open(&args.file)?;
    dimacs::parse(std::io::BufReader::new(file))
}

fn report<C: Capacity>(problem: &DimacsProblem<C>, parse_s: f64) {
    let start = Instant::now();
    let solution = problem.solve();
    let solve_s = start.elapsed().as_secs_f64();
    println!("flow {}", solution.flow);
    println!("source_side {}", solution.source_side_count());
    eprintln!(
        "{} nodes, {} arcs: parsed in {:.1} ms, solved in {:.1} ms",
        problem.num_nodes,
        problem.arcs.len(),
        parse_s * 1e3,
        solve_s * 1e3
    );
}

/// Runs `cargo xtask maxflow`; returns the process exit code.
pub fn run(args: Args) -> anyhow::Result<u8> {
    let start = Instant::now();
    let fail = |e: DimacsError| {
        // The error text starts with "line N:" when it concerns a line.
        eprintln!("{}: {e}", args.file.display());
        Ok(2)
    };
    match read::<i64>(&args) {
        Ok(problem) => report(&problem, start.elapsed().as_secs_f64()),
        Err(e) if e.is_capacity_error() => match read::<f64>(&args) {
            Ok(problem) => report(&problem, start.elapsed().as_secs_f64()),
            Err(e) => return fail(e),
        },
        Err(e) => return fail(e),
    }
    Ok(0)
}
