//! The three [`AreaSimilarity`] backends, each prepared for one image pair, with per-area
//! feature caching (keyed by side + node) and batched scoring.

use std::collections::HashMap;
use std::sync::Arc;

use mesa_core::{AreaImageRef, AreaSimilarity, BoxF, CoreError, ImageSide, RgbImage, Size};
use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor};

use crate::area::{AreaImageConfig, GrayImage};
use crate::backbone::{normalise_last, patch_descriptors, DenseBackbone};
use crate::calibration::Calibration;
use crate::evidence::mnn_matched_flags;
use crate::model::LearnedModel;
use crate::patch_matches::{PatchGrid, PatchMatches};
use crate::point_matches::{PointMatchEvidence, DEFAULT_MATCH_SHARE_KAPPA, POINT_EVIDENCE_DIM};
use crate::SimilarityError;

/// Where per-area descriptors come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum FeatureMode {
    /// One backbone pass per area image (crop → `area_px²`): the paper's way, exact.
    #[default]
    PerArea,
    /// One backbone pass per whole graph-frame image; each area's `grid × grid` descriptors are
    /// bilinearly resampled from the 1/8 map at its box (the cheap shortcut).
    SharedMap,
}

/// Per-area descriptor cache for one image pair.
pub struct AreaFeatures<B: DenseBackbone> {
    backbone: B,
    images: [GrayImage; 2],
    area: AreaImageConfig,
    mode: FeatureMode,
    chunk: usize,
    cache: HashMap<(ImageSide, usize), Tensor>,
    dense_maps: [Option<Tensor>; 2],
    patch_matches: Option<(f64, PatchMatches)>,
    backbone_passes: usize,
}

impl<B: DenseBackbone> AreaFeatures<B> {
    /// Prepares the cache for the two graph-frame images.
    pub fn new(
        backbone: B,
        image0: &RgbImage,
        image1: &RgbImage,
        area: AreaImageConfig,
        mode: FeatureMode,
    ) -> Result<Self, SimilarityError> {
        if area.area_px < 32 || !area.area_px.is_multiple_of(32) {
            return Err(SimilarityError::BadParameter {
                name: "area_px",
                message: format!("{} is not a positive multiple of 32", area.area_px),
            });
        }
        if !(area.spread.is_finite() && area.spread > 0.0) {
            return Err(SimilarityError::BadParameter {
                name: "spread",
                message: format!("{} must be finite and positive", area.spread),
            });
        }
        Ok(Self {
            backbone,
            images: [GrayImage::from_rgb(image0), GrayImage::from_rgb(image1)],
            area,
            mode,
            chunk: 16,
            cache: HashMap::new(),
            dense_maps: [None, None],
            patch_matches: None,
            backbone_passes: 0,
        })
    }

    /// Backbone passes run so far (one per area image, or one per image in shared-map mode).
    pub fn backbone_passes(&self) -> usize {
        self.backbone_passes
    }

    /// The area-image configuration.
    pub fn area_config(&self) -> &AreaImageConfig {
        &self.area
    }

    fn image(&self, side: ImageSide) -> &GrayImage {
        match side {
            ImageSide::First => &self.images[0],
            ImageSide::Second => &self.images[1],
        }
    }

    fn crop_box(&self, r: &AreaImageRef) -> Result<BoxF, SimilarityError> {
        let size = self.image(r.side).size;
        let b = self.area.crop_box(&r.box_in_graph, size);
        if !b.is_valid() || b.width() < 1.0 || b.height() < 1.0 || !r.box_in_graph.is_valid() {
            return Err(SimilarityError::BadArea {
                side: r.side,
                node: r.node,
                box_in_graph: r.box_in_graph,
                width: size.width,
                height: size.height,
            });
        }
        Ok(b)
    }

