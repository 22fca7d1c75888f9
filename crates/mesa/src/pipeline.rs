//! The shipped pipeline: the model card, the similarity backends on libtorch, the segmenter
//! and (optionally) the A2PM point matcher, assembled from [`PipelineOptions`] and loaded once.
//!
//! ```no_run
//! # fn main() -> Result<(), mesa::MesaError> {
//! let pipeline = mesa::Pipeline::from_default_model()?;
//! let image0 = mesa::load_rgb(std::path::Path::new("a.jpg"))?;
//! let image1 = mesa::load_rgb(std::path::Path::new("b.jpg"))?;
//! let pair = pipeline.match_pair(&image0, &image1)?;
//! for m in &pair.areas.matches {
//!     println!("{:?} <-> {:?} (similarity {:.2})", m.box0, m.box1, m.similarity);
//! }
//! # Ok(())
//! # }
//! ```
//!
//! Needs the `models` feature (on by default), which links libtorch through `tch`.

use std::cell::{OnceCell, RefCell};
use std::path::Path;
use std::rc::Rc;
use std::time::Instant;

use mesa_core::{Masks, PointMatcher, RgbImage, Segment, Size};
use mesa_similarity::ModelCard;
use tch::Device;

use crate::backends::{combined, Backends, PairMemo};
use crate::matchers::{SharedKind, SharedMatchers};
use crate::{
    A2pm, A2pmConfig, AreaMatcher, MesaError, PairAreaMatches, PointMatches, SimilarityFactory,
};

pub use crate::options::{
    locate_model_dir, DeviceKind, EvidenceMatcher, EvidenceOptions, PipelineOptions,
    PointMatcherKind, PointOptions, SegmenterKind, SegmenterOptions, SimilarityKind,
};

/// One matched pair.
#[derive(Debug, Clone)]
pub struct PairMatches {
    /// The area matches (image frames) and the pair's statistics.
    pub areas: PairAreaMatches,
    /// The backend that produced them (`auto:learned` / `auto:combined` for `auto`).
    pub similarity: &'static str,
    /// A2PM point matches, when the pipeline has a point matcher.
    pub points: Option<PointMatches>,
}

impl PairMatches {
    /// The match file of this pair, recording the image files as `path0` and `path1`.
    pub fn to_match_file(&self, path0: &Path, path1: &Path) -> crate::MatchFile {
        let info = |path: &Path, size: Size| crate::ImageInfo {
            path: path.display().to_string(),
            width: size.width,
            height: size.height,
        };
        let mut file = crate::MatchFile::new(
            info(path0, self.areas.image0),
            info(path1, self.areas.image1),
            self.similarity,
            self.areas.matches.clone(),
            self.areas.stats.clone(),
        );
        if let Some(points) = &self.points {
            file.correspondences = Some(
                points
                    .merged
                    .iter()
                    .map(|c| [c.x0, c.y0, c.x1, c.y1, c.score])
                    .collect(),
            );
            file.points = Some(crate::PointsInfo {
                cover0: points.cover.0,
                cover1: points.cover.1,
                global_matches: points.global.as_ref().map_or(0, |g| g.len()),
                area_matches: points
                    .per_area
                    .iter()
                    .map(|a| a.correspondences.len())
                    .sum(),
                rejected_areas: points.rejected_areas.clone(),
                unjudged_areas: points.unjudged_areas.clone(),
                collected_matches: points.collected,
                skipped_areas: points.skipped_areas.clone(),
            });
        }
        file
    }
}

/// A prepared pipeline: configuration, similarity backend, segmenter (loaded on first use) and
/// optionally the point matcher, loaded once and reused for every pair.
///
/// Within one pair every expensive thing is computed once and handed to each consumer (a
/// per-pair memo): the Area Graphs and graph-frame images (shared by `auto`'s two attempts),
/// the dense backbone maps of the learned similarity (its first attempt's similarity serves the
/// wide attempt too) and the whole-image point-match evidence (the `lighterglue` backend, a head that
/// reads point evidence, `combined`).
///
/// Not `Send`: libtorch modules are shared within one thread; run one pipeline per thread.
pub struct Pipeline {
    matcher: AreaMatcher,
    /// `auto`: the `combined` + wide-source matcher for pairs the first finds nothing on.
    fallback: Option<AreaMatcher>,
    /// What the similarity factories of both attempts share within one pair.
    memo: Rc<PairMemo>,
    frame: Size,
    kind: SimilarityKind,
    points: Option<(RefCell<Box<dyn PointMatcher>>, PointOptions)>,
    segmenter: OnceCell<Box<dyn Segment>>,
    segmentation: SegmenterOptions,
    device: Device,
}

