//! Loading any supported mask file, detected by content (docs/masks.md).

use std::path::{Path, PathBuf};

use mesa_core::{Mask, Masks, PixelBox, Size};
use serde_json::Value;

use crate::rle::Rle;
use crate::MaskError;

/// The default graph frame of mesa-rs: 640×480.
pub use mesa_core::DEFAULT_GRAPH_FRAME;

/// Largest frame (in pixels) a mask file may declare: 2^28 (e.g. 16384×16384).
pub const MAX_FRAME_PIXELS: u64 = 1 << 28;

/// Aspect-ratio difference (relative) above which a resize is reported as a warning.
pub const ASPECT_WARN: f64 = 0.01;
/// Aspect-ratio difference (relative) above which masks cannot be a resize of the image: error.
pub const ASPECT_ERROR: f64 = 0.05;

const PNG_MAGIC: &[u8] = b"\x89PNG\r\n\x1a\n";
const NPY_MAGIC: &[u8] = b"\x93NUMPY";

/// The supported input forms (docs/masks.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MaskFormat {
    /// SAM automatic-mask-generator folder: `N.png` per mask and `metadata.csv`.
    SamFolder,
    /// COCO RLE JSON (a list of records, or an object with `annotations`).
    CocoRle,
    /// Label-map PNG, 8- or 16-bit grey: each value other than the ignore value is one segment.
    LabelPng,
    /// NumPy `.npy` stack `N×H×W` (bool or integer, non-zero = set).
    NpyStack,
    /// NumPy `.npy` integer label map `H×W`.
    NpyLabelMap,
}

impl MaskFormat {
    /// A short human name.
    pub fn name(&self) -> &'static str {
        match self {
            MaskFormat::SamFolder => "SAM amg folder (N.png + metadata.csv)",
            MaskFormat::CocoRle => "COCO RLE JSON",
            MaskFormat::LabelPng => "label-map PNG",
            MaskFormat::NpyStack => "NumPy mask stack (N×H×W)",
            MaskFormat::NpyLabelMap => "NumPy label map (H×W)",
        }
    }
}

/// How to load.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LoadOptions {
    /// Frame to resize the masks to (nearest); `None` keeps the file's native size.
    pub graph_frame: Option<Size>,
    /// Size of the image the masks belong to; when given, the native size must be a resize of it
    /// (aspect ratios within [`ASPECT_ERROR`], warned above [`ASPECT_WARN`]) or be exactly the
    /// graph frame (masks already in the graph frame are accepted whatever the aspect).
    pub expected_image_size: Option<Size>,
    /// Label value meaning "unlabelled" in label maps (default 0).
    pub label_ignore: u32,
}

/// The result of [`load`].
#[derive(Debug, Clone)]
pub struct LoadedMasks {
    /// The format detected.
    pub format: MaskFormat,
    /// Size of the masks in the file.
    pub native_size: Size,
    /// The masks (empty ones dropped), in the graph frame when one was asked for, else native.
    pub masks: Masks,
    /// Number of empty masks dropped.
    pub empty_dropped: usize,
    /// Everything worth telling the user (also logged with `tracing::warn`).
    pub warnings: Vec<String>,
}

/// Masks as read, before validation: native frame, masks, scores and ids.
struct Raw {
    format: MaskFormat,
    frame: Size,
    entries: Vec<(Mask, Option<f32>, Option<String>)>,
}

/// Detects the format of `path` by content.
pub fn detect(path: &Path) -> Result<MaskFormat, MaskError> {
    let meta = std::fs::metadata(path).map_err(|e| MaskError::io(path, e))?;
    if meta.is_dir() {
        return if path.join("metadata.csv").is_file() {
            Ok(MaskFormat::SamFolder)
        } else {
            Err(MaskError::UnknownFormat {
                path: path.to_path_buf(),
                detail: "a folder without metadata.csv".into(),
            })
        };
    }
    let bytes = std::fs::read(path).map_err(|e| MaskError::io(path, e))?;
    detect_bytes(path, &bytes)
}

