//! `cargo xtask test`: setup if needed, then fmt check, clippy, the workspace tests and the
//! facade's examples.
//!
//! The tests run with `MESA_REQUIRE_ASSETS=1` (setup has just installed the weights and the
//! Python oracles, so a missing one is a failure, not a skip); what was still skipped (tests on
//! real data when `MESA_DATA_DIR` is unset) is read back from the skip log of `mesa-testkit`
//! and printed after the tests. See `docs/testing.md`.

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use anyhow::{bail, Context, Result};

use crate::{paths, setup};

/// Arguments of `cargo xtask test`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Skip fmt and clippy (tests only).
    #[arg(long)]
    pub no_lint: bool,
    /// Extra arguments passed to `cargo test` (after `--workspace`).
    #[arg(last = true)]
    pub cargo_args: Vec<String>,
}

/// The `mesa` facade's examples (`crates/mesa/examples/`), run after the tests.
pub const EXAMPLES: &[&str] = &[
    "match_two_images",
    "match_with_masks",
    "a2pm_with_your_matcher",
];

/// Runs the checks in order, stopping at the first failure.
pub fn run(args: Args) -> Result<u8> {
    let t0 = Instant::now();
    if setup::is_complete() {
        println!("test: setup already complete");
    } else {
        println!("test: running setup first");
        setup::ensure(&setup::Args::default())?;
    }
    match std::env::var_os("MESA_DATA_DIR") {
        Some(d) => println!("test: MESA_DATA_DIR={}", d.to_string_lossy()),
        None => println!("test: MESA_DATA_DIR unset: tests on real data will be skipped"),
    }
    if !args.no_lint {
        cargo(&["fmt", "--all", "--", "--check"], "cargo fmt --check")?;
        cargo(
            &[
                "clippy",
                "--workspace",
                "--all-targets",
                "--",
                "-D",
                "warnings",
            ],
            "cargo clippy",
        )?;
    }
    let mut test_args = vec!["test", "--workspace"];
    test_args.extend(args.cargo_args.iter().map(String::as_str));
    let skip_log = mesa_testkit::skip_log_path();
    truncate(&skip_log)?;
    let tested = cargo_with_env(
        &test_args,
        "cargo test",
        &[(mesa_testkit::REQUIRE_ASSETS_ENV, "1")],
    );
    print_skips(&skip_log);
    tested?;
    // The facade's examples, on their built-in synthetic scene. `cargo test --workspace` built
    // them (with the workspace's feature set); they are run from the target folder rather than
    // by `cargo run -p mesa`, which would rebuild the dependencies for one package's features.
    let target = mesa_testkit::target_dir();
    for example in EXAMPLES {
        let bin = target.join("debug").join("examples").join(example);
        println!("test: example {example}");
        let t = Instant::now();
        let status = Command::new(&bin)
            .current_dir(paths::root())
            .status()
            .with_context(|| format!("cannot start {}", bin.display()))?;
        if !status.success() {
            bail!("example {example} failed ({status})");
        }
        println!(
            "test: example {example} ok in {:.0} s",
            t.elapsed().as_secs_f64()
        );
    }
    println!(
        "test: all checks passed in {:.0} s",
        t0.elapsed().as_secs_f64()
    );
    Ok(0)
}

/// Empties the skip log (creating its folder), so it holds this run's skips only.
fn truncate(log: &Path) -> Result<()> {
    if let Some(dir) = log.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    std::fs::write(log, "").with_context(|| format!("cannot empty {}", log.display()))
}

/// Prints how many tests skipped and why (one line each, from the skip log).
fn print_skips(log: &Path) {
    let text = std::fs::read_to_string(log).unwrap_or_default();
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    if lines.is_empty() {
        println!("test: no test skipped");
        return;
    }
    println!("test: {} skipped ({}):", lines.len(), log.display());
    for line in lines {
        println!("test:   {line}");
    }
}

fn cargo(args: &[&str], what: &str) -> Result<()> {
    cargo_with_env(args, what, &[])
}

/// `cargo <args>` in the project root with `env` set for it; fails when cargo does.
fn cargo_with_env(args: &[&str], what: &str, env: &[(&str, &str)]) -> Result<()> {
    println!("test: {what}");
    let t = Instant::now();
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_string());
    let status = Command::new(cargo)
        .args(args)
        .envs(env.iter().copied())
        .current_dir(paths::root())
        .status()
        .with_context(|| format!("cannot start {what}"))?;
    if !status.success() {
        bail!("{what} failed ({status})");
    }
    println!("test: {what} ok in {:.0} s", t.elapsed().as_secs_f64());
    Ok(())
}
