//! Shared types of mesa-rs. Depends on nothing heavy.
//!
//! * [`frame`]: the three frames (image, graph, crop), [`Size`] and the per-axis [`Affine2`].
//! * [`boxf`]: [`BoxF`], the half-open axis-aligned box every stage uses.
//! * [`mask`]: [`Mask`] (a bit mask stored inside its tight pixel box) and [`Masks`].
//! * [`traits`]: [`AreaSimilarity`] and [`PointMatcher`], the seams between stages.
//! * [`image`]: [`RgbImage`], a minimal owned RGB8 buffer.
#![forbid(unsafe_code)]

pub mod boxf;
pub mod error;
pub mod frame;
pub mod image;
pub mod mask;
pub mod traits;
pub mod weights;

/// The shipped learned-similarity model folder, relative to the project root (weights +
/// `card.json`; read by `mesa match` and `cargo xtask eval similarity`).
pub const DEFAULT_SIMILARITY_MODEL_DIR: &str = "models/similarity-v4";

pub use boxf::BoxF;
pub use error::CoreError;
pub use frame::{Affine2, Size, DEFAULT_GRAPH_FRAME};
pub use image::RgbImage;
pub use mask::{Mask, Masks, PixelBox};
pub use traits::{AreaImageRef, AreaSimilarity, Correspondence, ImageSide, PointMatcher, Segment};
