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

/// `cargo run --release -p mesa-similarity-train --bin train_similarity --` in the workspace
/// root: the trainer, its arguments to be added.
pub fn trainer_command() -> Command {
    let mut cmd = Command::new(paths::cargo());
    cmd.args([
        "run",
        "--release",
        "-p",
        "mesa-similarity-train",
        "--bin",
        "train_similarity",
        "--",
    ])
    .current_dir(paths::root());
    cmd
}

/// Runs the trainer; returns its exit code.
pub fn run(args: Args) -> Result<u8> {
    if !setup::is_complete() {
        println!("train-similarity: running setup first");
        setup::ensure(&setup::Args::default())?;
    }
    let status = trainer_command()
        .args(&args.trainer_args)
        .status()
        .context("cannot start cargo run")?;
    match status.code() {
        Some(c) => Ok(u8::try_from(c).unwrap_or(1)),
        None => bail!("the trainer was killed ({status})"),
    }
}
