//! Where things live in the checkout.

use std::path::PathBuf;

/// The workspace root (the parent of `xtask/`).
pub fn root() -> PathBuf {
    let here = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    here.parent().map(|p| p.to_path_buf()).unwrap_or(here)
}

/// The project-local Python venv.
pub fn venv() -> PathBuf {
    root().join(".venv")
}

/// The venv's python interpreter.
pub fn venv_python() -> PathBuf {
    venv().join("bin").join("python")
}

/// Folder for generated, git-ignored state (`.mesa/`).
pub fn state_dir() -> PathBuf {
    root().join(".mesa")
}

/// The libtorch symlink `LIBTORCH` points at (see `.cargo/config.toml`).
pub fn libtorch_link() -> PathBuf {
    state_dir().join("libtorch")
}

/// Git-ignored folder for converted weights.
pub fn weights_dir() -> PathBuf {
    root().join("weights")
}

/// The cargo that runs xtask (`$CARGO`), else `cargo` from the PATH.
pub fn cargo() -> String {
    std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_string())
}

/// Builds the release `mesa` binary (`cargo build --release -p mesa-cli`) and returns its path.
pub fn build_mesa(quiet: bool) -> anyhow::Result<PathBuf> {
    let mut cmd = std::process::Command::new(cargo());
    cmd.args(["build", "--release", "-p", "mesa-cli"]);
    if quiet {
        cmd.arg("--quiet");
    }
    let status = cmd
        .current_dir(root())
        .status()
        .map_err(|e| anyhow::anyhow!("cannot start cargo build: {e}"))?;
    if !status.success() {
        anyhow::bail!("building mesa failed ({status})");
    }
    Ok(root().join("target").join("release").join("mesa"))
}