    /// Makes sure every referenced area has cached descriptors, computing missing ones batched.
    pub fn ensure(&mut self, refs: &[AreaImageRef]) -> Result<(), SimilarityError> {
        let mut missing: Vec<AreaImageRef> = Vec::new();
        for r in refs {
            let key = (r.side, r.node);
            if !self.cache.contains_key(&key) && !missing.iter().any(|m| (m.side, m.node) == key) {
                missing.push(*r);
            }
        }
        if missing.is_empty() {
            return Ok(());
        }
        let _span =
            tracing::info_span!("area_features", n = missing.len(), mode = ?self.mode).entered();
        match self.mode {
            FeatureMode::PerArea => {
                let crops: Vec<GrayImage> = missing
                    .iter()
                    .map(|r| {
                        Ok(self
                            .image(r.side)
                            .crop_resized(&self.crop_box(r)?, self.area.area_px))
                    })
                    .collect::<Result<_, SimilarityError>>()?;
                let refs_: Vec<&GrayImage> = crops.iter().collect();
                let desc = patch_descriptors(&self.backbone, &refs_, self.chunk)?;
                self.backbone_passes += crops.len();
                for (i, r) in missing.iter().enumerate() {
                    self.cache.insert((r.side, r.node), desc.get(i as i64));
                }
            }
            FeatureMode::SharedMap => {
                for r in &missing {
                    let b = self.crop_box(r)?;
                    let idx = side_index(r.side);
                    let padded_size = padded_size(self.images[idx].size, 32);
                    let grid = self.area.grid() as i64;
                    let map = self.dense_map(idx)?;
                    let d = resample_box(map, &b, padded_size, grid);
                    self.cache.insert((r.side, r.node), d);
                }
            }
        }
        Ok(())
    }

    /// The whole-image `(1, C, H/8, W/8)` map of image `idx` (padded to a multiple of 32),
    /// computed on first use.
    fn dense_map(&mut self, idx: usize) -> Result<&Tensor, SimilarityError> {
        if self.dense_maps[idx].is_none() {
            let padded = pad_to_multiple(&self.images[idx], 32);
            let x = crate::backbone::gray_batch(&[&padded], self.backbone.device())?;
            self.dense_maps[idx] = Some(self.backbone.dense(&x)?);
            self.backbone_passes += 1;
        }
        self.dense_maps[idx]
            .as_ref()
            .ok_or(SimilarityError::Backbone("dense map missing".into()))
    }

    /// Mutual-NN patch matches between the two whole images' maps (cosine ≥ `min_cosine`),
    /// computed once per pair (shared-map mode; the maps are computed on first use).
    pub fn patch_matches(&mut self, min_cosine: f64) -> Result<&PatchMatches, SimilarityError> {
        let fresh = !matches!(&self.patch_matches, Some((c, _)) if *c == min_cosine);
        if fresh {
            let grid = |img: &GrayImage| {
                let p = padded_size(img.size, 32);
                PatchGrid {
                    cols: p.width / 8,
                    rows: p.height / 8,
                    step: 8.0,
                    image_size: img.size,
                }
            };
            let (g0, g1) = (grid(&self.images[0]), grid(&self.images[1]));
            let m0 = self.dense_map(0)?.shallow_clone();
            let m1 = self.dense_map(1)?.shallow_clone();
            let pm = PatchMatches::compute(&m0, g0, &m1, g1, min_cosine)?;
            self.patch_matches = Some((min_cosine, pm));
        }
        self.patch_matches
            .as_ref()
            .map(|(_, pm)| pm)
            .ok_or(SimilarityError::Backbone("patch matches missing".into()))
    }

    /// The crop boxes (graph frame) of an area pair, validated.
    pub fn box_pair(
        &self,
        pair: &(AreaImageRef, AreaImageRef),
    ) -> Result<(BoxF, BoxF), SimilarityError> {
        Ok((self.crop_box(&pair.0)?, self.crop_box(&pair.1)?))
    }

    /// [`AreaFeatures::box_pair`] of every pair.
    pub fn box_pairs(
        &self,
        pairs: &[(AreaImageRef, AreaImageRef)],
    ) -> Result<Vec<(BoxF, BoxF)>, SimilarityError> {
        pairs.iter().map(|p| self.box_pair(p)).collect()
    }

    /// The feature mode.
    pub fn mode(&self) -> FeatureMode {
        self.mode
    }

    /// The cached `(N, C)` descriptors of an area (after [`AreaFeatures::ensure`]).
    pub fn get(&self, r: &AreaImageRef) -> Result<&Tensor, SimilarityError> {
        self.cache.get(&(r.side, r.node)).ok_or_else(|| {
            SimilarityError::Backbone(format!("area {:?}/{} not cached", r.side, r.node))
        })
    }
}

