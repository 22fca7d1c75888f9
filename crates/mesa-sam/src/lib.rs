//! MobileSAM (Zhang et al., "Faster Segment Anything: Towards Lightweight SAM for Mobile
//! Applications", 2023) and SAM's automatic mask generator (Kirillov et al., "Segment
//! Anything", ICCV 2023) in Rust through `tch`, with the weights of the reference checkpoint
//! `mobile_sam.pt` (converted to safetensors by `cargo xtask setup`, names unchanged).
//!
//! * [`MobileSam`]: TinyViT image encoder ([`encoder::TinyVit`]), prompt encoder
//!   ([`decoder::PromptEncoder`]) and mask decoder; [`MobileSam::encode`] gives an
//!   [`ImageEmbedding`], [`MobileSam::predict`] masks for point/box [`Prompt`]s (as
//!   `SamPredictor.predict`), [`MobileSam::decode`] the batched low-resolution decoder.
//! * [`AutomaticMaskGenerator`]: "segment everything" with SAM's defaults ([`AmgOptions`]),
//!   giving [`SamMask`] records; [`to_masks`] converts them to [`mesa_core::Masks`].
//! * [`SamSegmenter`]: the generator as the pipeline's [`mesa_core::Segment`]er (graph-frame
//!   masks).
//!
//! Preprocessing follows the reference bit for bit: PIL's bilinear resize to the longest side
//! 1024 ([`preprocess::resize_bilinear_pil`]), SAM's pixel normalisation, zero padding at the
//! bottom and right. Coordinates are in original-image pixels, `(x, y)`.
#![warn(missing_docs)]

mod alloc;
pub mod amg;
pub mod decoder;
pub mod encoder;
pub mod error;
mod nn;
pub mod preprocess;
pub mod sam;
pub mod segmenter;
pub mod weights;

pub use alloc::retain_freed_memory;
pub use amg::{
    to_masks, AmgOptions, AmgProgress, AmgStats, AutomaticMaskGenerator, ProgressFn, SamMask,
    SamMode, UnknownSamMode,
};
pub use decoder::MaskOutput;
pub use error::SamError;
pub use preprocess::{InputFrame, ResizeMode};
pub use sam::{ImageEmbedding, MobileSam, PointLabel, Prediction, Prompt, MASK_THRESHOLD};
pub use segmenter::SamSegmenter;
/// The `tch` crate this one is built on (for `Device`, `Tensor`).
pub use tch;
pub use weights::{resolve_weights_path, WEIGHTS_DIR_ENV, WEIGHTS_FILE};

/// Sets the number of CPU threads libtorch uses (process-wide).
pub use mesa_tch::set_cpu_threads;
/// Why a weights file cannot serve the model (wrapped in this crate's error as `Weights`).
pub use mesa_tch::WeightsError;
