//! The MESA pipeline in one call (design §1).
//!
//! [`AreaMatcher`] composes the stages: images and masks are brought to the **graph** frame,
//! one Area Graph is built per image (`mesa-area-graph`), an [`AreaSimilarity`] prepared for the
//! pair scores area pairs, `mesa-energy` matches the graphs (AMRF graph cuts, ABN, global energy,
//! both directions), and the matched boxes are mapped back to each image's **image** frame.
//! [`A2pm`] then turns area matches into point matches with any [`PointMatcher`].
//!
//! The similarity comes from a [`SimilarityFactory`], so this crate does not link libtorch: the
//! CLI plugs in `mesa-similarity` (XFeat on libtorch); tests plug in a ground-truth similarity.
#![warn(missing_docs)]

use std::time::Instant;

use mesa_area_graph::{AreaGraph, AreaGraphConfig};
use mesa_core::{Affine2, AreaSimilarity, BoxF, CoreError, Masks, PointMatcher, RgbImage, Size};
use mesa_energy::{GraphMatcher, MatcherConfig};
use serde::{Deserialize, Serialize};

pub use mesa_a2pm::{A2pmConfig, PointMatches, GLOBAL_COLLECT_BELOW};
pub use mesa_energy::{AreaMatch, DirectionRule, Directions, MatchStats};

/// Errors of the pipeline, by stage.
#[derive(Debug, thiserror::Error)]
pub enum MesaError {
    /// Building an Area Graph failed.
    #[error("area graph of image {image}: {source}")]
    Graph {
        /// 0 or 1.
        image: usize,
        /// The cause.
        source: mesa_area_graph::AreaGraphError,
    },
    /// The matcher's configuration or run failed.
    #[error("area matching: {0}")]
    Energy(#[from] mesa_energy::EnergyError),
    /// The similarity backend could not be prepared.
    #[error("similarity: {0}")]
    Similarity(CoreError),
    /// The segmenter failed.
    #[error("segmenting image {image}: {message}")]
    Segment {
        /// 0 or 1.
        image: usize,
        /// What went wrong.
        message: String,
    },
    /// A2PM failed.
    #[error("point matching: {0}")]
    A2pm(#[from] mesa_a2pm::A2pmError),
    /// An input image is empty.
    #[error("image {0} is empty")]
    EmptyImage(usize),
}

/// Makes the similarity for one image pair from the two **graph-frame** images.
pub type SimilarityFactory =
    Box<dyn Fn(&RgbImage, &RgbImage) -> Result<Box<dyn AreaSimilarity>, CoreError>>;

/// Configuration of [`AreaMatcher`].
#[derive(Debug, Clone, Serialize, Deserialize, Default)]
pub struct AreaMatcherConfig {
    /// Area Graph parameters (its `graph_frame` is the graph frame of the whole pipeline).
    pub graph: AreaGraphConfig,
    /// Matching parameters (AMRF, ABN, energy, directions).
    pub matcher: MatcherConfig,
}

impl AreaMatcherConfig {
    /// The `indoor` or `outdoor` (or `driving`) preset.
    pub fn preset(name: &str) -> Result<Self, MesaError> {
        Ok(Self {
            graph: AreaGraphConfig::default(),
            matcher: MatcherConfig::preset(name)?,
        })
    }
}

/// Area matches of one pair, boxes in each image's **image** frame (design §9).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PairAreaMatches {
    /// Size of image 0.
    pub image0: Size,
    /// Size of image 1.
    pub image1: Size,
    /// The matches (`box0`/`box1` in image frames).
    pub matches: Vec<AreaMatch>,
    /// Counts and per-stage timings (ms), including segmentation and graph building.
    pub stats: PairStats,
}

/// Statistics of one pair (design §9 `stats`).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct PairStats {
    /// Nodes of graph 0 (root included).
    pub nodes0: usize,
    /// Nodes of graph 1.
    pub nodes1: usize,
    /// Similarity entries computed.
    pub similarity_calls: usize,
    /// Similarity entries pruned by the ABN.
    pub pruned: usize,
    /// Milliseconds per stage: `segmentation`, `graphs`, `similarity`, `cuts`, `refinement`, `total`.
    pub timings_ms: std::collections::BTreeMap<String, f64>,
    /// The matcher's full statistics.
    pub matcher: MatchStats,
    /// Why there are no matches, when that is known.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub reason: Option<String>,
}

/// The MESA area matcher.
pub struct AreaMatcher {
    config: AreaMatcherConfig,
    matcher: GraphMatcher,
    similarity: SimilarityFactory,
}