/// Shared-map descriptors of boxes of one image: one backbone pass over the whole image (padded
/// to a multiple of 32), then each box's `grid × grid` descriptors bilinearly resampled from the
/// 1/8 map, `(grid², C)` L2-normalised rows per box. This is exactly what [`AreaFeatures`] does in
/// [`FeatureMode::SharedMap`]; the trainer uses it to train a head for that mode.
pub fn shared_map_descriptors<B: DenseBackbone + ?Sized>(
    backbone: &B,
    image: &GrayImage,
    boxes: &[BoxF],
    grid: i64,
) -> Result<Vec<Tensor>, SimilarityError> {
    let padded = pad_to_multiple(image, 32);
    let x = crate::backbone::gray_batch(&[&padded], backbone.device())?;
    let map = backbone.dense(&x)?;
    Ok(boxes
        .iter()
        .map(|b| resample_box(&map, b, padded.size, grid))
        .collect())
}

/// Model-card calibration key of a backend in a feature mode: `coverage`,
/// `coverage_shared_map`, …
pub fn calibration_key(backend: &str, mode: FeatureMode) -> String {
    match mode {
        FeatureMode::PerArea => backend.to_string(),
        FeatureMode::SharedMap => format!("{backend}_shared_map"),
    }
}

fn side_index(side: ImageSide) -> usize {
    match side {
        ImageSide::First => 0,
        ImageSide::Second => 1,
    }
}

fn padded_size(size: Size, m: u32) -> Size {
    Size::new(size.width.div_ceil(m) * m, size.height.div_ceil(m) * m)
}

/// Pads (edge-replicating) to a multiple of `m` on the right/bottom, so the 1/8 map aligns with
/// the original pixel grid.
fn pad_to_multiple(img: &GrayImage, m: u32) -> GrayImage {
    let ps = padded_size(img.size, m);
    if ps == img.size {
        return img.clone();
    }
    let mut data = Vec::with_capacity(ps.area());
    for y in 0..ps.height {
        let yy = y.min(img.size.height - 1);
        for x in 0..ps.width {
            let xx = x.min(img.size.width - 1);
            data.push(img.data[(yy * img.size.width + xx) as usize]);
        }
    }
    GrayImage { size: ps, data }
}

/// Bilinearly resamples a `(1, C, h, w)` map covering an image of `image_size` at the
/// `grid × grid` patch centres of `box_in_image`, returning `(grid², C)` L2-normalised rows.
pub fn resample_box(map: &Tensor, box_in_image: &BoxF, image_size: Size, grid: i64) -> Tensor {
    let (w, h) = (image_size.width as f32, image_size.height as f32);
    let mut coords = Vec::with_capacity((grid * grid * 2) as usize);
    for v in 0..grid {
        for u in 0..grid {
            let x = box_in_image.x0 + (u as f32 + 0.5) / grid as f32 * box_in_image.width();
            let y = box_in_image.y0 + (v as f32 + 0.5) / grid as f32 * box_in_image.height();
            coords.push(2.0 * x / w - 1.0);
            coords.push(2.0 * y / h - 1.0);
        }
    }
    let g = Tensor::from_slice(&coords)
        .view([1, grid, grid, 2])
        .to_device(map.device());
    tch::no_grad(|| {
        // mode 0 = bilinear, padding 1 = border, align_corners = false.
        let s = map.grid_sampler(&g, 0, 1, false); // (1, C, grid, grid)
        normalise_last(&s.flatten(2, 3).transpose(1, 2).squeeze_dim(0))
    })
}

