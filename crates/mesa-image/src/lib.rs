//! Image files and pixels for mesa-rs, in one place.
//!
//! * [`load_rgb`] / [`decode_rgb`]: strict PNG/JPEG reading to [`RgbImage`] (truncated files,
//!   JPEGs with damaged data, sizes above [`MAX_IMAGE_SIDE`] / [`MAX_IMAGE_PIXELS`] and other
//!   formats are typed errors naming the file); [`load_rgb_with`] / [`decode_rgb_with`] take
//!   [`DecodeOptions`] ([`JpegStrictness::Lenient`] decodes damaged JPEGs as OpenCV does).
//!   JPEG is decoded by libjpeg-turbo's decoder (through `mozjpeg`, its fork, compiled from C
//!   by cargo) with libjpeg's defaults — accurate integer IDCT, fancy upsampling — so the
//!   pixels are exactly those OpenCV's `imread` and PIL see.
//! * [`save_png`]: PNG writing.
//! * [`resize_bilinear`]: the one resize of RGB images (bilinear, pixel centres aligned).
//! * [`hsv_to_rgb`], [`distinct_colour`], [`draw_rect_outline`], [`draw_line`], [`put_clipped`]:
//!   pictures.
//!
//! See `docs/image.md`.
#![warn(missing_docs)]
#![deny(unsafe_code)]

pub mod decode;
pub mod error;

mod colour;
mod draw;
mod jpeg_entropy;
mod jpeg_markers;
#[allow(unsafe_code)]
mod libjpeg;
mod png;
mod resize;

pub use colour::{distinct_colour, hsv_to_rgb};
pub use decode::{
    decode_rgb, decode_rgb_with, load_rgb, load_rgb_with, DecodeOptions, JpegStrictness,
    MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE, SUPPORTED_IMAGE_FORMATS,
};
pub use draw::{draw_line, draw_rect_outline, put_clipped};
pub use error::ImageError;
pub use mesa_core::{RgbImage, Size};
pub use png::{encode_png, save_png};
pub use resize::resize_bilinear;
