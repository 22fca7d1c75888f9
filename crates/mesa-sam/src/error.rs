//! Errors of the MobileSAM crate.

use std::path::PathBuf;

/// What can go wrong loading MobileSAM or running it.
#[derive(Debug, thiserror::Error)]
pub enum SamError {
    /// The weights file does not exist (or cannot be read).
    #[error("MobileSAM weights {path}: {reason}; run `cargo xtask setup` to create them")]
    WeightsMissing {
        /// The file that was looked for.
        path: PathBuf,
        /// Why it could not be read.
        reason: String,
    },
    /// The weights file is not a readable safetensors file.
    #[error(
        "MobileSAM weights {path} are corrupt ({reason}); run `cargo xtask setup` to recreate them"
    )]
    WeightsCorrupt {
        /// The file.
        path: PathBuf,
        /// What the reader said.
        reason: String,
    },
    /// A tensor the network needs is not in the weights file.
    #[error("MobileSAM weights {path}: tensor `{name}` is missing; run `cargo xtask setup` to recreate them")]
    MissingTensor {
        /// The file.
        path: PathBuf,
        /// The tensor's name (PyTorch state-dict key).
        name: String,
    },
    /// A tensor in the weights file has the wrong shape or dtype.
    #[error("MobileSAM weights {path}: tensor `{name}` has shape {got:?} ({kind}), expected {expected:?} (f32)")]
    TensorShape {
        /// The file.
        path: PathBuf,
        /// The tensor's name.
        name: String,
        /// Shape the network needs.
        expected: Vec<i64>,
        /// Shape found.
        got: Vec<i64>,
        /// Element kind found.
        kind: String,
    },
    /// An input the model cannot take (empty image, bad prompt, wrong tensor shape).
    #[error("MobileSAM input: {0}")]
    Input(String),
    /// An error inside libtorch.
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
}