/// Raw coverage similarity of two areas' `(N, C)` descriptors on `grid × grid` patches:
/// σ of a side = fraction of its patches within `radius` patches of a mutual-NN match with
/// cosine ≥ `min_cosine`; returns `(σ⁰·σ¹, σ⁰, σ¹)`.
pub fn coverage_raw(
    desc0: &Tensor,
    desc1: &Tensor,
    grid: i64,
    min_cosine: f64,
    radius: i64,
) -> (f32, f32, f32) {
    let (m0, m1) = mnn_matched_flags(desc0, desc1, min_cosine);
    let cover = |m: Tensor| -> f32 {
        let m = m.to_kind(Kind::Float);
        let m = if radius > 0 {
            m.view([1, 1, grid, grid]).max_pool2d(
                [2 * radius + 1, 2 * radius + 1],
                [1, 1],
                [radius, radius],
                [1, 1],
                false,
            )
        } else {
            m
        };
        m.mean(Kind::Float).double_value(&[]) as f32
    };
    let (s0, s1) = (cover(m0), cover(m1));
    (s0 * s1, s0, s1)
}

/// Raw descriptor similarity (DesSim): cosine of the mean-pooled descriptors, clamped at 0.
pub fn descriptor_raw(desc0: &Tensor, desc1: &Tensor) -> f32 {
    let p0 = normalise_last(&desc0.mean_dim([0i64].as_slice(), false, Kind::Float));
    let p1 = normalise_last(&desc1.mean_dim([0i64].as_slice(), false, Kind::Float));
    (p0 * p1).sum(Kind::Float).double_value(&[]).max(0.0) as f32
}

/// Coverage-backend settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CoverageConfig {
    /// Minimum cosine of a mutual-NN patch match (0.8).
    pub min_cosine: f64,
    /// A match covers the patches within this many patch steps (0 = its own patch only).
    pub cover_radius: i64,
    /// Raw → calibrated map.
    pub calibration: Calibration,
}

impl Default for CoverageConfig {
    fn default() -> Self {
        Self {
            min_cosine: 0.8,
            cover_radius: 0,
            calibration: Calibration::Identity,
        }
    }
}

fn check_pairs(pairs: &[(AreaImageRef, AreaImageRef)]) -> Result<(), SimilarityError> {
    for (a, b) in pairs {
        if a.side != ImageSide::First || b.side != ImageSide::Second {
            return Err(SimilarityError::BadParameter {
                name: "pairs",
                message: format!(
                    "pair ({:?} {}, {:?} {}) is not (First, Second)",
                    a.side, a.node, b.side, b.node
                ),
            });
        }
    }
    Ok(())
}

fn all_refs(pairs: &[(AreaImageRef, AreaImageRef)]) -> Vec<AreaImageRef> {
    pairs.iter().flat_map(|(a, b)| [*a, *b]).collect()
}

/// Training-free coverage similarity (the reference's "MESA-free", on XFeat patches).
///
/// Per-area mode: mutual-NN matches between the two area images' patches, σ = covered fraction.
/// Shared-map mode: mutual-NN matches between the two whole images' 1/8 maps (computed once per
/// pair); σ of a side = matches from one box into the other / patches of that side's box.
pub struct CoverageSimilarity<B: DenseBackbone> {
    features: AreaFeatures<B>,
    config: CoverageConfig,
}

impl<B: DenseBackbone> CoverageSimilarity<B> {
    /// Prepares the backend for one image pair.
    pub fn new(
        backbone: B,
        image0: &RgbImage,
        image1: &RgbImage,
        area: AreaImageConfig,
        mode: FeatureMode,
        config: CoverageConfig,
    ) -> Result<Self, SimilarityError> {
        Ok(Self {
            features: AreaFeatures::new(backbone, image0, image1, area, mode)?,
            config,
        })
    }

    /// Raw (uncalibrated) scores.
    pub fn raw_scores(
        &mut self,
        pairs: &[(AreaImageRef, AreaImageRef)],
    ) -> Result<Vec<f32>, SimilarityError> {
        check_pairs(pairs)?;
        if self.features.mode() == FeatureMode::SharedMap {
            let boxes = self.features.box_pairs(pairs)?;
            let pm = self.features.patch_matches(self.config.min_cosine)?;
            return Ok(boxes.iter().map(|(a, b)| pm.coverage(a, b).0).collect());
        }
        self.features.ensure(&all_refs(pairs))?;
        let grid = self.features.area_config().grid() as i64;
        pairs
            .iter()
            .map(|(a, b)| {
                Ok(coverage_raw(
                    self.features.get(a)?,
                    self.features.get(b)?,
                    grid,
                    self.config.min_cosine,
                    self.config.cover_radius,
                )
                .0)
            })
            .collect()
    }

