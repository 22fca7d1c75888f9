//! libtorch helpers shared by the model crates (`mesa-xfeat`, `mesa-lightglue`, `mesa-sam`):
//!
//! * [`WeightStore`]: every tensor of a safetensors file, handed out by name with its shape and
//!   dtype checked, on the model's device;
//! * [`WeightsError`]: why a weights file cannot serve a model, naming the model, the file and
//!   the tensor (each model crate wraps it in its own error as a `Weights` variant);
//! * [`set_cpu_threads`]: libtorch's intra-op thread count;
//! * [`l2_normalize`], [`all_finite`], [`GRID_BILINEAR`] / [`GRID_NEAREST`] / [`GRID_BICUBIC`] /
//!   [`GRID_ZEROS`]: small tensor helpers the model crates share;
//! * [`nn`]: PyTorch layers ([`nn::Linear`], [`nn::LayerNorm`]) loaded by name from a
//!   [`WeightStore`].
#![warn(missing_docs)]

pub mod nn;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use tch::{Device, Kind, Tensor};

/// `grid_sampler` interpolation mode `bilinear` (as `F.grid_sample(mode="bilinear")`).
pub const GRID_BILINEAR: i64 = 0;
/// `grid_sampler` interpolation mode `nearest`.
pub const GRID_NEAREST: i64 = 1;
/// `grid_sampler` interpolation mode `bicubic`.
pub const GRID_BICUBIC: i64 = 2;
/// `grid_sampler` padding mode `zeros` (samples outside the input read 0).
pub const GRID_ZEROS: i64 = 0;

/// `F.normalize(x, p=2, dim)`: `x / max(‖x‖₂, 1e-12)` along `dim`.
pub fn l2_normalize(x: &Tensor, dim: i64) -> Result<Tensor, tch::TchError> {
    let norm = x
        .f_linalg_norm(2.0, [dim].as_slice(), true, None::<Kind>)?
        .f_clamp_min(1e-12)?;
    x.f_div(&norm)
}

/// Whether every value of `x` is finite (no NaN, no ±∞); true for an empty tensor.
pub fn all_finite(x: &Tensor) -> Result<bool, tch::TchError> {
    Ok(x.f_isfinite()?.f_all()?.f_int64_value(&[])? != 0)
}

/// Sets libtorch's intra-op CPU thread count (process-wide; clamped to at least 1).
pub fn set_cpu_threads(n: usize) {
    tch::set_num_threads(n.clamp(1, i32::MAX as usize) as i32);
}

/// Why a weights file cannot serve a model. Every variant names the model and the file; all
/// but [`WeightsError::Torch`] are setup faults that `cargo xtask setup` repairs.
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    /// The weights file does not exist (or cannot be read).
    #[error("{model} weights {}: {reason}; run `cargo xtask setup` to create them", path.display())]
    Missing {
        /// The model the weights are for (`XFeat`, `LighterGlue`, `MobileSAM`).
        model: &'static str,
        /// The file that was looked for.
        path: PathBuf,
        /// Why it could not be read.
        reason: String,
    },
    /// The weights file is not a readable safetensors file.
    #[error("{model} weights {} are corrupt ({reason}); run `cargo xtask setup` to recreate them", path.display())]
    Corrupt {
        /// The model.
        model: &'static str,
        /// The file.
        path: PathBuf,
        /// What the reader said.
        reason: String,
    },
    /// A tensor the network needs is not in the weights file.
    #[error("{model} weights {}: tensor `{name}` is missing; run `cargo xtask setup` to recreate them", path.display())]
    MissingTensor {
        /// The model.
        model: &'static str,
        /// The file.
        path: PathBuf,
        /// The tensor's name (the state-dict key the converter wrote).
        name: String,
    },
    /// A tensor in the weights file has the wrong shape or dtype.
    #[error("{model} weights {}: tensor `{name}` has shape {got:?} ({kind:?}), expected {expected:?} (f32); run `cargo xtask setup` to recreate them", path.display())]
    TensorShape {
        /// The model.
        model: &'static str,
        /// The file.
        path: PathBuf,
        /// The tensor's name.
        name: String,
        /// Shape the network needs.
        expected: Vec<i64>,
        /// Shape found.
        got: Vec<i64>,
        /// Element kind found.
        kind: Kind,
    },
    /// The tensors are there but do not describe a network the model can build (inconsistent
    /// shapes between tensors).
    #[error("{model} weights {}: {reason}; run `cargo xtask setup` to recreate them", path.display())]
    Malformed {
        /// The model.
        model: &'static str,
        /// The file.
        path: PathBuf,
        /// What is inconsistent.
        reason: String,
    },
    /// Moving a tensor to the model's device failed inside libtorch.
    #[error("{model} weights {}: tensor `{name}` cannot be moved to the device: {source}", path.display())]
    Torch {
        /// The model.
        model: &'static str,
        /// The file.
        path: PathBuf,
        /// The tensor's name.
        name: String,
        /// libtorch's error (boxed: it is large).
        source: Box<tch::TchError>,
    },
}

