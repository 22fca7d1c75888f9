//! Errors of the LighterGlue crate.

use std::path::PathBuf;

/// What can go wrong loading LighterGlue or running it.
#[derive(Debug, thiserror::Error)]
pub enum LightGlueError {
    /// The weights file does not exist (or cannot be read).
    #[error("LighterGlue weights {path}: {reason}; run `cargo xtask setup` to create them")]
    WeightsMissing {
        /// The file that was looked for.
        path: PathBuf,
        /// Why it could not be read.
        reason: String,
    },
    /// The weights file is not a readable safetensors file.
    #[error(
        "LighterGlue weights {path} are corrupt ({reason}); run `cargo xtask setup` to recreate them"
    )]
    WeightsCorrupt {
        /// The file.
        path: PathBuf,
        /// What the reader said.
        reason: String,
    },
    /// A tensor the network needs is not in the weights file.
    #[error(
        "LighterGlue weights {path}: tensor `{name}` is missing; run `cargo xtask setup` to recreate them"
    )]
    MissingTensor {
        /// The file.
        path: PathBuf,
        /// The tensor's name (kornia state-dict key, after the package's renames).
        name: String,
    },
    /// A tensor in the weights file has the wrong shape or dtype.
    #[error(
        "LighterGlue weights {path}: tensor `{name}` has shape {got:?} ({kind}), expected {expected:?} (f32); run `cargo xtask setup` to recreate them"
    )]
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
    /// An invalid configuration value.
    #[error("LighterGlue config: {0}")]
    Config(String),
    /// An input the network cannot take (wrong shape, descriptor dimension, non-finite values,
    /// keypoints outside the image, empty image size).
    #[error("LighterGlue input: {0}")]
    Input(String),
    /// The keypoint extractor (XFeat) failed.
    #[error(transparent)]
    Extractor(#[from] mesa_xfeat::XFeatError),
    /// An error inside libtorch.
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
}