    /// The feature cache (for statistics).
    pub fn features(&self) -> &AreaFeatures<B> {
        &self.features
    }
}

impl<B: DenseBackbone> AreaSimilarity for CoverageSimilarity<B> {
    fn name(&self) -> &str {
        "coverage"
    }
    fn score(&mut self, pairs: &[(AreaImageRef, AreaImageRef)]) -> Result<Vec<f32>, CoreError> {
        let _span = tracing::info_span!("similarity_coverage", pairs = pairs.len()).entered();
        let raw = self.raw_scores(pairs)?;
        Ok(self.config.calibration.apply(&raw))
    }
}

/// Descriptor similarity (the paper's DesSim ablation).
pub struct DescriptorSimilarity<B: DenseBackbone> {
    features: AreaFeatures<B>,
    calibration: Calibration,
}

impl<B: DenseBackbone> DescriptorSimilarity<B> {
    /// Prepares the backend for one image pair.
    pub fn new(
        backbone: B,
        image0: &RgbImage,
        image1: &RgbImage,
        area: AreaImageConfig,
        mode: FeatureMode,
        calibration: Calibration,
    ) -> Result<Self, SimilarityError> {
        Ok(Self {
            features: AreaFeatures::new(backbone, image0, image1, area, mode)?,
            calibration,
        })
    }

    /// Raw (uncalibrated) scores.
    pub fn raw_scores(
        &mut self,
        pairs: &[(AreaImageRef, AreaImageRef)],
    ) -> Result<Vec<f32>, SimilarityError> {
        check_pairs(pairs)?;
        self.features.ensure(&all_refs(pairs))?;
        pairs
            .iter()
            .map(|(a, b)| Ok(descriptor_raw(self.features.get(a)?, self.features.get(b)?)))
            .collect()
    }
}

impl<B: DenseBackbone> AreaSimilarity for DescriptorSimilarity<B> {
    fn name(&self) -> &str {
        "descriptor"
    }
    fn score(&mut self, pairs: &[(AreaImageRef, AreaImageRef)]) -> Result<Vec<f32>, CoreError> {
        let _span = tracing::info_span!("similarity_descriptor", pairs = pairs.len()).entered();
        let raw = self.raw_scores(pairs)?;
        Ok(self.calibration.apply(&raw))
    }
}

/// Indices (into `pairs`, from `candidates`) that are among the `k` best by `score` for their
/// image-0 area or for their image-1 area; ties by index. Sorted.
fn top_k_per_area(
    pairs: &[(AreaImageRef, AreaImageRef)],
    candidates: &[usize],
    score: &[f32],
    k: usize,
) -> std::collections::BTreeSet<usize> {
    use std::collections::{BTreeMap, BTreeSet};
    let mut by0: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    let mut by1: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for &i in candidates {
        by0.entry(pairs[i].0.node).or_default().push(i);
        by1.entry(pairs[i].1.node).or_default().push(i);
    }
    let mut top = BTreeSet::new();
    for group in by0.values_mut().chain(by1.values_mut()) {
        group.sort_by(|&x, &y| score[y].total_cmp(&score[x]).then(x.cmp(&y)));
        top.extend(group.iter().take(k).copied());
    }
    top
}

/// Per-patch point-match channels `(B, grid², 3)` of both sides of a batch of box pairs
/// ([`PointMatchEvidence::patch_channels`]).
pub fn point_channel_tensors(
    points: &PointMatchEvidence,
    boxes: &[(BoxF, BoxF)],
    grid: i64,
) -> (Tensor, Tensor) {
    let (mut c0, mut c1) = (Vec::new(), Vec::new());
    for (a, b) in boxes {
        let [s0, s1] = points.patch_channels(a, b, grid as usize);
        c0.extend(s0);
        c1.extend(s1);
    }
    let shape = [boxes.len() as i64, grid * grid, POINT_EVIDENCE_DIM as i64];
    (
        Tensor::from_slice(&c0).view(shape),
        Tensor::from_slice(&c1).view(shape),
    )
}

/// Default [`LearnedSimilarity::head_top_k`].
pub const DEFAULT_HEAD_TOP_K: usize = 2;