fn detect_bytes(path: &Path, bytes: &[u8]) -> Result<MaskFormat, MaskError> {
    if bytes.is_empty() {
        return Err(MaskError::EmptyFile {
            path: path.to_path_buf(),
        });
    }
    if bytes.starts_with(PNG_MAGIC) {
        return Ok(MaskFormat::LabelPng);
    }
    if bytes.starts_with(NPY_MAGIC) {
        // Stack or label map is decided when the header is read.
        return Ok(MaskFormat::NpyStack);
    }
    if path.file_name().is_some_and(|n| n == "metadata.csv") {
        return Ok(MaskFormat::SamFolder);
    }
    let first = bytes.iter().find(|b| !b.is_ascii_whitespace());
    match first {
        Some(b'[') | Some(b'{') => Ok(MaskFormat::CocoRle),
        None => Err(MaskError::EmptyFile {
            path: path.to_path_buf(),
        }),
        Some(_) => Err(MaskError::UnknownFormat {
            path: path.to_path_buf(),
            detail: format!("starts with bytes {:02x?}", &bytes[..bytes.len().min(8)]),
        }),
    }
}

/// Loads any supported mask file or folder, validates it and resizes it to
/// `opts.graph_frame` (nearest). Empty masks are dropped with a warning; zero masks is an error.
pub fn load(path: &Path, opts: &LoadOptions) -> Result<LoadedMasks, MaskError> {
    let _span = tracing::info_span!("load_masks", path = %path.display()).entered();
    let meta = std::fs::metadata(path).map_err(|e| MaskError::io(path, e))?;
    let raw = if meta.is_dir() {
        detect(path)?;
        read_sam_folder(path)?
    } else {
        let bytes = std::fs::read(path).map_err(|e| MaskError::io(path, e))?;
        match detect_bytes(path, &bytes)? {
            MaskFormat::LabelPng => read_label_png(path, &bytes, opts.label_ignore)?,
            MaskFormat::NpyStack | MaskFormat::NpyLabelMap => {
                read_npy(path, &bytes, opts.label_ignore)?
            }
            MaskFormat::CocoRle => read_coco_json(path, &bytes)?,
            MaskFormat::SamFolder => {
                let dir = path.parent().unwrap_or(Path::new("."));
                read_sam_folder(dir)?
            }
        }
    };
    finish(path, raw, opts)
}

/// Loads from bytes already in memory (not a SAM folder). `path` is only used in messages and
/// to name `metadata.csv`-less detection. Used by the fuzz targets.
pub fn load_bytes(path: &Path, bytes: &[u8], opts: &LoadOptions) -> Result<LoadedMasks, MaskError> {
    let raw = match detect_bytes(path, bytes)? {
        MaskFormat::LabelPng => read_label_png(path, bytes, opts.label_ignore)?,
        MaskFormat::NpyStack | MaskFormat::NpyLabelMap => read_npy(path, bytes, opts.label_ignore)?,
        MaskFormat::CocoRle => read_coco_json(path, bytes)?,
        MaskFormat::SamFolder => {
            return Err(MaskError::UnknownFormat {
                path: path.to_path_buf(),
                detail: "a SAM folder cannot be read from bytes".into(),
            })
        }
    };
    finish(path, raw, opts)
}

fn rel_aspect_diff(a: Size, b: Size) -> f64 {
    let ra = a.width as f64 / a.height.max(1) as f64;
    let rb = b.width as f64 / b.height.max(1) as f64;
    (ra / rb - 1.0).abs()
}