impl Pipeline {
    /// The shipped pipeline: [`PipelineOptions::default`].
    pub fn from_default_model() -> Result<Self, MesaError> {
        Self::new(PipelineOptions::default())
    }

    /// Loads everything `options` asks for (model card, backbone, head, LighterGlue, point
    /// matcher); the segmenter is loaded by the first image that needs it.
    pub fn new(options: PipelineOptions) -> Result<Self, MesaError> {
        let _span = tracing::info_span!("pipeline_load").entered();
        let config = options.config.clone();
        config.validate()?;
        let frame = config.graph.graph_frame;
        let located = locate_model_dir(options.model_dir.as_deref());
        let user_supplied = !matches!(located.found_by, mesa_core::weights::FoundBy::Root(_));
        let model_dir = located.path;
        let card = ModelCard::load(&model_dir).map_err(|source| MesaError::Model {
            path: model_dir.clone(),
            user_supplied,
            source: Box::new(source),
        })?;
        let kind = options.similarity.unwrap_or(crate::defaults::SIMILARITY);
        let device = options.device.device()?;
        let mode = options.features.unwrap_or(crate::defaults::FEATURE_MODE);
        let memo = Rc::new(PairMemo::default());
        let matchers = SharedMatchers::new(device, frame);
        let backends = Backends {
            model_dir: &model_dir,
            user_supplied,
            card: &card,
            device,
            mode,
            frame,
            options: &options,
            memo: Rc::clone(&memo),
            matchers: &matchers,
        };
        let (factory, fallback) = if kind == SimilarityKind::Auto {
            // One learned backend (backbone + head loaded once, one similarity per pair) for
            // both attempts.
            let learned = Rc::new(backends.factory(SimilarityKind::Learned)?);
            let first = Rc::clone(&learned);
            let first: SimilarityFactory =
                Box::new(move |i0: &RgbImage, i1: &RgbImage| (*first)(i0, i1));
            let lighterglue = backends.lighterglue()?;
            let wide = crate::defaults::wide_attempt_config(
                &config,
                options.wide_source_level,
                options.wide_directions,
            );
            let wide = AreaMatcher::new(wide, combined(learned, lighterglue))?;
            (first, Some(wide))
        } else {
            (backends.factory(kind)?, None)
        };
        let matcher = AreaMatcher::new(config, factory)?;
        let points = match &options.points {
            Some(p) => {
                // The evidence pass's networks serve A2PM too when it is the same matcher.
                let matcher = match p.matcher {
                    PointMatcherKind::XFeatLighterGlue => {
                        matchers.point_matcher(SharedKind::XFeatLighterGlue, p.top_k)?
                    }
                    PointMatcherKind::AlikedLightGlue => {
                        matchers.point_matcher(SharedKind::AlikedLightGlue, p.top_k)?
                    }
                    _ => p.matcher.load(p.top_k, device)?,
                };
                Some((RefCell::new(matcher), p.clone()))
            }
            None => None,
        };
        Ok(Self {
            matcher,
            fallback,
            memo,
            frame,
            kind,
            points,
            segmenter: OnceCell::new(),
            segmentation: options.segmenter,
            device,
        })
    }

    /// The graph frame every stage works in.
    pub fn graph_frame(&self) -> Size {
        self.frame
    }

    /// The similarity backend in use.
    pub fn similarity_kind(&self) -> SimilarityKind {
        self.kind
    }

    /// The tag of the segmenter settings (names mask-cache files).
    pub fn segmenter_tag(&self) -> String {
        self.segmentation.cache_tag(self.frame)
    }

    /// Segments `image` with the pipeline's segmenter (loaded on first use); masks in the graph
    /// frame.
    pub fn segment(&self, image: &RgbImage) -> Result<Masks, MesaError> {
        let segmenter = match self.segmenter.get() {
            Some(s) => s,
            None => {
                let s = self.segmentation.load(self.frame, self.device)?;
                self.segmenter.get_or_init(|| s)
            }
        };
        let _span = tracing::info_span!("segmentation", segmenter = segmenter.name()).entered();
        segmenter
            .segment_image(image)
            .map_err(|source| MesaError::Segment { image: 0, source })
    }

    /// Reads the masks of `image` from a mask file (SAM folder, COCO RLE JSON, label-map PNG,
    /// `.npy`), checked against the image's size and resized to the graph frame.
    pub fn load_masks(&self, path: &Path, image: &RgbImage) -> Result<Masks, MesaError> {
        let opts = mesa_masks::LoadOptions {
            graph_frame: Some(self.frame),
            expected_image_size: Some(image.size()),
            ..mesa_masks::LoadOptions::default()
        };
        Ok(mesa_masks::load(path, &opts)?.masks)
    }

