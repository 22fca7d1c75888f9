//! Mask ingestion for mesa-rs (design §3).
//!
//! * [`rle`]: COCO run-length encoding, compatible with pycocotools.
//! * [`coco`]: COCO RLE JSON writing.
#![warn(missing_docs)]
#![forbid(unsafe_code)]

pub mod coco;
pub mod error;
pub mod rle;

pub use coco::write_coco_rle_json;
pub use error::MaskError;
pub use rle::{Rle, RleError};