/// Default [`LearnedSimilarity::gate_min_coverage`].
pub const DEFAULT_GATE_MIN_COVERAGE: f32 = 0.3;

/// The learned patch-activity similarity (paper §3.3).
pub struct LearnedSimilarity<B: DenseBackbone> {
    features: AreaFeatures<B>,
    model: Arc<LearnedModel>,
    calibration: Calibration,
    /// Pairs per head forward.
    pub batch: usize,
    /// Shared-map mode only: pairs with fewer whole-image patch matches (cosine ≥
    /// `gate_min_cosine`) between their boxes score 0 without a head forward (0 = no gate).
    pub gate_min_matches: usize,
    /// Cosine threshold of the gate's patch matches.
    pub gate_min_cosine: f64,
    /// Shared-map mode only: pairs whose calibrated coverage (the count-based coverage of the
    /// gate's patch matches, mapped by `gate_calibration`) is below this score 0 without a head
    /// forward (0 = off). A cheap cascade: the head only sees pairs coverage cannot rule out.
    pub gate_min_coverage: f32,
    /// Calibration of the gate's coverage (the card's shared-map coverage calibration).
    pub gate_calibration: Calibration,
    /// Shared-map mode only: of the pairs one `score` call passes through the gate, the head
    /// scores only those among the `head_top_k` best by coverage for their image-0 area or for
    /// their image-1 area; the rest keep their calibrated coverage as score (0 = head on all).
    /// The matcher asks for whole rows and columns of the similarity matrix per call, so this is
    /// "the head re-ranks each area's best coverage candidates".
    pub head_top_k: usize,
    head_pairs: usize,
    /// Point matches of the pair, fed to a head with [`crate::HeadConfig::point_evidence`]
    /// ([`LearnedSimilarity::with_point_evidence`]).
    points: Option<PointMatchEvidence>,
}

impl<B: DenseBackbone> LearnedSimilarity<B> {
    /// Prepares the backend for one image pair; the area config and calibration come from the
    /// model card.
    pub fn new(
        backbone: B,
        model: Arc<LearnedModel>,
        image0: &RgbImage,
        image1: &RgbImage,
        mode: FeatureMode,
    ) -> Result<Self, SimilarityError> {
        let area = model.card.area;
        let calibration = model
            .card
            .matcher_calibration_for(&calibration_key("learned", mode));
        let gate_calibration = model
            .card
            .matcher_calibration_for(&calibration_key("coverage", FeatureMode::SharedMap));
        Ok(Self {
            features: AreaFeatures::new(backbone, image0, image1, area, mode)?,
            model,
            calibration,
            batch: 16,
            gate_min_matches: 1,
            gate_min_cosine: 0.8,
            gate_min_coverage: DEFAULT_GATE_MIN_COVERAGE,
            gate_calibration,
            head_top_k: DEFAULT_HEAD_TOP_K,
            head_pairs: 0,
            points: None,
        })
    }

    /// Gives the pair's point matches (graph frame) to a head that reads them
    /// ([`crate::HeadConfig::point_evidence`]): each area pair gets its per-patch channels
    /// ([`PointMatchEvidence::patch_channels`]), and a pair that the patch-match gate would
    /// drop still reaches the head when a point match links its boxes. Without this call such
    /// a head sees zero channels. A head without point evidence ignores them.
    pub fn with_point_evidence(mut self, points: PointMatchEvidence) -> Self {
        self.points = Some(points);
        self
    }

    /// The point matches in use when the head reads them.
    fn head_points(&self) -> Option<&PointMatchEvidence> {
        self.points
            .as_ref()
            .filter(|_| self.model.card.head.point_evidence)
    }

    /// Turns the coverage cascade off (`gate_min_coverage = 0`, `head_top_k = 0`): the head
    /// scores every pair with at least `gate_min_matches` patch matches. For pair-level
    /// evaluation and calibration of the head itself.
    pub fn head_only(mut self) -> Self {
        self.gate_min_coverage = 0.0;
        self.head_top_k = 0;
        self
    }

    /// Pairs the head has scored so far (the gate's rejects excluded).
    pub fn head_pairs(&self) -> usize {
        self.head_pairs
    }

