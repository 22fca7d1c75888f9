//! Locating and reading the converted LighterGlue weights.

use std::path::{Path, PathBuf};

use mesa_tch::WeightStore;
use tch::Device;

use crate::LightGlueError;

/// File name of the converted weights inside the weights folder.
pub const WEIGHTS_FILE: &str = "xfeat-lighterglue.safetensors";

/// File name of the converted LightGlue-for-ALIKED weights inside the weights folder.
pub const ALIKED_WEIGHTS_FILE: &str = "aliked-lightglue.safetensors";

/// Environment variable naming a folder that holds [`WEIGHTS_FILE`].
pub const WEIGHTS_DIR_ENV: &str = mesa_core::weights::WEIGHTS_DIR_ENV;

/// The weights file to use: `explicit` when given, else
/// `$MESA_WEIGHTS_DIR/xfeat-lighterglue.safetensors`, else
/// `<project root>/weights/xfeat-lighterglue.safetensors` with the project root fixed at compile
/// time (`MESA_PROJECT_ROOT`, set by `.cargo/config.toml`), else
/// `weights/xfeat-lighterglue.safetensors` relative to the working directory.
pub fn resolve_weights_path(explicit: Option<&Path>) -> PathBuf {
    mesa_core::weights::resolve_weights_file(WEIGHTS_FILE, explicit)
}

/// The LightGlue-for-ALIKED weights file: `explicit` when given, else the first search place
/// of [`mesa_core::weights`] that holds [`ALIKED_WEIGHTS_FILE`].
pub fn resolve_aliked_weights_path(explicit: Option<&Path>) -> PathBuf {
    mesa_core::weights::resolve_weights_file(ALIKED_WEIGHTS_FILE, explicit)
}

/// Opens the weights file at `path` as a [`WeightStore`] for LighterGlue.
pub(crate) fn open_store(path: &Path, device: Device) -> Result<WeightStore, LightGlueError> {
    Ok(WeightStore::open("LightGlue", path, device)?)
}
