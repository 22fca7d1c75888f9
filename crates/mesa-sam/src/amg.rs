//! SAM's automatic mask generator ("segment everything", `automatic_mask_generator.py` and
//! `utils/amg.py`): a grid of single-point prompts, three masks per point, filtered by
//! predicted IoU and stability score, deduplicated by box NMS, optionally over crop layers and
//! with small regions and holes removed.
//!
//! Work is arranged so that only masks that can survive are upsampled: the predicted-IoU
//! filter runs on the decoder's outputs before any mask is postprocessed (it does not depend on
//! the masks), and only the masks that pass it are upsampled to the image frame, where the
//! stability score, the boxes and the NMS are computed exactly as in the reference.

use mesa_core::{Mask, Masks, PixelBox, RgbImage, Size};
use tch::{Device, Kind, Tensor};

use crate::decoder::{ImageSide, MaskOutput};
use crate::sam::{ImageEmbedding, MobileSam, MASK_THRESHOLD};
use crate::SamError;

/// Options of the automatic mask generator; [`Default`] gives SAM's defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct AmgOptions {
    /// Points per side of the prompt grid (32: 1024 points).
    pub points_per_side: usize,
    /// Points per decoder batch (32; SAM uses 64). The result does not depend on it, and
    /// neither do speed or memory much: the decoder works through a batch 4 prompts at a time.
    pub points_per_batch: usize,
    /// Keep masks whose predicted IoU is above this (0.88).
    pub pred_iou_thresh: f32,
    /// Keep masks whose stability score is at least this (0.95).
    pub stability_score_thresh: f32,
    /// Logit offset of the stability score (1.0).
    pub stability_score_offset: f64,
    /// Box IoU above which NMS drops the lower-scored mask (0.7).
    pub box_nms_thresh: f32,
    /// Crop layers (0: the whole image only); layer i adds (2^i)² crops.
    pub crop_n_layers: usize,
    /// Box NMS threshold between crops (0.7).
    pub crop_nms_thresh: f32,
    /// Overlap of neighbouring crops as a fraction of the short side (512 / 1500).
    pub crop_overlap_ratio: f64,
    /// Points per side in crop layer i are divided by this^i (1).
    pub crop_n_points_downscale_factor: usize,
    /// When > 0, holes and islands smaller than this many pixels are removed from every mask,
    /// then NMS runs again (0: off).
    pub min_mask_region_area: u64,
    /// Masks upsampled per step when postprocessing (8; memory: ~2.5 MB per mask at
    /// 640×480, kept small so the allocator reuses the buffers).
    pub upsample_chunk: usize,
}

impl Default for AmgOptions {
    fn default() -> Self {
        Self {
            points_per_side: 32,
            points_per_batch: 32,
            pred_iou_thresh: 0.88,
            stability_score_thresh: 0.95,
            stability_score_offset: 1.0,
            box_nms_thresh: 0.7,
            crop_n_layers: 0,
            crop_nms_thresh: 0.7,
            crop_overlap_ratio: 512.0 / 1500.0,
            crop_n_points_downscale_factor: 1,
            min_mask_region_area: 0,
            upsample_chunk: 8,
        }
    }
}

/// One generated mask with SAM's record fields.
#[derive(Debug, Clone, PartialEq)]
pub struct SamMask {
    /// The mask in the original image frame.
    pub mask: Mask,
    /// Pixels in the mask.
    pub area: u64,
    /// Box `[x, y, w, h]` as SAM gives it: `x, y` the first column and row, `w, h` the last
    /// minus the first (so one less than the pixel extent).
    pub bbox: [u32; 4],
    /// The decoder's predicted IoU.
    pub predicted_iou: f32,
    /// The stability score.
    pub stability_score: f32,
    /// The point prompt `(x, y)` that produced the mask, in image pixels.
    pub point_coords: [f64; 2],
    /// The crop the mask was generated in, `[x, y, w, h]`.
    pub crop_box: [u32; 4],
}

/// The generated masks as a [`mesa_core::Masks`] over the image frame, with the predicted
/// IoU as score and `sam:<index>` as source id.
pub fn to_masks(masks: &[SamMask], frame: Size) -> Masks {
    let mut out = Masks::new(frame);
    for (i, m) in masks.iter().enumerate() {
        out.push(
            m.mask.clone(),
            Some(m.predicted_iou),
            Some(format!("sam:{i}")),
        );
    }
    out
}