impl AreaMatcher {
    /// A matcher with `config`, scoring areas with similarities made by `similarity`.
    pub fn new(
        config: AreaMatcherConfig,
        similarity: SimilarityFactory,
    ) -> Result<Self, MesaError> {
        let matcher = GraphMatcher::new(config.matcher.clone())?;
        Ok(Self {
            config,
            matcher,
            similarity,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &AreaMatcherConfig {
        &self.config
    }

    /// Matches the areas of two images given their masks (any frame whose aspect matches the
    /// image's; they are resized to the graph frame).
    pub fn match_areas(
        &self,
        image0: &RgbImage,
        image1: &RgbImage,
        masks0: &Masks,
        masks1: &Masks,
    ) -> Result<PairAreaMatches, MesaError> {
        self.match_areas_timed(image0, image1, masks0, masks1, None)
    }

    /// Segments both images with `segmenter` (the built-in one, SAM, …), then
    /// [`Self::match_areas`]; the segmentation time is reported as `segmentation`.
    pub fn match_areas_segmenting(
        &self,
        image0: &RgbImage,
        image1: &RgbImage,
        segmenter: &dyn mesa_core::Segment,
    ) -> Result<PairAreaMatches, MesaError> {
        let t = Instant::now();
        let masks0 = segment(segmenter, image0, 0)?;
        let masks1 = segment(segmenter, image1, 1)?;
        let ms = t.elapsed().as_secs_f64() * 1e3;
        self.match_areas_timed(image0, image1, &masks0, &masks1, Some(ms))
    }

    fn match_areas_timed(
        &self,
        image0: &RgbImage,
        image1: &RgbImage,
        masks0: &Masks,
        masks1: &Masks,
        segmentation_ms: Option<f64>,
    ) -> Result<PairAreaMatches, MesaError> {
        let _span = tracing::info_span!("match_areas").entered();
        let t_total = Instant::now();
        for (i, img) in [image0, image1].iter().enumerate() {
            if img.width() == 0 || img.height() == 0 {
                return Err(MesaError::EmptyImage(i));
            }
        }
        let frame = self.config.graph.graph_frame;
        let t = Instant::now();
        let graph0 = {
            let _s = tracing::info_span!("graph", image = 0).entered();
            AreaGraph::build_for_image(masks0, image0.size(), &self.config.graph)
                .map_err(|source| MesaError::Graph { image: 0, source })?
        };
        let graph1 = {
            let _s = tracing::info_span!("graph", image = 1).entered();
            AreaGraph::build_for_image(masks1, image1.size(), &self.config.graph)
                .map_err(|source| MesaError::Graph { image: 1, source })?
        };
        let graphs_ms = t.elapsed().as_secs_f64() * 1e3;

        let t = Instant::now();
        let graph_image0 = resize_image(image0, frame);
        let graph_image1 = resize_image(image1, frame);
        let mut similarity =
            (self.similarity)(&graph_image0, &graph_image1).map_err(MesaError::Similarity)?;
        let prepare_ms = t.elapsed().as_secs_f64() * 1e3;

        let result = self
            .matcher
            .match_graphs(&graph0, &graph1, similarity.as_mut())?;
        let image0_from_graph = Affine2::resize(frame, image0.size());
        let image1_from_graph = Affine2::resize(frame, image1.size());
        let matches = result
            .matches
            .iter()
            .map(|m| AreaMatch {
                box0: to_image(&image0_from_graph, &m.box0, image0.size()),
                box1: to_image(&image1_from_graph, &m.box1, image1.size()),
                ..m.clone()
            })
            .collect();

        let mut timings = std::collections::BTreeMap::new();
        if let Some(ms) = segmentation_ms {
            timings.insert("segmentation".to_string(), ms);
        }
        timings.insert("graphs".to_string(), graphs_ms);
        timings.insert("similarity_prepare".to_string(), prepare_ms);
        timings.insert("similarity".to_string(), result.stats.timings_ms.similarity);
        timings.insert("cuts".to_string(), result.stats.timings_ms.cuts);
        timings.insert("refinement".to_string(), result.stats.timings_ms.refinement);
        timings.insert(
            "total".to_string(),
            t_total.elapsed().as_secs_f64() * 1e3 + segmentation_ms.unwrap_or(0.0),
        );
        let stats = PairStats {
            nodes0: result.stats.nodes0,
            nodes1: result.stats.nodes1,
            similarity_calls: result.stats.computed,
            pruned: result.stats.pruned,
            timings_ms: timings,
            reason: result.stats.reason.clone(),
            matcher: result.stats,
        };
        Ok(PairAreaMatches {
            image0: image0.size(),
            image1: image1.size(),
            matches,
            stats,
        })
    }
}

fn to_image(image_from_graph: &Affine2, box_in_graph: &BoxF, image: Size) -> BoxF {
    image_from_graph.apply_box(box_in_graph).clamp_to(image)
}

fn segment(
    segmenter: &dyn mesa_core::Segment,
    image: &RgbImage,
    index: usize,
) -> Result<Masks, MesaError> {
    let _span =
        tracing::info_span!("segmentation", segmenter = segmenter.name(), image = index).entered();
    segmenter
        .segment_image(image)
        .map_err(|e| MesaError::Segment {
            image: index,
            message: e.to_string(),
        })
}

/// The image resized (bilinear) to `frame`; a copy when it already has that size.
pub fn resize_image(image: &RgbImage, frame: Size) -> RgbImage {
    if image.size() == frame {
        return image.clone();
    }
    let Some(buf) =
        image::RgbImage::from_raw(image.width(), image.height(), image.as_raw().to_vec())
    else {
        return RgbImage::black(frame.width, frame.height);
    };
    let out = image::imageops::resize(
        &buf,
        frame.width,
        frame.height,
        image::imageops::FilterType::Triangle,
    );
    RgbImage::from_raw(frame.width, frame.height, out.into_raw())
        .unwrap_or_else(|_| RgbImage::black(frame.width, frame.height))
}

/// A2PM on top of area matches: crops, point matching inside crops, matches in image frames.
pub struct A2pm {
    config: A2pmConfig,
}

impl A2pm {
    /// With `config`.
    pub fn new(config: A2pmConfig) -> Self {
        Self { config }
    }

    /// Point matches inside every area match of `areas` (boxes in image frames).
    pub fn match_points(
        &self,
        image0: &RgbImage,
        image1: &RgbImage,
        areas: &PairAreaMatches,
        matcher: &mut dyn PointMatcher,
    ) -> Result<PointMatches, MesaError> {
        let pairs: Vec<(BoxF, BoxF)> = areas.matches.iter().map(|m| (m.box0, m.box1)).collect();
        Ok(mesa_a2pm::match_points_in_areas(
            image0,
            image1,
            &pairs,
            matcher,
            &self.config,
        )?)
    }
}
