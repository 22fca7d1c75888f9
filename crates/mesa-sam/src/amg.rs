//! SAM's automatic mask generator ("segment everything", `automatic_mask_generator.py` and
//! `utils/amg.py`): a grid of single-point prompts, three masks per point, filtered by
//! predicted IoU and stability score, deduplicated by box NMS, optionally over crop layers and
//! with small regions and holes removed.
//!
//! Work is arranged so that only masks that can survive are upsampled: the predicted-IoU
//! filter runs on the decoder's outputs before any mask is postprocessed (it does not depend on
//! the masks), and only the masks that pass it are upsampled to the image frame, where the
//! stability score, the boxes and the NMS are computed exactly as in the reference.
//!
//! Two prompt strategies ([`SamMode`]): `exact` prompts every point of the grid (the
//! reference's masks); `fast` prompts a coarse sub-grid of the same lattice first, then, in
//! rounds of halving stride, only the lattice points that no mask kept so far covers, under a
//! prompt budget. Every fast prompt is a point of the exact grid and goes through the same
//! filters and NMS, so a fast mask is an exact-mode candidate mask, bit for bit.

use std::fmt;
use std::str::FromStr;
use std::time::{Duration, Instant};

use mesa_core::{Mask, Masks, PixelBox, RgbImage, Size};
use tch::{Device, Tensor};

use crate::decoder::{ImageSide, MaskOutput};
use crate::sam::{ImageEmbedding, MobileSam, MASK_THRESHOLD};
use crate::SamError;

/// How the automatic generator chooses its point prompts (`exact` or `fast`; serde and
/// [`FromStr`] take the lowercase names).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum SamMode {
    /// Every point of the `points_per_side²` grid prompts the decoder, as SAM's
    /// `SamAutomaticMaskGenerator` (the reference's masks; ~1024 decoder prompts).
    Exact,
    /// A coarse sub-grid of the same lattice first, then only the lattice points no kept mask
    /// covers yet, in rounds of halving stride, at most
    /// [`AmgOptions::fast_max_prompts`] prompts per crop.
    #[default]
    Fast,
}

impl SamMode {
    /// The lowercase name (`"exact"`, `"fast"`).
    pub fn as_str(self) -> &'static str {
        match self {
            SamMode::Exact => "exact",
            SamMode::Fast => "fast",
        }
    }
}

impl fmt::Display for SamMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A SAM mode name that is neither `exact` nor `fast`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown SAM mode {0:?} (expected \"exact\" or \"fast\")")]
pub struct UnknownSamMode(pub String);

impl FromStr for SamMode {
    type Err = UnknownSamMode;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "exact" => Ok(SamMode::Exact),
            "fast" => Ok(SamMode::Fast),
            _ => Err(UnknownSamMode(s.to_string())),
        }
    }
}

/// Options of the automatic mask generator. [`Default`] is the fast mode over SAM's 32×32
/// lattice with SAM's filters; [`AmgOptions::exact`] is SAM's `SamAutomaticMaskGenerator`
/// defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct AmgOptions {
    /// How prompts are chosen ([`SamMode::Fast`]).
    pub mode: SamMode,
    /// Points per side of the prompt grid (32: 1024 points); in the fast mode the lattice the
    /// prompts are taken from.
    pub points_per_side: usize,
    /// Fast mode: points per side of the first, coarse sub-grid of the lattice (4); rounded to
    /// a stride of the lattice (`points_per_side / fast_coarse_points_per_side`).
    pub fast_coarse_points_per_side: usize,
    /// Fast mode: most decoder prompts per crop (96), coarse grid included.
    pub fast_max_prompts: usize,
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
            mode: SamMode::Fast,
            points_per_side: 32,
            fast_coarse_points_per_side: 4,
            fast_max_prompts: 96,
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

impl AmgOptions {
    /// SAM's `SamAutomaticMaskGenerator` defaults: the exact mode on the 32×32 grid.
    pub fn exact() -> Self {
        Self {
            mode: SamMode::Exact,
            ..Self::default()
        }
    }

