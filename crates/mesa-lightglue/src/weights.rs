//! Locating and reading the converted LighterGlue weights.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use tch::{Device, Kind, Tensor};

use crate::LightGlueError;

/// File name of the converted weights inside the weights folder.
pub const WEIGHTS_FILE: &str = "xfeat-lighterglue.safetensors";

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

/// Named tensors of a weights file, checked on the way out.
pub(crate) struct WeightStore {
    path: PathBuf,
    tensors: HashMap<String, Tensor>,
    device: Device,
}

impl WeightStore {
    /// Reads every tensor of a safetensors file.
    pub(crate) fn open(path: &Path, device: Device) -> Result<Self, LightGlueError> {
        let meta = std::fs::metadata(path).map_err(|e| LightGlueError::WeightsMissing {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        if !meta.is_file() {
            return Err(LightGlueError::WeightsMissing {
                path: path.to_path_buf(),
                reason: "not a file".into(),
            });
        }
        let list = Tensor::read_safetensors(path).map_err(|e| LightGlueError::WeightsCorrupt {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        Ok(Self {
            path: path.to_path_buf(),
            tensors: list.into_iter().collect(),
            device,
        })
    }

    /// The tensor `name` with exactly `shape` (f32), moved to the device.
    pub(crate) fn get(&self, name: &str, shape: &[i64]) -> Result<Tensor, LightGlueError> {
        let t = self
            .tensors
            .get(name)
            .ok_or_else(|| LightGlueError::MissingTensor {
                path: self.path.clone(),
                name: name.to_string(),
            })?;
        if t.size() != shape || t.kind() != Kind::Float {
            return Err(LightGlueError::TensorShape {
                path: self.path.clone(),
                name: name.to_string(),
                expected: shape.to_vec(),
                got: t.size(),
                kind: format!("{:?}", t.kind()),
            });
        }
        Ok(t.f_to_device(self.device)?.f_contiguous()?)
    }
}