fn finish(path: &Path, raw: Raw, opts: &LoadOptions) -> Result<LoadedMasks, MaskError> {
    let mut warnings = Vec::new();
    let native = raw.frame;
    // Masks already in the graph frame (e.g. written by `mesa segment`, or SAM run at the graph
    // resolution as the reference does) are the image resized per axis: always accepted.
    let in_graph_frame = opts.graph_frame == Some(native);
    if let Some(img) = opts.expected_image_size.filter(|_| !in_graph_frame) {
        if img != native {
            let d = rel_aspect_diff(native, img);
            if d > ASPECT_ERROR {
                return Err(MaskError::SizeMismatch {
                    path: path.to_path_buf(),
                    found: native,
                    expected: img,
                    detail: format!(
                        "aspect ratios differ by {:.1}% (> {:.0}%), so the masks are not a resize of the image",
                        d * 100.0,
                        ASPECT_ERROR * 100.0
                    ),
                });
            }
            if d > ASPECT_WARN {
                warnings.push(format!(
                    "masks are {}x{} and the image {}x{}: aspect ratios differ by {:.1}%; resizing anyway",
                    native.width,
                    native.height,
                    img.width,
                    img.height,
                    d * 100.0
                ));
            }
        }
    }
    let target = opts.graph_frame.unwrap_or(native);
    if target.width == 0 || target.height == 0 {
        return Err(MaskError::SizeMismatch {
            path: path.to_path_buf(),
            found: native,
            expected: target,
            detail: "the graph frame is empty".into(),
        });
    }
    if target != native {
        tracing::info!(
            "resizing masks {}x{} -> {}x{} (nearest)",
            native.width,
            native.height,
            target.width,
            target.height
        );
    }
    let total = raw.entries.len();
    let mut masks = Masks::new(target);
    let mut empty_dropped = 0usize;
    let mut empty_ids = Vec::new();
    for (i, (mask, score, id)) in raw.entries.into_iter().enumerate() {
        let mask = if target != native {
            mask.resize_nearest(target)
        } else {
            mask
        };
        if mask.is_empty() {
            empty_dropped += 1;
            if empty_ids.len() < 10 {
                empty_ids.push(id.clone().unwrap_or_else(|| i.to_string()));
            }
            continue;
        }
        masks.push(mask, score, id);
    }
    if empty_dropped > 0 {
        warnings.push(format!(
            "dropped {empty_dropped} empty mask(s) (ids {}{})",
            empty_ids.join(", "),
            if empty_dropped > empty_ids.len() {
                ", …"
            } else {
                ""
            }
        ));
    }
    for w in &warnings {
        tracing::warn!("{}: {w}", path.display());
    }
    if masks.is_empty() {
        return Err(MaskError::NoMasks {
            path: path.to_path_buf(),
            detail: if total > 0 {
                format!(" ({total} mask(s), all empty)")
            } else {
                String::new()
            },
        });
    }
    Ok(LoadedMasks {
        format: raw.format,
        native_size: native,
        masks,
        empty_dropped,
        warnings,
    })
}

fn check_frame(path: &Path, format: &'static str, w: u64, h: u64) -> Result<Size, MaskError> {
    if w == 0 || h == 0 {
        return Err(MaskError::corrupt(
            path,
            format,
            format!("mask size {w}x{h} is empty"),
        ));
    }
    if w.saturating_mul(h) > MAX_FRAME_PIXELS || w > u32::MAX as u64 || h > u32::MAX as u64 {
        return Err(MaskError::corrupt(
            path,
            format,
            format!("mask size {w}x{h} is larger than {MAX_FRAME_PIXELS} pixels"),
        ));
    }
    Ok(Size::new(w as u32, h as u32))
}

// ---------------------------------------------------------------------------------------------
// COCO RLE JSON

const COCO: &str = "COCO RLE JSON";