    /// The defaults with prompts chosen by `mode`.
    pub fn for_mode(mode: SamMode) -> Self {
        Self {
            mode,
            ..Self::default()
        }
    }
}

/// Where the time of one [`AutomaticMaskGenerator::generate_with_stats`] call went, and how
/// many prompts it ran.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AmgStats {
    /// Decoder prompts run (all crops).
    pub prompts: usize,
    /// Decoder batches run.
    pub batches: usize,
    /// Masks that passed the predicted-IoU and stability filters (before NMS).
    pub candidates: usize,
    /// Masks returned.
    pub masks: usize,
    /// Image encoder (preprocessing included).
    pub encode: Duration,
    /// Decoder: transformer, IoU head, upscaling of the prompts passing the IoU filter.
    pub decode: Duration,
    /// Upsampling to the image frame, stability scores, boxes, coverage of the fast mode.
    pub postprocess: Duration,
    /// NMS within and between crops, masks to image-frame records, small-region removal.
    pub nms: Duration,
    /// The whole call.
    pub total: Duration,
}

/// Progress of a running generation, given to the callback of
/// [`AutomaticMaskGenerator::with_progress`] after every decoder batch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AmgProgress {
    /// The crop being processed (0: the whole image).
    pub crop: usize,
    /// Crops in all.
    pub crops: usize,
    /// Prompts run so far in this crop.
    pub prompts_done: usize,
    /// Most prompts this crop will run (the grid in the exact mode, the budget in the fast
    /// mode, which may stop earlier).
    pub prompts_max: usize,
}

/// A progress callback ([`AutomaticMaskGenerator::with_progress`]).
pub type ProgressFn<'a> = dyn Fn(AmgProgress) + Send + Sync + 'a;

/// Fast mode: a prompt's smallest kept mask marks lattice points covered everywhere when it
/// is smaller than this share of the crop, else only in the prompt's own cell (measured on
/// four images against 0 % and 20 %: docs/sam.md).
const FAST_GLOBAL_COVER_MAX_AREA: f64 = 0.05;
/// Fast mode: a smallest kept mask covering at least this share of the crop (the whole
/// scene) marks nothing covered.
const FAST_COVER_MAX_AREA: f64 = 0.5;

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
    /// The mask in the image frame.
    mask: Mask,
    /// XYXY box (inclusive) in the crop frame.
    bbox: [u32; 4],
    iou: f32,
    stability: f32,
    point: [f64; 2],
}

/// SAM's automatic mask generator over a [`MobileSam`].
pub struct AutomaticMaskGenerator<'a> {
    model: &'a MobileSam,
    options: AmgOptions,
    progress: Option<&'a ProgressFn<'a>>,
}

impl fmt::Debug for AutomaticMaskGenerator<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("AutomaticMaskGenerator")
            .field("model", &self.model)
            .field("options", &self.options)
            .field("progress", &self.progress.is_some())
            .finish()
    }
}

/// The lattice a crop's prompts come from and the state of the fast mode's coverage.
struct Lattice {
    /// Points per side.
    n: usize,
    /// Points `(x, y)` in crop pixels, x fastest.
    points: Vec<[f64; 2]>,
    /// The image-frame pixel of every point, to read a mask at the points.
    pixels: Vec<(u32, u32)>,
    /// Points prompted so far.
    tried: Vec<bool>,
    /// Points inside a mask that passed the filters.
    covered: Vec<bool>,
}

impl<'a> AutomaticMaskGenerator<'a> {
    /// A generator with `options` (see [`AmgOptions::default`], [`AmgOptions::exact`]).
    pub fn new(model: &'a MobileSam, options: AmgOptions) -> Self {
        Self {
            model,
            options,
            progress: None,
        }
    }

