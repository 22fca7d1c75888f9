//! Errors of the ALIKED crate.

/// What can go wrong loading ALIKED or running it.
#[derive(Debug, thiserror::Error)]
pub enum AlikedError {
    /// The weights file is missing or corrupt, or lacks a tensor of the right shape.
    #[error(transparent)]
    Weights(#[from] mesa_tch::WeightsError),
    /// An invalid configuration value.
    #[error("ALIKED config: {0}")]
    Config(String),
    /// An input the network cannot take (wrong shape, too small, non-finite values).
    #[error("ALIKED input: {0}")]
    Input(String),
    /// An error inside libtorch.
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
}
