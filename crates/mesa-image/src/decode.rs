//! Strict reading of RGB image files (PNG and JPEG).
//!
//! JPEG files are decoded by libjpeg-turbo's decoder (the `mozjpeg` fork, compiled from C) with
//! libjpeg's defaults, accurate integer IDCT (`JDCT_ISLOW`) and fancy (triangle) chroma
//! upsampling, which is what OpenCV's `imread` and PIL use: the pixels, and so every keypoint a
//! network finds in them, are those of the field's Python tools. PNG goes through the `image`
//! crate (lossless: every decoder gives the same pixels).
//!
//! A decoder left to itself paints the missing part of a JPEG cut short grey (libjpeg warns and
//! goes on), fails on a PNG cut short with a bare "unexpected end of file", and meets an image
//! claiming a huge size only when it allocates it. This module refuses each case up front with an
//! [`ImageError`] naming the file:
//!
//! * a JPEG whose marker structure ends before the end-of-image marker `FF D9` (walked segment by
//!   segment, so an `FF D9` inside an EXIF thumbnail does not count; any bytes after `FF D9` —
//!   padding, MPF pictures — are allowed) → [`ImageError::TruncatedImage`];
//! * a PNG whose data ends early → [`ImageError::TruncatedImage`];
//! * a header size above [`MAX_IMAGE_SIDE`] a side or [`MAX_IMAGE_PIXELS`] in all, read from the
//!   header before decoding → [`ImageError::ImageTooLarge`];
//! * a CMYK JPEG, or any other format (BMP, GIF, TIFF, WebP, …) or unrecognised content →
//!   [`ImageError::UnsupportedImage`], listing [`SUPPORTED_IMAGE_FORMATS`];
//! * a JPEG whose entropy-coded data is damaged (bytes overwritten or missing inside a scan),
//!   found by an exact walk of its Huffman-coded data (`jpeg_entropy`) or by a libjpeg warning
//!   → [`ImageError::Corrupt`] saying what and where, unless [`DecodeOptions::jpeg`] is
//!   [`JpegStrictness::Lenient`];
//! * anything the decoder itself refuses → [`ImageError::Corrupt`] with its message.
//!
//! Strict is the default: libjpeg (and so OpenCV and PIL) decodes a damaged JPEG without error,
//! painting the damaged part and every block after it with garbage or grey, and features found
//! there would be matched as if they were the scene's. A damaged input is reported instead of
//! silently matched; [`JpegStrictness::Lenient`] decodes such files as OpenCV and PIL do.
//! Undamaged files give the same pixels in both modes. JPEG has no checksum: damage that leaves
//! the entropy-coded data consistent (a run of bytes that still decodes to valid blocks, the
//! right number of them) cannot be detected by any decoder; see `docs/image.md` for the shares
//! found.

use std::io::Cursor;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;

use image::ImageFormat;
use mesa_core::RgbImage;

use crate::jpeg_entropy::check_entropy_coded_data;
use crate::jpeg_markers::{jpeg_sof_dimensions, jpeg_structure};
use crate::libjpeg::{decompress_builder, LibjpegStop};
use crate::ImageError;

/// Largest width or height (pixels) of an image that is decoded.
pub const MAX_IMAGE_SIDE: u32 = 32_768;

/// Largest pixel count (width × height) of an image that is decoded: 100 megapixels.
pub const MAX_IMAGE_PIXELS: u64 = 100_000_000;

/// The image formats [`load_rgb`] decodes, as named in its errors.
pub const SUPPORTED_IMAGE_FORMATS: &str = "PNG, JPEG";

/// Bytes per pixel of the widest colour type a decoder may produce (RGBA, 16 bits a channel):
/// bounds the decoder's allocation at [`MAX_IMAGE_PIXELS`] such pixels.
const MAX_BYTES_PER_PIXEL: u64 = 8;

/// How image files are decoded ([`load_rgb_with`], [`decode_rgb_with`]); the default is the
/// strict decoding of [`load_rgb`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecodeOptions {
    /// Whether a JPEG whose entropy-coded data is damaged is refused or decoded.
    pub jpeg: JpegStrictness,
}

