//! Errors of the LightGlue crate.

/// What can go wrong loading LightGlue or running it.
#[derive(Debug, thiserror::Error)]
pub enum LightGlueError {
    /// The weights file is missing or corrupt, or lacks a tensor of the right shape.
    #[error(transparent)]
    Weights(#[from] mesa_tch::WeightsError),
    /// An invalid configuration value.
    #[error("LightGlue config: {0}")]
    Config(String),
    /// An input the network cannot take (wrong shape, descriptor dimension, non-finite values,
    /// keypoints outside the image, empty image size).
    #[error("LightGlue input: {0}")]
    Input(String),
    /// The keypoint extractor (XFeat) failed.
    #[error(transparent)]
    Extractor(#[from] mesa_xfeat::XFeatError),
    /// The keypoint extractor (ALIKED) failed (boxed: the error is large).
    #[error(transparent)]
    Aliked(Box<mesa_aliked::AlikedError>),
    /// An error inside libtorch.
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
}

impl From<mesa_aliked::AlikedError> for LightGlueError {
    fn from(e: mesa_aliked::AlikedError) -> Self {
        Self::Aliked(Box::new(e))
    }
}