/// SAM's point grid: `n × n` points evenly spaced in [0, 1]², x fastest (`build_point_grid`).
pub fn build_point_grid(n: usize) -> Vec<[f64; 2]> {
    let offset = 1.0 / (2.0 * n as f64);
    let side = linspace(offset, 1.0 - offset, n);
    let mut pts = Vec::with_capacity(n * n);
    for &y in &side {
        for &x in &side {
            pts.push([x, y]);
        }
    }
    pts
}

/// `np.linspace(start, stop, n)`.
fn linspace(start: f64, stop: f64, n: usize) -> Vec<f64> {
    if n == 1 {
        return vec![start];
    }
    let step = (stop - start) / (n - 1) as f64;
    let mut v: Vec<f64> = (0..n).map(|i| i as f64 * step + start).collect();
    if let Some(last) = v.last_mut() {
        *last = stop;
    }
    v
}

/// `generate_crop_boxes`: crop boxes `[x0, y0, x1, y1]` and their layer indices for an image
/// of `(height, width)`.
pub fn generate_crop_boxes(
    height: u32,
    width: u32,
    n_layers: usize,
    overlap_ratio: f64,
) -> Vec<([u32; 4], usize)> {
    let mut out = vec![([0, 0, width, height], 0)];
    let short = height.min(width) as f64;
    let crop_len = |orig: u32, n: u32, overlap: i64| -> i64 {
        ((overlap as f64 * (n as f64 - 1.0) + orig as f64) / n as f64).ceil() as i64
    };
    for i in 0..n_layers {
        let n = 1u32 << (i + 1);
        let overlap = (overlap_ratio * short * (2.0 / n as f64)) as i64;
        let cw = crop_len(width, n, overlap);
        let ch = crop_len(height, n, overlap);
        let x0s: Vec<i64> = (0..n as i64).map(|k| (cw - overlap) * k).collect();
        let y0s: Vec<i64> = (0..n as i64).map(|k| (ch - overlap) * k).collect();
        for &x0 in &x0s {
            for &y0 in &y0s {
                let b = [
                    x0.max(0) as u32,
                    y0.max(0) as u32,
                    (x0 + cw).min(width as i64).max(0) as u32,
                    (y0 + ch).min(height as i64).max(0) as u32,
                ];
                out.push((b, i + 1));
            }
        }
    }
    out
}

