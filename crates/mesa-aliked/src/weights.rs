//! Locating and reading the converted ALIKED weights.

use std::path::{Path, PathBuf};

use mesa_tch::WeightStore;
use tch::Device;

use crate::AlikedError;

/// File name of the converted `aliked-n16` weights inside the weights folder.
pub const WEIGHTS_FILE: &str = "aliked-n16.safetensors";

/// Environment variable naming a folder that holds [`WEIGHTS_FILE`].
pub const WEIGHTS_DIR_ENV: &str = mesa_core::weights::WEIGHTS_DIR_ENV;

/// The weights file to use: `explicit` when given, else the first of the run-time search
/// places of [`mesa_core::weights`] (`$MESA_WEIGHTS_DIR`, `$MESA_HOME/weights`, the XDG data
/// folder, next to the executable, the project folder) that holds [`WEIGHTS_FILE`].
pub fn resolve_weights_path(explicit: Option<&Path>) -> PathBuf {
    mesa_core::weights::resolve_weights_file(WEIGHTS_FILE, explicit)
}

/// Opens the weights file at `path` as a [`WeightStore`] for ALIKED.
pub(crate) fn open_store(path: &Path, device: Device) -> Result<WeightStore, AlikedError> {
    Ok(WeightStore::open("ALIKED", path, device)?)
}