fn read_coco_json(path: &Path, bytes: &[u8]) -> Result<Raw, MaskError> {
    let value: Value = serde_json::from_slice(bytes)
        .map_err(|e| MaskError::corrupt(path, COCO, format!("invalid JSON: {e}")))?;
    let records = match &value {
        Value::Array(a) => a,
        Value::Object(o) => match o.get("annotations") {
            Some(Value::Array(a)) => a,
            Some(_) => {
                return Err(MaskError::corrupt(
                    path,
                    COCO,
                    "`annotations` is not a list",
                ))
            }
            None => {
                return Err(MaskError::UnknownFormat {
                    path: path.to_path_buf(),
                    detail: "a JSON object without `annotations`".into(),
                })
            }
        },
        _ => {
            return Err(MaskError::UnknownFormat {
                path: path.to_path_buf(),
                detail: "JSON that is neither a list nor an object".into(),
            })
        }
    };
    if records.is_empty() {
        return Err(MaskError::NoMasks {
            path: path.to_path_buf(),
            detail: " (empty list of records)".into(),
        });
    }
    let mut frame: Option<Size> = None;
    let mut entries = Vec::with_capacity(records.len());
    for (i, rec) in records.iter().enumerate() {
        let bad = |detail: String| MaskError::corrupt(path, COCO, format!("record #{i}: {detail}"));
        let seg = rec
            .get("segmentation")
            .ok_or_else(|| bad("no `segmentation`".into()))?;
        let Value::Object(seg) = seg else {
            return Err(bad(
                "`segmentation` is not an RLE object (polygons are not supported)".into(),
            ));
        };
        let size = seg
            .get("size")
            .and_then(Value::as_array)
            .ok_or_else(|| bad("`segmentation.size` is not [h, w]".into()))?;
        let dims: Vec<u64> = size.iter().filter_map(Value::as_u64).collect();
        if dims.len() != 2 || size.len() != 2 {
            return Err(bad("`segmentation.size` is not [h, w]".into()));
        }
        let f = check_frame(path, COCO, dims[1], dims[0])?;
        match frame {
            None => frame = Some(f),
            Some(prev) if prev != f => {
                return Err(bad(format!(
                    "size {}x{} differs from the first record's {}x{}",
                    f.width, f.height, prev.width, prev.height
                )))
            }
            _ => {}
        }
        let rle = match seg.get("counts") {
            Some(Value::String(s)) => {
                Rle::from_compressed_str(f.height, f.width, s).map_err(|source| MaskError::Rle {
                    path: path.to_path_buf(),
                    record: i,
                    source,
                })?
            }
            Some(Value::Array(a)) => {
                let mut counts = Vec::with_capacity(a.len());
                for (j, v) in a.iter().enumerate() {
                    let c = v
                        .as_u64()
                        .filter(|&c| c <= u32::MAX as u64)
                        .ok_or_else(|| bad(format!("counts[{j}] = {v} is not a count")))?;
                    counts.push(c as u32);
                }
                Rle::from_counts(f.height, f.width, counts).map_err(|source| MaskError::Rle {
                    path: path.to_path_buf(),
                    record: i,
                    source,
                })?
            }
            _ => {
                return Err(bad(
                    "`segmentation.counts` is neither a string nor a list".into()
                ))
            }
        };
        let mask = rle.decode().map_err(|source| MaskError::Rle {
            path: path.to_path_buf(),
            record: i,
            source,
        })?;
        let score = rec
            .get("predicted_iou")
            .or_else(|| rec.get("score"))
            .and_then(Value::as_f64)
            .map(|s| s as f32);
        let id = match rec.get("id") {
            Some(Value::Number(n)) => n.to_string(),
            Some(Value::String(s)) => s.clone(),
            _ => i.to_string(),
        };
        entries.push((mask, score, Some(id)));
    }
    Ok(Raw {
        format: MaskFormat::CocoRle,
        // `records` is non-empty, so the first record set the frame.
        frame: frame.unwrap_or(Size::new(0, 0)),
        entries,
    })
}

// ---------------------------------------------------------------------------------------------
// Label-map PNG

const PNG: &str = "label-map PNG";