    /// Calls `progress` after every decoder batch (a tracing event `sam.amg.progress` at
    /// debug level is emitted either way).
    pub fn with_progress(mut self, progress: &'a ProgressFn<'a>) -> Self {
        self.progress = Some(progress);
        self
    }

    /// The options.
    pub fn options(&self) -> &AmgOptions {
        &self.options
    }

    /// Generates the masks of an RGB image, best predicted IoU first (the reference's order).
    pub fn generate(&self, image: &RgbImage) -> Result<Vec<SamMask>, SamError> {
        Ok(self.generate_with_stats(image)?.0)
    }

    /// [`AutomaticMaskGenerator::generate`] with the time per stage and the prompt count
    /// (also logged as one `info` event).
    pub fn generate_with_stats(
        &self,
        image: &RgbImage,
    ) -> Result<(Vec<SamMask>, AmgStats), SamError> {
        let start = Instant::now();
        let mut stats = AmgStats::default();
        let o = &self.options;
        if o.points_per_side == 0 || o.points_per_batch == 0 {
            return Err(SamError::Input(
                "points_per_side and points_per_batch must be positive".into(),
            ));
        }
        if o.mode == SamMode::Fast && o.fast_max_prompts == 0 {
            return Err(SamError::Input("fast_max_prompts must be positive".into()));
        }
        let (w, h) = (image.width(), image.height());
        if w == 0 || h == 0 {
            return Err(SamError::Input(format!("image of {w}x{h} pixels is empty")));
        }
        let _span = tracing::info_span!("sam.amg", width = w, height = h, mode = %o.mode).entered();
        let _guard = tch::no_grad_guard();
        let frame = Size::new(w, h);
        let crops = generate_crop_boxes(h, w, o.crop_n_layers, o.crop_overlap_ratio);
        let mut all: Vec<SamMask> = Vec::new();
        let mut crop_areas: Vec<f32> = Vec::new();
        for (k, &(crop, layer)) in crops.iter().enumerate() {
            let n_side = (o.points_per_side as f64
                / (o.crop_n_points_downscale_factor.max(1) as f64).powi(layer as i32))
                as usize;
            let masks = self.process_crop(
                image,
                crop,
                n_side.max(1),
                frame,
                (k, crops.len()),
                &mut stats,
            )?;
            let area = ((crop[2] - crop[0]) * (crop[3] - crop[1])) as f32;
            crop_areas.extend(std::iter::repeat_n(area, masks.len()));
            all.extend(masks);
        }
        let t = Instant::now();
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
        stats.nms += t.elapsed();
        stats.masks = all.len();
        stats.total = start.elapsed();
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        tracing::info!(
            mode = %o.mode,
            prompts = stats.prompts,
            batches = stats.batches,
            candidates = stats.candidates,
            masks = stats.masks,
            "sam: {:.0} ms (encoder {:.0}, decoder {:.0}, postprocess {:.0}, nms {:.0})",
            ms(stats.total),
            ms(stats.encode),
            ms(stats.decode),
            ms(stats.postprocess),
            ms(stats.nms)
        );
        Ok((all, stats))
    }

