//! Where the model crates (XFeat, LighterGlue, MobileSAM) look for their converted weights.

use std::path::{Path, PathBuf};

/// Environment variable naming a folder that holds the converted weights files.
pub const WEIGHTS_DIR_ENV: &str = "MESA_WEIGHTS_DIR";

/// The weights file `file` to use: `explicit` when given, else `$MESA_WEIGHTS_DIR/<file>`, else
/// `<project root>/weights/<file>` with the project root fixed at compile time
/// (`MESA_PROJECT_ROOT`, set by `.cargo/config.toml`), else `weights/<file>` relative to the
/// working directory.
pub fn resolve_weights_file(file: &str, explicit: Option<&Path>) -> PathBuf {
    if let Some(p) = explicit {
        return p.to_path_buf();
    }
    if let Some(dir) = std::env::var_os(WEIGHTS_DIR_ENV).filter(|d| !d.is_empty()) {
        return PathBuf::from(dir).join(file);
    }
    match option_env!("MESA_PROJECT_ROOT") {
        Some(root) if !root.is_empty() => Path::new(root).join("weights").join(file),
        _ => Path::new("weights").join(file),
    }
}