/// Builds one mask per distinct label (≠ `ignore`) of a row-major label raster.
fn masks_from_labels<T: Copy + Into<u64>>(
    frame: Size,
    labels: &[T],
    ignore: u64,
) -> Vec<(Mask, Option<f32>, Option<String>)> {
    use std::collections::BTreeMap;
    let w = frame.width as usize;
    let mut boxes: BTreeMap<u64, PixelBox> = BTreeMap::new();
    for (y, row) in labels.chunks_exact(w.max(1)).enumerate() {
        for (x, &v) in row.iter().enumerate() {
            let v: u64 = v.into();
            if v == ignore {
                continue;
            }
            let (x, y) = (x as u32, y as u32);
            boxes
                .entry(v)
                .and_modify(|b| {
                    b.x0 = b.x0.min(x);
                    b.x1 = b.x1.max(x + 1);
                    b.y0 = b.y0.min(y);
                    b.y1 = b.y1.max(y + 1);
                })
                .or_insert(PixelBox {
                    x0: x,
                    y0: y,
                    x1: x + 1,
                    y1: y + 1,
                });
        }
    }
    boxes
        .into_iter()
        .map(|(label, b)| {
            let bw = b.width() as usize;
            let mut bits = Vec::with_capacity(bw * b.height() as usize);
            for y in b.y0 as usize..b.y1 as usize {
                let row = &labels[y * w + b.x0 as usize..y * w + b.x1 as usize];
                bits.extend(row.iter().map(|&v| Into::<u64>::into(v) == label));
            }
            // The box lies inside the frame and `bits` has its area: cannot fail.
            let mask = Mask::from_box_bits(frame, b, bits).unwrap_or_else(|_| Mask::empty(frame));
            (mask, None, Some(label.to_string()))
        })
        .collect()
}

fn decode_png(
    path: &Path,
    bytes: &[u8],
    format: &'static str,
) -> Result<image::DynamicImage, MaskError> {
    let mut reader =
        image::ImageReader::with_format(std::io::Cursor::new(bytes), image::ImageFormat::Png);
    let mut limits = image::Limits::default();
    limits.max_alloc = Some(1 << 30);
    limits.max_image_width = Some(1 << 16);
    limits.max_image_height = Some(1 << 16);
    reader.limits(limits);
    let img = reader
        .decode()
        .map_err(|e| MaskError::corrupt(path, format, format!("cannot decode PNG: {e}")))?;
    check_frame(path, format, img.width() as u64, img.height() as u64)?;
    Ok(img)
}

fn read_label_png(path: &Path, bytes: &[u8], ignore: u32) -> Result<Raw, MaskError> {
    let img = decode_png(path, bytes, PNG)?;
    let frame = Size::new(img.width(), img.height());
    let entries = match img {
        image::DynamicImage::ImageLuma8(g) => masks_from_labels(frame, g.as_raw(), ignore as u64),
        image::DynamicImage::ImageLuma16(g) => masks_from_labels(frame, g.as_raw(), ignore as u64),
        other => {
            return Err(MaskError::corrupt(
                path,
                PNG,
                format!(
                    "colour type {:?}; a label map must be 8- or 16-bit greyscale",
                    other.color()
                ),
            ))
        }
    };
    Ok(Raw {
        format: MaskFormat::LabelPng,
        frame,
        entries,
    })
}

// ---------------------------------------------------------------------------------------------
// SAM amg folder

const SAM: &str = "SAM amg folder";