/// What decoding does with a JPEG whose entropy-coded data is damaged (libjpeg warns at most,
/// and goes on). A file cut short, too large or not PNG/JPEG is refused either way.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum JpegStrictness {
    /// Refuse it with [`ImageError::Corrupt`] (the default): the Huffman-coded data is walked
    /// exactly before decoding, and any libjpeg warning but one about metadata that does not
    /// enter the pixels (an unknown JFIF revision) stops the decode.
    #[default]
    Strict,
    /// Decode it as libjpeg, OpenCV and PIL do, damaged part included, without error (no walk,
    /// warnings ignored).
    Lenient,
}

/// Reads an image file (PNG or JPEG) as RGB8, strictly: a truncated or damaged file, a size
/// above the bounds or another format is an error naming the file (see the module
/// documentation). [`load_rgb_with`] with the default [`DecodeOptions`].
pub fn load_rgb(path: &Path) -> Result<RgbImage, ImageError> {
    load_rgb_with(path, DecodeOptions::default())
}

/// Reads an image file (PNG or JPEG) as RGB8 with `options`.
pub fn load_rgb_with(path: &Path, options: DecodeOptions) -> Result<RgbImage, ImageError> {
    let bytes = std::fs::read(path).map_err(|e| ImageError::io(path, e))?;
    decode_rgb_with(path, &bytes, options)
}

/// Decodes the bytes of an image file (PNG or JPEG) as RGB8, with the checks of [`load_rgb`];
/// `path` is only used in errors.
pub fn decode_rgb(path: &Path, bytes: &[u8]) -> Result<RgbImage, ImageError> {
    decode_rgb_with(path, bytes, DecodeOptions::default())
}

/// Decodes the bytes of an image file (PNG or JPEG) as RGB8 with `options`; `path` is only
/// used in errors.
pub fn decode_rgb_with(
    path: &Path,
    bytes: &[u8],
    options: DecodeOptions,
) -> Result<RgbImage, ImageError> {
    if bytes.is_empty() {
        return Err(ImageError::EmptyFile {
            path: path.to_path_buf(),
        });
    }
    let (format, name) = match image::guess_format(bytes) {
        Ok(ImageFormat::Png) => (ImageFormat::Png, "PNG"),
        Ok(ImageFormat::Jpeg) => (ImageFormat::Jpeg, "JPEG"),
        Ok(other) => return Err(unsupported(path, format_name(other))),
        Err(_) => {
            return Err(unsupported(
                path,
                format!(
                    "unrecognised content (first bytes {})",
                    bytes
                        .iter()
                        .take(8)
                        .map(|b| format!("{b:02x}"))
                        .collect::<Vec<_>>()
                        .join(" ")
                ),
            ))
        }
    };
    // The size first, from the header alone (also for a file that is nothing but a header).
    if let Some((w, h)) = header_dimensions(format, bytes) {
        check_size(path, w, h)?;
    }
    if format == ImageFormat::Jpeg {
        let structure = jpeg_structure(bytes).map_err(|detail| ImageError::TruncatedImage {
            path: path.to_path_buf(),
            format: name,
            detail,
        })?;
        if options.jpeg == JpegStrictness::Strict {
            check_entropy_coded_data(bytes, &structure.segments)
                .map_err(|detail| damaged(path, &detail))?;
        }
    }
    let img = match format {
        ImageFormat::Jpeg => decode_jpeg(path, bytes, options.jpeg)?,
        _ => decode_png(path, bytes)?,
    };
    if img.width() == 0 || img.height() == 0 {
        return Err(ImageError::corrupt(
            path,
            name,
            format!("the image is {}x{} pixels", img.width(), img.height()),
        ));
    }
    Ok(img)
}