    /// Segments both images, then [`Self::match_pair_with_masks`]; the segmentation time is in
    /// `stats.timings_ms.segmentation`.
    pub fn match_pair(
        &self,
        image0: &RgbImage,
        image1: &RgbImage,
    ) -> Result<PairMatches, MesaError> {
        let t = Instant::now();
        let masks0 = self.segment(image0).map_err(|e| e.for_image(0))?;
        let masks1 = self.segment(image1).map_err(|e| e.for_image(1))?;
        let ms = t.elapsed().as_secs_f64() * 1e3;
        let mut pair = self.match_pair_with_masks(image0, image1, &masks0, &masks1)?;
        pair.areas.stats.add_stage_ms("segmentation", ms);
        Ok(pair)
    }

    /// Matches the areas of two images given their masks (any frame whose aspect matches the
    /// image's), then A2PM when the pipeline has a point matcher.
    pub fn match_pair_with_masks(
        &self,
        image0: &RgbImage,
        image1: &RgbImage,
        masks0: &Masks,
        masks1: &Masks,
    ) -> Result<PairMatches, MesaError> {
        let _span = tracing::info_span!("match_areas").entered();
        // Nothing computed for another pair may serve this one.
        self.memo.clear();
        let result = self.match_areas(image0, image1, masks0, masks1);
        self.memo.clear();
        let (mut areas, answered_by_wide_attempt) = result?;
        let similarity = match (self.kind, answered_by_wide_attempt) {
            (SimilarityKind::Auto, false) => "auto:learned",
            (SimilarityKind::Auto, true) => "auto:combined",
            (kind, _) => kind.name(),
        };
        let points = match &self.points {
            Some((matcher, options)) => {
                let started = Instant::now();
                let config = A2pmConfig {
                    global_collect_below: options.global_collect_for(answered_by_wide_attempt),
                    egam: options.egam.then(|| mesa_a2pm::EgamConfig {
                        alpha: options.egam_alpha,
                        ..Default::default()
                    }),
                    ..A2pmConfig::default()
                };
                let mut matcher = matcher.try_borrow_mut().map_err(|_| MesaError::Busy)?;
                let points =
                    A2pm::new(config).match_points(image0, image1, &areas, matcher.as_mut())?;
                // Not part of `total`, which is the area matching's time.
                areas
                    .stats
                    .timings_ms
                    .insert("points".into(), started.elapsed().as_secs_f64() * 1e3);
                Some(points)
            }
            None => None,
        };
        tracing::info!(timings_ms = ?areas.stats.timings_ms, "stage timings");
        Ok(PairMatches {
            areas,
            similarity,
            points,
        })
    }

    /// The area matches of a pair, and whether `auto`'s wide attempt found them. Both attempts
    /// match the same Area Graphs (their `graph` configurations are equal).
    fn match_areas(
        &self,
        image0: &RgbImage,
        image1: &RgbImage,
        masks0: &Masks,
        masks1: &Masks,
    ) -> Result<(PairAreaMatches, bool), MesaError> {
        let t_total = Instant::now();
        let pair = self.matcher.prepare(image0, image1, masks0, masks1)?;
        let first = self.attempt(&self.matcher, &pair)?;
        let first_ms = t_total.elapsed().as_secs_f64() * 1e3;
        let mut areas = first;
        areas.stats.timings_ms.insert("total".into(), first_ms);
        let wide = self
            .fallback
            .as_ref()
            .filter(|_| crate::defaults::needs_wide_attempt(areas.matches.len()));
        let Some(wide) = wide else {
            return Ok((areas, false));
        };
        let _span = tracing::info_span!("auto_fallback").entered();
        let mut second = self.attempt(wide, &pair)?;
        // The graphs were built once and serve both attempts: `graphs` is that one build,
        // `first_attempt` the first attempt's time after it, so the stages add up to `total`.
        second
            .stats
            .timings_ms
            .insert("first_attempt".into(), (first_ms - pair.graphs_ms).max(0.0));
        second
            .stats
            .timings_ms
            .insert("total".into(), t_total.elapsed().as_secs_f64() * 1e3);
        Ok((second, true))
    }

    /// One attempt: `matcher`'s similarity made for the pair, then its matching.
    fn attempt(
        &self,
        matcher: &AreaMatcher,
        pair: &crate::PreparedPair,
    ) -> Result<PairAreaMatches, MesaError> {
        let t = Instant::now();
        let mut similarity = matcher
            .similarity_for(&pair.graph_images.0, &pair.graph_images.1)
            .map_err(MesaError::Similarity)?;
        let prepare_ms = t.elapsed().as_secs_f64() * 1e3;
        let mut out = matcher.match_prepared(pair, similarity.as_mut())?;
        out.stats
            .timings_ms
            .insert("similarity_prepare".into(), prepare_ms);
        Ok(out)
    }
}