fn read_sam_folder(dir: &Path) -> Result<Raw, MaskError> {
    let csv_path = dir.join("metadata.csv");
    let text = std::fs::read_to_string(&csv_path).map_err(|e| MaskError::io(&csv_path, e))?;
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let header = lines.next().ok_or_else(|| MaskError::EmptyFile {
        path: csv_path.clone(),
    })?;
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    let col = |name: &str| cols.iter().position(|c| *c == name);
    let id_col = col("id").ok_or_else(|| {
        MaskError::corrupt(
            &csv_path,
            SAM,
            format!("header {header:?} has no `id` column"),
        )
    })?;
    let iou_col = col("predicted_iou");
    let mut frame: Option<Size> = None;
    let mut entries = Vec::new();
    for (lineno, line) in lines.enumerate() {
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let bad = |detail: String| {
            MaskError::corrupt(&csv_path, SAM, format!("line {}: {detail}", lineno + 2))
        };
        if fields.len() != cols.len() {
            return Err(bad(format!(
                "{} fields, the header has {}",
                fields.len(),
                cols.len()
            )));
        }
        let id = fields[id_col];
        let n: u64 = id
            .parse()
            .map_err(|_| bad(format!("id {id:?} is not a number")))?;
        let score = iou_col.and_then(|c| fields[c].parse::<f32>().ok());
        let png_path = dir.join(format!("{n}.png"));
        let bytes = std::fs::read(&png_path).map_err(|e| MaskError::io(&png_path, e))?;
        if bytes.is_empty() {
            return Err(MaskError::EmptyFile { path: png_path });
        }
        let img = decode_png(&png_path, &bytes, SAM)?.into_luma8();
        let f = Size::new(img.width(), img.height());
        match frame {
            None => frame = Some(f),
            Some(prev) if prev != f => {
                return Err(MaskError::SizeMismatch {
                    path: png_path,
                    found: f,
                    expected: prev,
                    detail: "mask PNGs of one folder differ in size".into(),
                })
            }
            _ => {}
        }
        let full: Vec<bool> = img.as_raw().iter().map(|&v| v > 127).collect();
        let mask = Mask::from_full(f, &full)
            .map_err(|e| MaskError::corrupt(&png_path, SAM, e.to_string()))?;
        entries.push((mask, score, Some(n.to_string())));
    }
    let Some(frame) = frame else {
        return Err(MaskError::NoMasks {
            path: csv_path,
            detail: " (metadata.csv lists no mask)".into(),
        });
    };
    Ok(Raw {
        format: MaskFormat::SamFolder,
        frame,
        entries,
    })
}

// ---------------------------------------------------------------------------------------------
// NumPy .npy

const NPY: &str = "NumPy .npy";

/// Checks the header's `shape` before npyz reads it: every dimension a number, the product
/// not overflowing and not above the byte count (each element takes at least one byte).
/// Deepest bracket nesting allowed in an `.npy` header. A valid header (a dict with a shape tuple
/// and a plain dtype string) nests 2 deep; npyz's header parser takes exponential time on deeply
/// nested brackets (found by fuzzing: 48 `[` took seconds), so deeper headers are refused first.
const NPY_MAX_HEADER_NESTING: usize = 8;

/// The header text of an `.npy` file (between the length field and the data), when the length
/// field is readable.
fn npy_header(bytes: &[u8]) -> Option<&[u8]> {
    let major = *bytes.get(6)?;
    let (start, len) = if major == 1 {
        (
            10,
            u16::from_le_bytes([*bytes.get(8)?, *bytes.get(9)?]) as usize,
        )
    } else {
        let b = bytes.get(8..12)?;
        (
            12usize,
            u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize,
        )
    };
    bytes.get(start..start.checked_add(len)?.min(bytes.len()))
}