    fn process_crop(
        &self,
        image: &RgbImage,
        crop: [u32; 4],
        n_side: usize,
        frame: Size,
        (crop_index, crops): (usize, usize),
        stats: &mut AmgStats,
    ) -> Result<Vec<SamMask>, SamError> {
        let o = &self.options;
        let [x0, y0, x1, y1] = crop;
        let (cw, ch) = ((x1 - x0) as usize, (y1 - y0) as usize);
        let _span = tracing::debug_span!("sam.amg.crop", x0, y0, cw, ch).entered();
        let t = Instant::now();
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
        stats.encode += t.elapsed();
        let points: Vec<[f64; 2]> = build_point_grid(n_side)
            .iter()
            .map(|p| [p[0] * cw as f64, p[1] * ch as f64])
            .collect();
        let side = self.model.decoder_side(&emb)?;
        let mut cands = Vec::new();
        let max = match o.mode {
            SamMode::Exact => points.len(),
            SamMode::Fast => o.fast_max_prompts.min(points.len()),
        };
        let mut done = 0usize;
        let mut run = |batch: &[[f64; 2]],
                       cands: &mut Vec<Candidate>,
                       stats: &mut AmgStats|
         -> Result<(), SamError> {
            self.process_batch(&emb, &side, batch, crop, frame, cands, stats)?;
            done += batch.len();
            stats.prompts += batch.len();
            stats.batches += 1;
            let p = AmgProgress {
                crop: crop_index,
                crops,
                prompts_done: done,
                prompts_max: max,
            };
            tracing::debug!(
                crop = crop_index,
                prompts_done = done,
                prompts_max = max,
                "sam.amg.progress"
            );
            if let Some(f) = self.progress {
                f(p);
            }
            Ok(())
        };
        match o.mode {
            SamMode::Exact => {
                for batch in points.chunks(o.points_per_batch) {
                    run(batch, &mut cands, stats)?;
                }
            }
            SamMode::Fast => {
                let mut lattice = Lattice::new(n_side, points, crop);
                let mut budget = max;
                let mut stride = (n_side / o.fast_coarse_points_per_side.max(1)).max(1);
                loop {
                    let picks = lattice.uncovered(stride, budget);
                    for batch in picks.chunks(o.points_per_batch) {
                        let pts: Vec<[f64; 2]> = batch.iter().map(|&i| lattice.points[i]).collect();
                        let before = cands.len();
                        run(&pts, &mut cands, stats)?;
                        let t = Instant::now();
                        for &i in batch {
                            lattice.tried[i] = true;
                        }
                        // Each prompt's smallest kept mask marks the points it contains as
                        // covered: everywhere when it is small, in the prompt's own cell when
                        // larger, nowhere when it is most of the crop (a large mask, or the
                        // prompt's larger masks, can hold objects a point inside splits off).
                        let new = &cands[before..];
                        let small = FAST_GLOBAL_COVER_MAX_AREA * (cw * ch) as f64;
                        let huge = FAST_COVER_MAX_AREA * (cw * ch) as f64;
                        for &i in batch {
                            let p = lattice.points[i];
                            let finest = new
                                .iter()
                                .filter(|c| c.point == p)
                                .min_by_key(|c| c.mask.pixel_count());
                            if let Some(c) = finest {
                                let area = c.mask.pixel_count() as f64;
                                if area < small {
                                    lattice.cover(&c.mask);
                                } else if area < huge {
                                    lattice.cover_near(&c.mask, i, stride / 2);
                                }
                            }
                        }
                        stats.postprocess += t.elapsed();
                    }
                    budget -= picks.len();
                    if budget == 0 || stride == 1 {
                        break;
                    }
                    stride /= 2;
                }
            }
        }
        stats.candidates += cands.len();
        let t = Instant::now();
        let _s = tracing::debug_span!("sam.amg.nms", n = cands.len()).entered();
        let boxes: Vec<[f32; 4]> = cands.iter().map(|c| c.bbox.map(|v| v as f32)).collect();
        let scores: Vec<f32> = cands.iter().map(|c| c.iou).collect();
        let keep = nms(&boxes, &scores, o.box_nms_thresh);
        let mut cands: Vec<Option<Candidate>> = cands.into_iter().map(Some).collect();
        let mut out = Vec::with_capacity(keep.len());
        for i in keep {
            let Some(c) = cands[i].take() else { continue };
            let mask = c.mask;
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
        stats.nms += t.elapsed();
        Ok(out)
    }

    #[allow(clippy::too_many_arguments)]
    fn process_batch(
        &self,
        emb: &ImageEmbedding,
        side: &ImageSide,
        points: &[[f64; 2]],
        crop: [u32; 4],
        frame: Size,
        out: &mut Vec<Candidate>,
        stats: &mut AmgStats,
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
        let t = Instant::now();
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
        stats.decode += t.elapsed();
        let t = Instant::now();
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
        if !keep.is_empty() {
            let _s = tracing::debug_span!("sam.amg.postprocess", n = keep.len()).entered();
            self.postprocess_kept(emb, &low, &iou, &keep, per, points, crop, frame, out)?;
        }
        stats.postprocess += t.elapsed();
        Ok(())
    }

    /// Upsamples the masks `keep` (rows of `low`, indices into the flattened prompt × mask
    /// IoUs) to the crop frame and keeps those passing the stability and crop-edge filters.
    #[allow(clippy::too_many_arguments)]
    fn postprocess_kept(
        &self,
        emb: &ImageEmbedding,
        low: &Tensor,
        iou: &[f32],
        keep: &[(usize, usize)],
        per: usize,
        points: &[[f64; 2]],
        crop: [u32; 4],
        frame: Size,
        out: &mut Vec<Candidate>,
    ) -> Result<(), SamError> {
        let o = &self.options;
        let dev = low.device();
        let taps = crate::preprocess::PostprocessTaps::new(&emb.frame, low.size()[2], dev)?;
        let [cx0, cy0, _, _] = crop;
        for chunk in keep.chunks(o.upsample_chunk.max(1)) {
            let idx: Vec<i64> = chunk.iter().map(|&(r, _)| r as i64).collect();
            let idx_t = Tensor::f_from_slice(&idx)?.f_to_device(dev)?;
            let sel = low.f_index_select(0, &idx_t)?;
            let masks = taps.threshold(&sel, MASK_THRESHOLD, o.stability_score_offset)?;
            for (m, &(_, i)) in masks.into_iter().zip(chunk) {
                let stab = m.above_hi as f32 / m.above_lo as f32;
                // NaN (an empty mask at both thresholds) fails, as in the reference.
                let stable = stab
                    .partial_cmp(&o.stability_score_thresh)
                    .is_some_and(|c| c.is_ge());
                if o.stability_score_thresh > 0.0 && !stable {
                    continue;
                }
                let bbox = m.bbox.unwrap_or([0, 0, 0, 0]);
                if near_crop_edge(bbox, crop, frame) {
                    continue;
                }
                let mask = match m.bbox {
                    Some([bx0, by0, bx1, by1]) => {
                        let px = PixelBox {
                            x0: bx0 + cx0,
                            y0: by0 + cy0,
                            x1: bx1 + 1 + cx0,
                            y1: by1 + 1 + cy0,
                        };
                        Mask::from_box_bits(frame, px, m.bits)
                            .map_err(|e| SamError::Input(format!("mask buffer: {e}")))?
                    }
                    None => Mask::empty(frame),
                };
                out.push(Candidate {
                    mask,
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

impl Lattice {
    /// The lattice of `n × n` `points` (crop pixels) over `crop` (`[x0, y0, x1, y1]` in the
    /// image frame), nothing tried.
    fn new(n: usize, points: Vec<[f64; 2]>, crop: [u32; 4]) -> Self {
        let [x0, y0, x1, y1] = crop;
        let pixels = points
            .iter()
            .map(|p| {
                let x = (p[0].floor().max(0.0) as u32).min((x1 - x0).saturating_sub(1));
                let y = (p[1].floor().max(0.0) as u32).min((y1 - y0).saturating_sub(1));
                (x + x0, y + y0)
            })
            .collect();
        let len = points.len();
        Self {
            n,
            points,
            pixels,
            tried: vec![false; len],
            covered: vec![false; len],
        }
    }

    /// Marks the points inside `mask` (image frame) at most `radius` rows and columns from
    /// point `center` as covered.
    fn cover_near(&mut self, mask: &Mask, center: usize, radius: usize) {
        let n = self.n;
        let (r, c) = (center / n, center % n);
        for rr in r.saturating_sub(radius)..(r + radius + 1).min(n) {
            for cc in c.saturating_sub(radius)..(c + radius + 1).min(n) {
                let (x, y) = self.pixels[rr * n + cc];
                self.covered[rr * n + cc] |= mask.get(x, y);
            }
        }
    }

    /// Marks the points inside `mask` (image frame) as covered.
    fn cover(&mut self, mask: &Mask) {
        for (c, &(x, y)) in self.covered.iter_mut().zip(&self.pixels) {
            *c |= mask.get(x, y);
        }
    }

    /// Indices of the points of the sub-grid of `stride` (rows and columns `stride / 2`,
    /// `stride / 2 + stride`, …) that are neither tried nor covered, at most `budget`, evenly
    /// thinned when there are more.
    fn uncovered(&self, stride: usize, budget: usize) -> Vec<usize> {
        let n = self.n;
        let start = stride / 2;
        let mut picks: Vec<usize> = (start..n)
            .step_by(stride)
            .flat_map(|r| (start..n).step_by(stride).map(move |c| r * n + c))
            .filter(|&i| !self.tried[i] && !self.covered[i])
            .collect();
        if picks.len() > budget {
            let len = picks.len();
            picks = (0..budget).map(|k| picks[k * len / budget]).collect();
        }
        picks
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
    fn sam_mode_parses_and_prints_lowercase() {
        assert_eq!("exact".parse::<SamMode>(), Ok(SamMode::Exact));
        assert_eq!(" Fast ".parse::<SamMode>(), Ok(SamMode::Fast));
        assert_eq!(
            "grid".parse::<SamMode>(),
            Err(UnknownSamMode("grid".into()))
        );
        assert!(UnknownSamMode("grid".into()).to_string().contains("exact"));
        for m in [SamMode::Exact, SamMode::Fast] {
            assert_eq!(m.to_string().parse::<SamMode>(), Ok(m));
            let json = serde_json::to_string(&m).unwrap();
            assert_eq!(json, format!("\"{m}\""));
            assert_eq!(serde_json::from_str::<SamMode>(&json).unwrap(), m);
        }
        assert_eq!(SamMode::default(), SamMode::Fast);
        assert_eq!(AmgOptions::default().mode, SamMode::Fast);
        assert_eq!(AmgOptions::exact().mode, SamMode::Exact);
        assert_eq!(AmgOptions::for_mode(SamMode::Exact), AmgOptions::exact());
    }

    fn lattice(n: usize, px: usize) -> Lattice {
        let points = build_point_grid(n)
            .iter()
            .map(|p| [p[0] * px as f64, p[1] * px as f64])
            .collect();
        Lattice::new(n, points, [0, 0, px as u32, px as u32])
    }

    #[test]
    fn the_fast_lattice_refines_where_nothing_is_covered() {
        let mut l = lattice(8, 80);
        // Stride 4: rows and columns 2 and 6.
        assert_eq!(l.uncovered(4, 100), vec![18, 22, 50, 54]);
        for i in [18, 22, 50, 54] {
            l.tried[i] = true;
        }
        // A mask over the left half (x < 40) of the 80×80 crop covers lattice columns 0–3.
        let frame = Size::new(80, 80);
        let left = Mask::from_fn(
            frame,
            PixelBox {
                x0: 0,
                y0: 0,
                x1: 80,
                y1: 80,
            },
            |x, _| x < 40,
        );
        l.cover(&left);
        assert!(l.covered[0] && l.covered[3] && !l.covered[4]);
        // Stride 2: rows and columns 1, 3, 5, 7, right half only.
        let picks = l.uncovered(2, 100);
        assert_eq!(picks.len(), 8);
        assert!(picks.iter().all(|&i| i % 8 >= 4 && (i % 8) % 2 == 1));
        // Stride 1: untried, uncovered points of the right half; a budget thins them evenly.
        assert_eq!(l.uncovered(1, 100).len(), 32 - 2);
        let few = l.uncovered(1, 5);
        assert_eq!(few.len(), 5);
        assert!(few[0] < 8 && few[4] >= 40, "{few:?}");
    }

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