    /// Raw scores `mean(σ⁰)·mean(σ¹)`, batched `self.batch` pairs per head forward.
    pub fn raw_scores(
        &mut self,
        pairs: &[(AreaImageRef, AreaImageRef)],
    ) -> Result<Vec<f32>, SimilarityError> {
        check_pairs(pairs)?;
        let mut out = vec![0f32; pairs.len()];
        let mut kept: Vec<usize> = (0..pairs.len()).collect();
        if self.features.mode() == FeatureMode::SharedMap
            && (self.gate_min_matches > 0 || self.gate_min_coverage > 0.0 || self.head_top_k > 0)
        {
            let boxes = self.features.box_pairs(pairs)?;
            let pm = self.features.patch_matches(self.gate_min_cosine)?;
            let counts: Vec<usize> = boxes.iter().map(|(a, b)| pm.count_between(a, b)).collect();
            let coverage_raw: Vec<f32> = boxes.iter().map(|(a, b)| pm.coverage(a, b).0).collect();
            let mut coverage = self.gate_calibration.apply(&coverage_raw);
            // With point evidence, a pair whose boxes a point match links passes the gate and
            // ranks by the larger of its coverage and its match share.
            let shares: Option<Vec<f32>> = self.head_points().map(|p| {
                boxes
                    .iter()
                    .map(|(a, b)| p.match_share(a, b, DEFAULT_MATCH_SHARE_KAPPA).0)
                    .collect()
            });
            kept.retain(|&i| {
                let linked = shares.as_ref().is_some_and(|s| s[i] > 0.0);
                linked
                    || (counts[i] >= self.gate_min_matches && coverage[i] >= self.gate_min_coverage)
            });
            if let Some(s) = &shares {
                for (c, &share) in coverage.iter_mut().zip(s) {
                    *c = c.max(share);
                }
            }
            if self.head_top_k > 0 {
                let top = top_k_per_area(pairs, &kept, &coverage, self.head_top_k);
                // Pairs through the gate but outside every top-k keep their calibrated
                // coverage, expressed on the learned calibration's raw scale.
                for &i in &kept {
                    if !top.contains(&i) {
                        out[i] = self.calibration.inverse(coverage[i]).unwrap_or(0.0);
                    }
                }
                kept = top.into_iter().collect();
            }
        }
        let pairs_kept: Vec<(AreaImageRef, AreaImageRef)> =
            kept.iter().map(|&i| pairs[i]).collect();
        self.head_pairs += pairs_kept.len();
        tracing::debug!(pairs = pairs.len(), head = pairs_kept.len(), "learned gate");
        self.features.ensure(&all_refs(&pairs_kept))?;
        let g = self.features.area_config().grid() as i64;
        let mut scored = Vec::with_capacity(pairs_kept.len());
        for chunk in pairs_kept.chunks(self.batch.max(1)) {
            let d0: Vec<&Tensor> = chunk
                .iter()
                .map(|(a, _)| self.features.get(a))
                .collect::<Result<_, _>>()?;
            let d1: Vec<&Tensor> = chunk
                .iter()
                .map(|(_, b)| self.features.get(b))
                .collect::<Result<_, _>>()?;
            let channels = match self.head_points() {
                Some(p) => Some(point_channel_tensors(
                    p,
                    &self.features.box_pairs(chunk)?,
                    g,
                )),
                None => None,
            };
            let sim = self.model.raw_similarity_with_points(
                &Tensor::stack(&d0, 0),
                &Tensor::stack(&d1, 0),
                (g, g),
                channels.as_ref().map(|(c0, c1)| (c0, c1)),
            )?;
            scored.extend(sim);
        }
        for (&i, s) in kept.iter().zip(scored) {
            out[i] = s;
        }
        Ok(out)
    }
}

impl<B: DenseBackbone> AreaSimilarity for LearnedSimilarity<B> {
    fn name(&self) -> &str {
        "learned"
    }
    fn score(&mut self, pairs: &[(AreaImageRef, AreaImageRef)]) -> Result<Vec<f32>, CoreError> {
        let _span = tracing::info_span!("similarity_learned", pairs = pairs.len()).entered();
        let raw = self.raw_scores(pairs)?;
        Ok(self.calibration.apply(&raw))
    }
}