/// PNG through the `image` crate, with its allocation bounded.
fn decode_png(path: &Path, bytes: &[u8]) -> Result<RgbImage, ImageError> {
    let name = "PNG";
    let mut reader = image::ImageReader::with_format(Cursor::new(bytes), ImageFormat::Png);
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE);
    limits.max_image_height = Some(MAX_IMAGE_SIDE);
    limits.max_alloc = Some(MAX_IMAGE_PIXELS * MAX_BYTES_PER_PIXEL);
    reader.limits(limits);
    let img = reader.decode().map_err(|e| match e {
        image::ImageError::IoError(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
            ImageError::TruncatedImage {
                path: path.to_path_buf(),
                format: name,
                detail: format!(
                    "the data ends before the image is complete ({} bytes; {io})",
                    bytes.len()
                ),
            }
        }
        // The header size passed `check_size`: the decoder's own bound caught something else.
        image::ImageError::Limits(limit) => ImageError::corrupt(
            path,
            name,
            format!(
                "cannot decode: {limit} (bounds: {MAX_IMAGE_SIDE} pixels a side, \
                 {MAX_IMAGE_PIXELS} pixels in all)"
            ),
        ),
        image::ImageError::Unsupported(u) => {
            unsupported(path, format!("this {name} variant ({u})"))
        }
        other => ImageError::corrupt(path, name, format!("cannot decode: {other}")),
    })?;
    let img = img.into_rgb8();
    let (w, h) = img.dimensions();
    RgbImage::from_raw(w, h, img.into_raw())
        .map_err(|e| ImageError::corrupt(path, name, e.to_string()))
}

/// JPEG through libjpeg-turbo's decoder, with libjpeg's (and OpenCV's and PIL's) settings.
///
/// libjpeg reports a fatal error by unwinding out of the C code (the error manager of
/// [`crate::libjpeg`] resumes a panic with the message, without the panic hook), and so does a
/// warning about damaged data in [`JpegStrictness::Strict`]; the unwind is caught here and
/// returned as [`ImageError::Corrupt`]. In [`JpegStrictness::Lenient`] warnings are ignored, as
/// OpenCV and PIL do.
fn decode_jpeg(
    path: &Path,
    bytes: &[u8],
    strictness: JpegStrictness,
) -> Result<RgbImage, ImageError> {
    let name = "JPEG";
    enum Outcome {
        Pixels(usize, usize, Vec<u8>),
        Cmyk,
    }
    let run = || -> std::io::Result<Outcome> {
        let refuse_damage = strictness == JpegStrictness::Strict;
        let mut d = decompress_builder(refuse_damage).from_mem(bytes)?;
        if matches!(
            d.color_space(),
            mozjpeg::ColorSpace::JCS_CMYK | mozjpeg::ColorSpace::JCS_YCCK
        ) {
            return Ok(Outcome::Cmyk);
        }
        d.dct_method(mozjpeg::DctMethod::IntegerSlow);
        d.do_fancy_upsampling(true);
        let mut started = d.rgb()?;
        let (w, h) = (started.width(), started.height());
        let pixels = started.read_scanlines::<u8>()?;
        started.finish()?;
        Ok(Outcome::Pixels(w, h, pixels))
    };
    let outcome = match catch_unwind(AssertUnwindSafe(run)) {
        Ok(Ok(outcome)) => outcome,
        Ok(Err(io)) => {
            return Err(ImageError::corrupt(
                path,
                name,
                format!("cannot decode: {io}"),
            ))
        }
        Err(payload) => {
            let detail = match payload.downcast::<LibjpegStop>() {
                Ok(stop) => match *stop {
                    LibjpegStop::Fatal(message) => message,
                    LibjpegStop::Damaged(warning) => return Err(damaged(path, &warning)),
                },
                // A panic of the Rust side of the decoder: its message.
                Err(other) => other
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| other.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_else(|| "libjpeg fatal error".to_string()),
            };
            return Err(ImageError::corrupt(path, name, detail));
        }
    };
    match outcome {
        Outcome::Cmyk => Err(unsupported(
            path,
            "this JPEG variant (CMYK/YCCK colour)".to_string(),
        )),
        Outcome::Pixels(w, h, pixels) => {
            let (w32, h32) = (
                u32::try_from(w).map_err(|_| ImageError::corrupt(path, name, "width"))?,
                u32::try_from(h).map_err(|_| ImageError::corrupt(path, name, "height"))?,
            );
            if pixels.len() != 3 * w * h {
                return Err(ImageError::corrupt(
                    path,
                    name,
                    format!(
                        "the decoder gave {} bytes for {w}x{h} RGB pixels",
                        pixels.len()
                    ),
                ));
            }
            RgbImage::from_raw(w32, h32, pixels)
                .map_err(|e| ImageError::corrupt(path, name, e.to_string()))
        }
    }
}