fn precheck_npy_shape(path: &Path, bytes: &[u8]) -> Result<(), MaskError> {
    if let Some(header) = npy_header(bytes) {
        let (mut depth, mut deepest) = (0usize, 0usize);
        for &c in header {
            match c {
                b'(' | b'[' | b'{' => {
                    depth += 1;
                    deepest = deepest.max(depth);
                }
                b')' | b']' | b'}' => depth = depth.saturating_sub(1),
                _ => {}
            }
        }
        if deepest > NPY_MAX_HEADER_NESTING {
            return Err(MaskError::corrupt(
                path,
                NPY,
                format!("the header nests brackets {deepest} deep (at most {NPY_MAX_HEADER_NESTING} allowed)"),
            ));
        }
    }
    let head = &bytes[..bytes.len().min(4096)];
    let text = String::from_utf8_lossy(head);
    let Some(start) = text.find("'shape'") else {
        return Ok(()); // npyz reports the malformed header.
    };
    let rest = &text[start..];
    let (Some(open), Some(close)) = (rest.find('('), rest.find(')')) else {
        return Err(MaskError::corrupt(
            path,
            NPY,
            "malformed `shape` in the header",
        ));
    };
    if close < open {
        return Err(MaskError::corrupt(
            path,
            NPY,
            "malformed `shape` in the header",
        ));
    }
    let mut product: u64 = 1;
    for dim in rest[open + 1..close]
        .split(',')
        .map(str::trim)
        .filter(|d| !d.is_empty())
    {
        let d: u64 = dim
            .trim_end_matches('L')
            .parse()
            .map_err(|_| MaskError::corrupt(path, NPY, format!("shape dimension {dim:?}")))?;
        product = product
            .checked_mul(d)
            .filter(|&p| p <= bytes.len() as u64)
            .ok_or_else(|| {
                MaskError::corrupt(
                    path,
                    NPY,
                    "the shape promises more elements than the file holds (truncated?)",
                )
            })?;
    }
    Ok(())
}

/// Reads the elements as `u64` (bool and unsigned) or `i64` mapped to `u64` by two's complement
/// (only compared to 0 / between themselves).
fn npy_values(path: &Path, npy: npyz::NpyFile<&[u8]>) -> Result<Vec<u64>, MaskError> {
    use npyz::TypeChar;
    let dtype = npy.dtype();
    let npyz::DType::Plain(ts) = &dtype else {
        return Err(MaskError::corrupt(
            path,
            NPY,
            format!("structured dtype {}", dtype.descr()),
        ));
    };
    let v: Vec<u64> = match (ts.type_char(), ts.size_field()) {
        (TypeChar::Bool, 1) => npy_widened::<bool>(path, npy, u64::from)?,
        (TypeChar::Uint, 1) => npy_widened::<u8>(path, npy, u64::from)?,
        (TypeChar::Uint, 2) => npy_widened::<u16>(path, npy, u64::from)?,
        (TypeChar::Uint, 4) => npy_widened::<u32>(path, npy, u64::from)?,
        (TypeChar::Uint, 8) => npy_widened::<u64>(path, npy, |x| x)?,
        (TypeChar::Int, 1) => npy_widened::<i8>(path, npy, |x| x as i64 as u64)?,
        (TypeChar::Int, 2) => npy_widened::<i16>(path, npy, |x| x as i64 as u64)?,
        (TypeChar::Int, 4) => npy_widened::<i32>(path, npy, |x| x as i64 as u64)?,
        (TypeChar::Int, 8) => npy_widened::<i64>(path, npy, |x| x as u64)?,
        _ => {
            return Err(MaskError::corrupt(
                path,
                NPY,
                format!("dtype {} is not bool or integer", dtype.descr()),
            ))
        }
    };
    Ok(v)
}

/// The elements of `npy` read as `T`, each widened to `u64` by `widen`.
fn npy_widened<T: npyz::Deserialize>(
    path: &Path,
    npy: npyz::NpyFile<&[u8]>,
    widen: impl Fn(T) -> u64,
) -> Result<Vec<u64>, MaskError> {
    let values = npy
        .into_vec::<T>()
        .map_err(|e| MaskError::corrupt(path, NPY, format!("cannot read data: {e}")))?;
    Ok(values.into_iter().map(widen).collect())
}

/// Whether the header text declares an object dtype (`'descr': '|O'`), for headers npyz cannot
/// parse.
fn npy_header_is_pickle(bytes: &[u8]) -> bool {
    let header = npy_header(bytes).unwrap_or(&bytes[..bytes.len().min(4096)]);
    let text = String::from_utf8_lossy(header);
    ["'|O", "\"|O"].iter().any(|p| text.contains(p))
}

