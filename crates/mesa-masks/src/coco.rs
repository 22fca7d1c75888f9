//! COCO RLE JSON: writing (and the record types shared with reading).

use std::io::Write;
use std::path::Path;

use mesa_core::Masks;
use serde::Serialize;

use crate::rle::Rle;
use crate::MaskError;

/// The `segmentation` object of a COCO RLE record.
#[derive(Debug, Clone, Serialize)]
pub struct RleJson {
    /// `[height, width]`.
    pub size: [u32; 2],
    /// Compressed counts string.
    pub counts: String,
}

/// One written record.
#[derive(Debug, Clone, Serialize)]
pub struct CocoRecord {
    /// The mask as compressed RLE.
    pub segmentation: RleJson,
    /// Number of set pixels.
    pub area: u64,
    /// Tight box `[x, y, w, h]` in pixels (COCO convention).
    pub bbox: [u32; 4],
    /// The mask's score, when it has one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub predicted_iou: Option<f32>,
    /// Index of the mask in the set.
    pub id: usize,
}

/// The records of `masks`, in order.
pub fn to_coco_records(masks: &Masks) -> Vec<CocoRecord> {
    masks
        .entries
        .iter()
        .enumerate()
        .map(|(i, e)| {
            let rle = Rle::encode(&e.mask);
            let b = e.mask.bbox();
            CocoRecord {
                segmentation: RleJson {
                    size: [rle.height, rle.width],
                    counts: rle.to_compressed_string(),
                },
                area: e.mask.pixel_count(),
                bbox: [b.x0, b.y0, b.width(), b.height()],
                predicted_iou: e.score.filter(|s| s.is_finite()),
                id: i,
            }
        })
        .collect()
}

/// Writes `masks` as a COCO RLE JSON list of records
/// `{"segmentation": {"size": [h, w], "counts": "…"}, "area", "bbox": [x, y, w, h],
/// "predicted_iou" (when present), "id"}`.
pub fn write_coco_rle_json(path: &Path, masks: &Masks) -> Result<(), MaskError> {
    let records = to_coco_records(masks);
    let file = std::fs::File::create(path).map_err(|e| MaskError::io(path, e))?;
    let mut w = std::io::BufWriter::new(file);
    serde_json::to_writer(&mut w, &records).map_err(|e| MaskError::io(path, e.into()))?;
    w.write_all(b"\n")
        .and_then(|_| w.flush())
        .map_err(|e| MaskError::io(path, e))?;
    Ok(())
}
