//! Error kinds shared by the stages.

/// Errors that the shared types and traits can report.
#[derive(Debug, thiserror::Error)]
pub enum CoreError {
    /// A mask or image buffer does not have the length its size promises.
    #[error("buffer of {got} elements does not match {width}x{height}")]
    BufferSize {
        /// Elements found.
        got: usize,
        /// Declared width.
        width: u32,
        /// Declared height.
        height: u32,
    },
    /// A transform that cannot be inverted (zero scale) was asked for its inverse.
    #[error("transform has a zero scale and cannot be inverted")]
    Singular,
    /// A value that must be finite was NaN or infinite.
    #[error("non-finite value in {what}")]
    NonFinite {
        /// What held the value.
        what: String,
    },
    /// A backend (similarity, point matcher) failed.
    #[error("{backend}: {message}")]
    Backend {
        /// Which backend.
        backend: String,
        /// What went wrong.
        message: String,
    },
}
