//! `cargo xtask train-similarity …`: trains the learned area similarity head.
//!
//! The trainer links libtorch, which xtask must not (it builds before setup), so this runs
//! setup when needed and then `cargo run --release -p mesa-similarity-train --bin train_similarity`
//! with the given arguments (see `docs/similarity.md` for them, e.g.
//! `--steps 300 --device cpu --out models/similarity-v2`).

use std::process::Command;

use anyhow::{bail, Context, Result};

use crate::{paths, setup};

/// Arguments of `cargo xtask train-similarity`: passed through to the trainer.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Trainer arguments (`--steps N --device cpu|cuda --out DIR --seed S --data DIR…`).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
    pub trainer_args: Vec<String>,
}

/// Runs the trainer; returns its exit code.
pub fn run(args: Args) -> Result<u8> {
    if !setup::is_complete() {
        println!("train-similarity: running setup first");
        setup::ensure(&setup::Args::default())?;
    }
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_string());
    let status = Command::new(cargo)
        .args([
            "run",
            "--release",
            "-p",
            "mesa-similarity-train",
            "--bin",
            "train_similarity",
            "--",
        ])
        .args(&args.trainer_args)
        .current_dir(paths::root())
        .status()
        .context("cannot start cargo run")?;
    match status.code() {
        Some(c) => Ok(u8::try_from(c).unwrap_or(1)),
        None => bail!("the trainer was killed ({status})"),
    }
}