/// The refusal of a JPEG whose entropy-coded data is damaged (strict decoding).
fn damaged(path: &Path, what: &str) -> ImageError {
    ImageError::corrupt(
        path,
        "JPEG",
        format!(
            "damaged image data: {what} (strict decoding refuses it; JpegStrictness::Lenient \
             decodes it as OpenCV and PIL do)"
        ),
    )
}

fn unsupported(path: &Path, format: String) -> ImageError {
    ImageError::UnsupportedImage {
        path: path.to_path_buf(),
        format,
        supported: SUPPORTED_IMAGE_FORMATS,
    }
}

fn format_name(format: ImageFormat) -> String {
    match format {
        ImageFormat::Bmp => "BMP".into(),
        ImageFormat::Gif => "GIF".into(),
        ImageFormat::Tiff => "TIFF".into(),
        ImageFormat::WebP => "WebP".into(),
        ImageFormat::Pnm => "PNM".into(),
        ImageFormat::Tga => "TGA".into(),
        ImageFormat::Ico => "ICO".into(),
        ImageFormat::Hdr => "HDR".into(),
        ImageFormat::OpenExr => "OpenEXR".into(),
        ImageFormat::Avif => "AVIF".into(),
        ImageFormat::Qoi => "QOI".into(),
        ImageFormat::Dds => "DDS".into(),
        other => format!("{other:?}"),
    }
}

fn check_size(path: &Path, width: u32, height: u32) -> Result<(), ImageError> {
    if width > MAX_IMAGE_SIDE
        || height > MAX_IMAGE_SIDE
        || u64::from(width) * u64::from(height) > MAX_IMAGE_PIXELS
    {
        return Err(ImageError::ImageTooLarge {
            path: path.to_path_buf(),
            width,
            height,
            max_side: MAX_IMAGE_SIDE,
            max_pixels: MAX_IMAGE_PIXELS,
        });
    }
    Ok(())
}

/// The size declared by the header, read by hand (PNG `IHDR`, JPEG `SOFn`) so that a file that
/// is only a header still gives it, else by the decoder's header parser (no pixel allocation).
fn header_dimensions(format: ImageFormat, bytes: &[u8]) -> Option<(u32, u32)> {
    let own = match format {
        ImageFormat::Png => png_ihdr_dimensions(bytes),
        ImageFormat::Jpeg => jpeg_sof_dimensions(bytes),
        _ => None,
    };
    own.or_else(|| {
        let mut reader = image::ImageReader::with_format(Cursor::new(bytes), format);
        reader.no_limits();
        reader.into_dimensions().ok()
    })
}

/// Width and height of the `IHDR` chunk, which a PNG must start with.
fn png_ihdr_dimensions(bytes: &[u8]) -> Option<(u32, u32)> {
    if bytes.get(12..16)? != b"IHDR" {
        return None;
    }
    let w = u32::from_be_bytes(bytes.get(16..20)?.try_into().ok()?);
    let h = u32::from_be_bytes(bytes.get(20..24)?.try_into().ok()?);
    Some((w, h))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn size_bound_is_inclusive() {
        let p = Path::new("x.png");
        assert!(check_size(p, 10_000, 10_000).is_ok());
        assert!(check_size(p, MAX_IMAGE_SIDE, 3_051).is_ok());
        assert!(check_size(p, 10_001, 10_000).is_err());
        assert!(check_size(p, MAX_IMAGE_SIDE + 1, 1).is_err());
        assert!(check_size(p, 1, MAX_IMAGE_SIDE + 1).is_err());
    }
}
