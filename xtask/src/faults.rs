//! `cargo xtask faults`: the fault campaign (corrupt and odd inputs, killed and resumed
//! batches, bad model cards and configurations) as one command. The cases themselves are
//! integration tests that build their corrupt inputs: `crates/mesa-cli/tests/faults_batch.rs`,
//! `crates/mesa-cli/tests/faults_inputs.rs`, `crates/mesa-image/tests/decode.rs` and the
//! mask-file cases of `crates/mesa-masks/tests/load.rs`; `cargo xtask test` runs them too.

use std::process::Command;
use std::time::Instant;

use anyhow::{bail, Context, Result};

use crate::{paths, setup};

/// Arguments of `cargo xtask faults`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Extra arguments passed to each `cargo test` run (after `--`), e.g. a test-name filter.
    #[arg(last = true)]
    pub test_args: Vec<String>,
}

/// The suites: (package, test target, what it covers).
const SUITES: &[(&str, &str, &str)] = &[
    (
        "mesa-image",
        "decode",
        "truncated / huge / unsupported images",
    ),
    ("mesa-masks", "load", "malformed mask files of every format"),
    (
        "mesa-cli",
        "faults_inputs",
        "bad cards, configs, sizes, values, outputs, paths",
    ),
    (
        "mesa-cli",
        "faults_batch",
        "panics, kill + resume, shards, pairs files",
    ),
];

/// Runs every suite (all of them, even after a failure) and prints one line per suite.
pub fn run(args: Args) -> Result<u8> {
    if !setup::is_complete() {
        println!("faults: running setup first");
        setup::ensure(&setup::Args::default())?;
    }
    let cargo = paths::cargo();
    let mut report = Vec::new();
    for (package, target, what) in SUITES {
        let t = Instant::now();
        let status = Command::new(&cargo)
            .args(["test", "-p", package, "--test", target, "--"])
            .args(&args.test_args)
            .current_dir(paths::root())
            .status()
            .with_context(|| format!("cannot start cargo test -p {package} --test {target}"))?;
        report.push((
            *package,
            *target,
            *what,
            status.success(),
            t.elapsed().as_secs_f64(),
        ));
    }
    println!("\nfaults:");
    for (package, target, what, ok, s) in &report {
        let verdict = if *ok { "ok" } else { "FAILED" };
        println!("  {verdict:6} {package}/{target} ({what}) {s:.0} s");
    }
    if report.iter().any(|r| !r.3) {
        bail!("some fault suites failed");
    }
    Ok(0)
}