impl WeightsError {
    /// The weights file the error is about.
    pub fn path(&self) -> &Path {
        match self {
            WeightsError::Missing { path, .. }
            | WeightsError::Corrupt { path, .. }
            | WeightsError::MissingTensor { path, .. }
            | WeightsError::TensorShape { path, .. }
            | WeightsError::Malformed { path, .. }
            | WeightsError::Torch { path, .. } => path,
        }
    }
}

/// Named tensors of a safetensors weights file, checked on the way out.
pub struct WeightStore {
    model: &'static str,
    path: PathBuf,
    tensors: HashMap<String, Tensor>,
    device: Device,
}

impl WeightStore {
    /// Reads every tensor of the safetensors file at `path` for `model` (named in errors);
    /// [`WeightStore::get`] moves them to `device`.
    pub fn open(model: &'static str, path: &Path, device: Device) -> Result<Self, WeightsError> {
        let meta = std::fs::metadata(path).map_err(|e| WeightsError::Missing {
            model,
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        if !meta.is_file() {
            return Err(WeightsError::Missing {
                model,
                path: path.to_path_buf(),
                reason: "not a file".into(),
            });
        }
        let list = Tensor::read_safetensors(path).map_err(|e| WeightsError::Corrupt {
            model,
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        Ok(Self {
            model,
            path: path.to_path_buf(),
            tensors: list.into_iter().collect(),
            device,
        })
    }

    /// A store over tensors already in memory (`origin` stands for the file in errors), as
    /// [`WeightStore::open`] would hold them after reading a file: for networks whose weights
    /// are built rather than read (tests with random weights).
    pub fn from_tensors(
        model: &'static str,
        origin: PathBuf,
        tensors: impl IntoIterator<Item = (String, Tensor)>,
        device: Device,
    ) -> Self {
        Self {
            model,
            path: origin,
            tensors: tensors.into_iter().collect(),
            device,
        }
    }

    /// The file the tensors came from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether the file holds a tensor called `name`.
    pub fn contains(&self, name: &str) -> bool {
        self.tensors.contains_key(name)
    }

    /// The shape of the tensor `name`, if the file holds it (to read a network's widths from
    /// its weights).
    pub fn shape(&self, name: &str) -> Option<Vec<i64>> {
        self.tensors.get(name).map(|t| t.size())
    }

    /// The error for a tensor `name` the network needs and the file lacks.
    pub fn missing(&self, name: &str) -> WeightsError {
        WeightsError::MissingTensor {
            model: self.model,
            path: self.path.clone(),
            name: name.to_string(),
        }
    }

    /// The error for tensors that do not fit together (`reason` says how).
    pub fn malformed(&self, reason: &str) -> WeightsError {
        WeightsError::Malformed {
            model: self.model,
            path: self.path.clone(),
            reason: reason.to_string(),
        }
    }

    /// The tensor `name`, which must be f32 of exactly `shape`, contiguous on the device.
    pub fn get(&self, name: &str, shape: &[i64]) -> Result<Tensor, WeightsError> {
        let t = self.tensors.get(name).ok_or_else(|| self.missing(name))?;
        if t.size() != shape || t.kind() != Kind::Float {
            return Err(WeightsError::TensorShape {
                model: self.model,
                path: self.path.clone(),
                name: name.to_string(),
                expected: shape.to_vec(),
                got: t.size(),
                kind: t.kind(),
            });
        }
        t.f_to_device(self.device)
            .and_then(|t| t.f_contiguous())
            .map_err(|source| WeightsError::Torch {
                model: self.model,
                path: self.path.clone(),
                name: name.to_string(),
                source: Box::new(source),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("mesa-tch-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn tensors_are_checked_by_name_shape_and_kind() {
        let d = temp("store");
        let p = d.join("w.safetensors");
        let a = Tensor::from_slice(&[1f32, 2., 3., 4., 5., 6.]).reshape([2, 3]);
        let b = Tensor::from_slice(&[1i64, 2]);
        Tensor::write_safetensors(&[("a", &a), ("b", &b)], &p).unwrap();
        let s = WeightStore::open("Test", &p, Device::Cpu).unwrap();
        assert!(s.contains("a") && !s.contains("c"));
        let got = s.get("a", &[2, 3]).unwrap();
        assert_eq!(
            Vec::<f32>::try_from(got.reshape([-1])).unwrap(),
            [1., 2., 3., 4., 5., 6.]
        );
        let e = s.get("a", &[3, 2]).unwrap_err();
        assert!(matches!(e, WeightsError::TensorShape { .. }), "{e}");
        assert!(e.to_string().contains("Test weights") && e.to_string().contains("`a`"));
        let e = s.get("b", &[2]).unwrap_err();
        assert!(matches!(e, WeightsError::TensorShape { .. }), "{e}");
        let e = s.get("c", &[1]).unwrap_err();
        assert!(matches!(e, WeightsError::MissingTensor { .. }), "{e}");
        assert_eq!(e.path(), p);
    }

    #[test]
    fn normalize_and_finite() {
        let x = Tensor::from_slice(&[3f32, 4., 0., 0.]).reshape([2, 2]);
        let n = Vec::<f32>::try_from(l2_normalize(&x, 1).unwrap().reshape([-1])).unwrap();
        assert_eq!(n, [0.6, 0.8, 0.0, 0.0]);
        assert!(all_finite(&x).unwrap());
        let bad = Tensor::from_slice(&[1f32, f32::NAN]);
        assert!(!all_finite(&bad).unwrap());
        assert!(!all_finite(&Tensor::from_slice(&[f32::INFINITY])).unwrap());
    }

    #[test]
    fn missing_and_corrupt_files_are_named() {
        let d = temp("files");
        let missing = d.join("none.safetensors");
        let e = WeightStore::open("Test", &missing, Device::Cpu)
            .err()
            .unwrap();
        assert!(matches!(e, WeightsError::Missing { .. }));
        assert!(e.to_string().contains("none.safetensors"), "{e}");
        assert!(e.to_string().contains("cargo xtask setup"), "{e}");
        let e = WeightStore::open("Test", &d, Device::Cpu).err().unwrap();
        assert!(matches!(e, WeightsError::Missing { .. }), "{e}");
        let corrupt = d.join("bad.safetensors");
        std::fs::write(&corrupt, b"not a safetensors file").unwrap();
        let e = WeightStore::open("Test", &corrupt, Device::Cpu)
            .err()
            .unwrap();
        assert!(matches!(e, WeightsError::Corrupt { .. }), "{e}");
        assert_eq!(e.path(), corrupt);
    }
}