fn pickled(path: &Path, descr: String) -> MaskError {
    MaskError::PickledNpy {
        path: path.to_path_buf(),
        descr,
    }
}

fn read_npy(path: &Path, bytes: &[u8], ignore: u32) -> Result<Raw, MaskError> {
    precheck_npy_shape(path, bytes)?;
    let npy = npyz::NpyFile::new(bytes).map_err(|e| {
        if npy_header_is_pickle(bytes) {
            pickled(path, "|O".into())
        } else {
            MaskError::corrupt(path, NPY, format!("bad header: {e}"))
        }
    })?;
    // Before the shape is looked at: SAM's pickled output is 1-D (a list of dicts), so a check
    // after the shape dispatch (as `npy_values` had) never ran.
    if let npyz::DType::Plain(t) = npy.dtype() {
        if t.type_char() == npyz::TypeChar::Object {
            return Err(pickled(path, t.to_string()));
        }
    }
    let shape = npy.shape().to_vec();
    let fortran = npy.order() == npyz::Order::Fortran;
    let is_bool =
        matches!(npy.dtype(), npyz::DType::Plain(ref t) if t.type_char() == npyz::TypeChar::Bool);
    match shape.len() {
        3 => {
            let (n, h, w) = (shape[0], shape[1], shape[2]);
            let frame = check_frame(path, NPY, w, h)?;
            let values = npy_values(path, npy)?;
            let (n, h, w) = (n as usize, h as usize, w as usize);
            if values.len() != n * h * w {
                return Err(MaskError::corrupt(path, NPY, "data shorter than the shape"));
            }
            let mut entries = Vec::with_capacity(n);
            let mut full = vec![false; h * w];
            for k in 0..n {
                for y in 0..h {
                    for x in 0..w {
                        let idx = if fortran {
                            k + n * (y + h * x)
                        } else {
                            (k * h + y) * w + x
                        };
                        full[y * w + x] = values[idx] != 0;
                    }
                }
                let mask = Mask::from_full(frame, &full)
                    .map_err(|e| MaskError::corrupt(path, NPY, e.to_string()))?;
                entries.push((mask, None, Some(k.to_string())));
            }
            Ok(Raw {
                format: MaskFormat::NpyStack,
                frame,
                entries,
            })
        }
        2 => {
            let (h, w) = (shape[0], shape[1]);
            let frame = check_frame(path, NPY, w, h)?;
            let values = npy_values(path, npy)?;
            let (h, w) = (h as usize, w as usize);
            if values.len() != h * w {
                return Err(MaskError::corrupt(path, NPY, "data shorter than the shape"));
            }
            let labels: Vec<u64> = if fortran {
                (0..h * w).map(|i| values[(i % w) * h + i / w]).collect()
            } else {
                values
            };
            if is_bool {
                // A single bool mask H×W: one mask.
                let full: Vec<bool> = labels.iter().map(|&v| v != 0).collect();
                let mask = Mask::from_full(frame, &full)
                    .map_err(|e| MaskError::corrupt(path, NPY, e.to_string()))?;
                return Ok(Raw {
                    format: MaskFormat::NpyStack,
                    frame,
                    entries: vec![(mask, None, Some("0".into()))],
                });
            }
            Ok(Raw {
                format: MaskFormat::NpyLabelMap,
                frame,
                entries: masks_from_labels(frame, &labels, ignore as u64),
            })
        }
        d => Err(MaskError::corrupt(
            path,
            NPY,
            format!(
                "shape {shape:?} has {d} dimensions; expected N×H×W (stack) or H×W (label map)"
            ),
        )),
    }
}

/// A path for messages when loading from bytes.
pub fn anonymous_path() -> PathBuf {
    PathBuf::from("<memory>")
}