/// Greedy NMS as torchvision's `nms` (stable descending sort by score, f32 IoU, drop when
/// IoU > `thresh`); boxes XYXY. Returns kept indices, best score first.
pub fn nms(boxes: &[[f32; 4]], scores: &[f32], thresh: f32) -> Vec<usize> {
    let mut order: Vec<usize> = (0..boxes.len()).collect();
    order.sort_by(|&a, &b| {
        scores[b]
            .partial_cmp(&scores[a])
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    let area: Vec<f32> = boxes
        .iter()
        .map(|b| (b[2] - b[0]) * (b[3] - b[1]))
        .collect();
    let mut suppressed = vec![false; boxes.len()];
    let mut keep = Vec::new();
    for (oi, &i) in order.iter().enumerate() {
        if suppressed[i] {
            continue;
        }
        keep.push(i);
        let bi = boxes[i];
        for &j in &order[oi + 1..] {
            if suppressed[j] {
                continue;
            }
            let bj = boxes[j];
            let w = (bi[2].min(bj[2]) - bi[0].max(bj[0])).max(0.0);
            let h = (bi[3].min(bj[3]) - bi[1].max(bj[1])).max(0.0);
            let inter = w * h;
            let iou = inter / (area[i] + area[j] - inter);
            if iou > thresh {
                suppressed[j] = true;
            }
        }
    }
    keep
}

/// A mask kept so far, in the frame of its crop.
struct Candidate {
    /// Bool mask `(h, w)` of the crop, on the model's device.
    bits: Tensor,
    /// XYXY box (inclusive) in the crop frame.
    bbox: [u32; 4],
    iou: f32,
    stability: f32,
    point: [f64; 2],
}

/// SAM's automatic mask generator over a [`MobileSam`].
#[derive(Debug)]
pub struct AutomaticMaskGenerator<'a> {
    model: &'a MobileSam,
    options: AmgOptions,
}

impl<'a> AutomaticMaskGenerator<'a> {
    /// A generator with `options` (see [`AmgOptions::default`] for SAM's defaults).
    pub fn new(model: &'a MobileSam, options: AmgOptions) -> Self {
        Self { model, options }
    }

    /// The options.
    pub fn options(&self) -> &AmgOptions {
        &self.options
    }

    /// Generates the masks of an RGB image, best predicted IoU first (the reference's order).
    pub fn generate(&self, image: &RgbImage) -> Result<Vec<SamMask>, SamError> {
        let o = &self.options;
        if o.points_per_side == 0 || o.points_per_batch == 0 {
            return Err(SamError::Input(
                "points_per_side and points_per_batch must be positive".into(),
            ));
        }
        let (w, h) = (image.width(), image.height());
        if w == 0 || h == 0 {
            return Err(SamError::Input(format!("image of {w}x{h} pixels is empty")));
        }
        let _span = tracing::info_span!("sam.amg", width = w, height = h).entered();
        let _guard = tch::no_grad_guard();
        let frame = Size::new(w, h);
        let crops = generate_crop_boxes(h, w, o.crop_n_layers, o.crop_overlap_ratio);
        let mut all: Vec<SamMask> = Vec::new();
        let mut crop_areas: Vec<f32> = Vec::new();
        for &(crop, layer) in &crops {
            let n_side = (o.points_per_side as f64
                / (o.crop_n_points_downscale_factor.max(1) as f64).powi(layer as i32))
                as usize;
            let grid = build_point_grid(n_side.max(1));
            let masks = self.process_crop(image, crop, &grid, frame)?;
            let area = ((crop[2] - crop[0]) * (crop[3] - crop[1])) as f32;
            crop_areas.extend(std::iter::repeat_n(area, masks.len()));
            all.extend(masks);
        }
        if crops.len() > 1 {
            let _s = tracing::debug_span!("sam.amg.crop_nms", n = all.len()).entered();
            let boxes: Vec<[f32; 4]> = all.iter().map(|m| xyxy_f32(m.bbox)).collect();
            let scores: Vec<f32> = crop_areas.iter().map(|a| 1.0 / a).collect();
            let keep = nms(&boxes, &scores, o.crop_nms_thresh);
            all = take(all, &keep);
        }
        if o.min_mask_region_area > 0 {
            all = postprocess_small_regions(
                all,
                o.min_mask_region_area,
                o.box_nms_thresh.max(o.crop_nms_thresh),
            );
        }
        Ok(all)
    }

    fn process_crop(
        &self,
        image: &RgbImage,
        crop: [u32; 4],
        grid: &[[f64; 2]],
        frame: Size,
    ) -> Result<Vec<SamMask>, SamError> {
        let o = &self.options;
        let [x0, y0, x1, y1] = crop;
        let (cw, ch) = ((x1 - x0) as usize, (y1 - y0) as usize);
        let _span = tracing::debug_span!("sam.amg.crop", x0, y0, cw, ch).entered();
        let emb = if (cw, ch) == (image.width() as usize, image.height() as usize) {
            self.model.encode(image)?
        } else {
            let src = image.as_raw();
            let stride = image.width() as usize * 3;
            let mut raw = Vec::with_capacity(cw * ch * 3);
            for y in y0 as usize..y1 as usize {
                raw.extend_from_slice(
                    &src[y * stride + x0 as usize * 3..y * stride + x1 as usize * 3],
                );
            }
            self.model.encode_raw(&raw, cw, ch)?
        };
        let points: Vec<[f64; 2]> = grid
            .iter()
            .map(|p| [p[0] * cw as f64, p[1] * ch as f64])
            .collect();
        let side = self.model.decoder_side(&emb)?;
        let mut cands = Vec::new();
        for batch in points.chunks(o.points_per_batch) {
            self.process_batch(&emb, &side, batch, crop, frame, &mut cands)?;
        }
        let _s = tracing::debug_span!("sam.amg.nms", n = cands.len()).entered();
        let boxes: Vec<[f32; 4]> = cands.iter().map(|c| c.bbox.map(|v| v as f32)).collect();
        let scores: Vec<f32> = cands.iter().map(|c| c.iou).collect();
        let keep = nms(&boxes, &scores, o.box_nms_thresh);
        let mut cands: Vec<Option<Candidate>> = cands.into_iter().map(Some).collect();
        let crop_px = PixelBox { x0, y0, x1, y1 };
        let mut out = Vec::with_capacity(keep.len());
        for i in keep {
            let Some(c) = cands[i].take() else { continue };
            let bits: Vec<bool> = Vec::<u8>::try_from(
                c.bits
                    .f_to_device(Device::Cpu)?
                    .f_to_kind(Kind::Uint8)?
                    .f_reshape([-1])?,
            )?
            .into_iter()
            .map(|v| v != 0)
            .collect();
            let mask = Mask::from_box_bits(frame, crop_px, bits)
                .map_err(|e| SamError::Input(format!("mask buffer: {e}")))?;
            let b = c.bbox;
            out.push(SamMask {
                area: mask.pixel_count(),
                mask,
                bbox: [b[0] + x0, b[1] + y0, b[2] - b[0], b[3] - b[1]],
                predicted_iou: c.iou,
                stability_score: c.stability,
                point_coords: [c.point[0] + x0 as f64, c.point[1] + y0 as f64],
                crop_box: [x0, y0, x1 - x0, y1 - y0],
            });
        }
        Ok(out)
    }

    fn process_batch(
        &self,
        emb: &ImageEmbedding,
        side: &ImageSide,
        points: &[[f64; 2]],
        crop: [u32; 4],
        frame: Size,
        out: &mut Vec<Candidate>,
    ) -> Result<(), SamError> {
        let o = &self.options;
        let _span = tracing::debug_span!("sam.amg.batch", n = points.len()).entered();
        let transformed: Vec<[f64; 2]> = points
            .iter()
            .map(|p| {
                let (x, y) = emb.frame.apply_coords(p[0], p[1]);
                [x, y]
            })
            .collect();
        let (c, l) = self.model.point_batch(&transformed)?;
        let thresh = if o.pred_iou_thresh > 0.0 {
            o.pred_iou_thresh
        } else {
            f32::NEG_INFINITY
        };
        let (low, iou, kept_prompts) = {
            let _s = tracing::debug_span!("sam.amg.decode").entered();
            self.model.decode_filtered_with(
                emb,
                Some(side),
                Some((&c, &l)),
                None,
                MaskOutput::Multi,
                Some(thresh),
            )?
        };
        let per = iou.size()[1] as usize;
        let low = low.f_flatten(0, 1)?;
        let iou: Vec<f32> = Vec::<f32>::try_from(iou.f_flatten(0, 1)?.f_to_device(Device::Cpu)?)?;
        // (row of `low`, index into the flattened point × mask list) of masks above the
        // threshold.
        let mut keep: Vec<(usize, usize)> = Vec::new();
        for (r, &p) in kept_prompts.iter().enumerate() {
            for m in 0..per {
                let i = p as usize * per + m;
                if iou[i] > thresh {
                    keep.push((r * per + m, i));
                }
            }
        }
        if keep.is_empty() {
            return Ok(());
        }
        let _s = tracing::debug_span!("sam.amg.postprocess", n = keep.len()).entered();
        let dev = low.device();
        let off = o.stability_score_offset;
        let taps = crate::preprocess::PostprocessTaps::new(&emb.frame, low.size()[2], dev)?;
        for chunk in keep.chunks(o.upsample_chunk.max(1)) {
            let idx: Vec<i64> = chunk.iter().map(|&(r, _)| r as i64).collect();
            let idx_t = Tensor::f_from_slice(&idx)?.f_to_device(dev)?;
            let sel = low.f_index_select(0, &idx_t)?;
            let logits = taps.apply(&sel)?;
            let inter = logits.f_gt(MASK_THRESHOLD + off)?.f_sum_dim_intlist(
                [1i64, 2].as_slice(),
                false,
                Kind::Int64,
            )?;
            let union = logits.f_gt(MASK_THRESHOLD - off)?.f_sum_dim_intlist(
                [1i64, 2].as_slice(),
                false,
                Kind::Int64,
            )?;
            let inter = Vec::<i64>::try_from(inter.f_to_device(Device::Cpu)?)?;
            let union = Vec::<i64>::try_from(union.f_to_device(Device::Cpu)?)?;
            let bin = logits.f_gt(MASK_THRESHOLD)?;
            let rows = Vec::<u8>::try_from(
                bin.f_any_dims([2i64].as_slice(), false)?
                    .f_to_device(Device::Cpu)?
                    .f_to_kind(Kind::Uint8)?
                    .f_reshape([-1])?,
            )?;
            let cols = Vec::<u8>::try_from(
                bin.f_any_dims([1i64].as_slice(), false)?
                    .f_to_device(Device::Cpu)?
                    .f_to_kind(Kind::Uint8)?
                    .f_reshape([-1])?,
            )?;
            let bs = bin.size();
            let (h, w) = (bs[1] as usize, bs[2] as usize);
            for (k, &(_, i)) in chunk.iter().enumerate() {
                let stab = inter[k] as f32 / union[k] as f32;
                // NaN (an empty mask at both thresholds) fails, as in the reference.
                let stable = stab
                    .partial_cmp(&o.stability_score_thresh)
                    .is_some_and(|c| c.is_ge());
                if o.stability_score_thresh > 0.0 && !stable {
                    continue;
                }
                let bbox = box_from_profiles(&rows[k * h..(k + 1) * h], &cols[k * w..(k + 1) * w]);
                if near_crop_edge(bbox, crop, frame) {
                    continue;
                }
                out.push(Candidate {
                    bits: bin.f_get(k as i64)?,
                    bbox,
                    iou: iou[i],
                    stability: stab,
                    point: points[i / per],
                });
            }
        }
        Ok(())
    }
}

/// `batched_mask_to_box` from the row and column occupancy of one mask: XYXY with inclusive
/// ends, `[0, 0, 0, 0]` when empty.
fn box_from_profiles(rows: &[u8], cols: &[u8]) -> [u32; 4] {
    let top = rows.iter().position(|&v| v != 0);
    let left = cols.iter().position(|&v| v != 0);
    match (top, left) {
        (Some(t), Some(l)) => {
            let b = rows.iter().rposition(|&v| v != 0).unwrap_or(t);
            let r = cols.iter().rposition(|&v| v != 0).unwrap_or(l);
            [l as u32, t as u32, r as u32, b as u32]
        }
        _ => [0, 0, 0, 0],
    }
}

/// `is_box_near_crop_edge` (atol 20) for a box in crop coordinates.
fn near_crop_edge(b: [u32; 4], crop: [u32; 4], frame: Size) -> bool {
    let full = [0, 0, frame.width, frame.height];
    if crop == full {
        return false;
    }
    let ub = [
        b[0] + crop[0],
        b[1] + crop[1],
        b[2] + crop[0],
        b[3] + crop[1],
    ];
    (0..4).any(|i| {
        let near_crop = (ub[i] as f32 - crop[i] as f32).abs() <= 20.0;
        let near_img = (ub[i] as f32 - full[i] as f32).abs() <= 20.0;
        near_crop && !near_img
    })
}

fn xyxy_f32(xywh: [u32; 4]) -> [f32; 4] {
    [
        xywh[0] as f32,
        xywh[1] as f32,
        (xywh[0] + xywh[2]) as f32,
        (xywh[1] + xywh[3]) as f32,
    ]
}

fn take(v: Vec<SamMask>, keep: &[usize]) -> Vec<SamMask> {
    let mut slots: Vec<Option<SamMask>> = v.into_iter().map(Some).collect();
    keep.iter().filter_map(|&i| slots[i].take()).collect()
}

/// `remove_small_regions`: in `holes` mode fills background components (8-connected) smaller
/// than `area`; else drops foreground components smaller than `area` (keeping the largest when
/// all are small). Returns whether anything changed.
pub fn remove_small_regions(mask: &mut [bool], width: usize, area: u64, holes: bool) -> bool {
    let h = mask.len().checked_div(width).unwrap_or(0);
    let mut label = vec![0u32; mask.len()];
    let mut sizes: Vec<u64> = vec![0];
    let mut stack = Vec::new();
    for start in 0..mask.len() {
        if mask[start] == holes || label[start] != 0 {
            continue;
        }
        let id = sizes.len() as u32;
        sizes.push(0);
        label[start] = id;
        stack.push(start);
        while let Some(p) = stack.pop() {
            sizes[id as usize] += 1;
            let (px, py) = ((p % width) as i64, (p / width) as i64);
            for dy in -1..=1i64 {
                for dx in -1..=1i64 {
                    let (nx, ny) = (px + dx, py + dy);
                    if nx < 0 || ny < 0 || nx >= width as i64 || ny >= h as i64 {
                        continue;
                    }
                    let q = ny as usize * width + nx as usize;
                    if mask[q] != holes && label[q] == 0 {
                        label[q] = id;
                        stack.push(q);
                    }
                }
            }
        }
    }
    let small: Vec<bool> = sizes.iter().map(|&s| s < area).collect();
    if !small.iter().skip(1).any(|&s| s) {
        return false;
    }
    if holes {
        for (m, &l) in mask.iter_mut().zip(&label) {
            if l != 0 && small[l as usize] {
                *m = true;
            }
        }
    } else {
        let mut fill: Vec<bool> = small.iter().map(|&s| !s).collect();
        fill[0] = false;
        if !fill.iter().any(|&f| f) {
            let largest = (1..sizes.len()).max_by_key(|&i| sizes[i]).unwrap_or(0);
            if largest > 0 {
                fill[largest] = true;
            }
        }
        for (m, &l) in mask.iter_mut().zip(&label) {
            *m = l != 0 && fill[l as usize];
        }
    }
    true
}

/// `postprocess_small_regions`: holes then islands below `min_area` removed from every mask,
/// NMS again with unchanged masks preferred.
fn postprocess_small_regions(masks: Vec<SamMask>, min_area: u64, thresh: f32) -> Vec<SamMask> {
    if masks.is_empty() {
        return masks;
    }
    let _s = tracing::debug_span!("sam.amg.small_regions", n = masks.len()).entered();
    let mut new = Vec::with_capacity(masks.len());
    let mut scores = Vec::with_capacity(masks.len());
    let mut boxes = Vec::with_capacity(masks.len());
    for m in &masks {
        let frame = m.mask.frame();
        let mut full = m.mask.to_full();
        let w = frame.width as usize;
        let c1 = remove_small_regions(&mut full, w, min_area, true);
        let c2 = remove_small_regions(&mut full, w, min_area, false);
        let mask = Mask::from_full(frame, &full).unwrap_or_else(|_| Mask::empty(frame));
        let bb = mask.bbox();
        let bbox = if mask.is_empty() {
            [0, 0, 0, 0]
        } else {
            [bb.x0, bb.y0, bb.x1 - 1, bb.y1 - 1]
        };
        boxes.push(bbox.map(|v| v as f32));
        scores.push(if c1 || c2 { 0.0 } else { 1.0 });
        new.push((mask, bbox));
    }
    let keep = nms(&boxes, &scores, thresh);
    let mut slots: Vec<Option<SamMask>> = masks.into_iter().map(Some).collect();
    let mut out = Vec::with_capacity(keep.len());
    for i in keep {
        let Some(mut m) = slots[i].take() else {
            continue;
        };
        if scores[i] == 0.0 {
            let (mask, b) = new[i].clone();
            m.area = mask.pixel_count();
            m.mask = mask;
            m.bbox = [b[0], b[1], b[2] - b[0], b[3] - b[1]];
        }
        out.push(m);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_matches_numpy() {
        let g = build_point_grid(2);
        assert_eq!(
            g,
            vec![[0.25, 0.25], [0.75, 0.25], [0.25, 0.75], [0.75, 0.75]]
        );
        assert_eq!(build_point_grid(32).len(), 1024);
        assert_eq!(build_point_grid(1), vec![[0.5, 0.5]]);
    }

    #[test]
    fn crop_boxes_match_the_reference() {
        // generate_crop_boxes((480, 640), 1, 512/1500) in Python.
        let b = generate_crop_boxes(480, 640, 1, 512.0 / 1500.0);
        assert_eq!(b.len(), 5);
        assert_eq!(b[0].0, [0, 0, 640, 480]);
        // overlap = int(512/1500 * 480 * 1) = 163; crop_w = ceil((163 + 640) / 2) = 402,
        // crop_h = ceil((163 + 480) / 2) = 322; x0 in {0, 239}, y0 in {0, 159}.
        assert_eq!(b[1].0, [0, 0, 402, 322]);
        assert_eq!(b[2].0, [0, 159, 402, 480]);
        assert_eq!(b[3].0, [239, 0, 640, 322]);
        assert_eq!(b[4].0, [239, 159, 640, 480]);
    }

    #[test]
    fn nms_drops_overlaps() {
        let boxes = [
            [0.0, 0.0, 10.0, 10.0],
            [1.0, 1.0, 10.0, 10.0],
            [20.0, 20.0, 30.0, 30.0],
        ];
        assert_eq!(nms(&boxes, &[0.9, 0.95, 0.5], 0.7), vec![1, 2]);
    }

    #[test]
    fn small_regions() {
        // 6×4: a 3×3 block with a 1-pixel hole, and a lone pixel.
        let mut m = vec![false; 24];
        for y in 0..3 {
            for x in 0..3 {
                m[y * 6 + x] = true;
            }
        }
        m[6 + 1] = false;
        m[3 * 6 + 5] = true;
        assert!(remove_small_regions(&mut m, 6, 2, true));
        assert!(m[7]);
        assert!(remove_small_regions(&mut m, 6, 2, false));
        assert!(!m[3 * 6 + 5]);
        assert_eq!(m.iter().filter(|&&b| b).count(), 9);
    }
}
