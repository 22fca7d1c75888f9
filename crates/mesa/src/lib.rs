//! MESA area matching (Zhang & Zhao, CVPR 2024) in one call.
//!
//! * [`Pipeline`] (feature `models`, on by default): the shipped pipeline — model card,
//!   similarity backends on libtorch, segmenter, A2PM point matcher — loaded once:
//!   `let p = mesa::Pipeline::from_default_model()?; let m = p.match_pair(&img0, &img1)?;`.
//! * [`AreaMatcher`]: the stages without any model: images and masks are brought to the
//!   **graph** frame, one Area Graph is built per image (`mesa-area-graph`, paper §3.1), an
//!   [`AreaSimilarity`] made for the pair by a [`SimilarityFactory`] scores area pairs, and
//!   `mesa-energy` matches the graphs (Area MRF graph cuts, Area Bayesian Network, global matching
//!   energy; paper §3.2–3.4); the matched boxes are mapped back to each image's **image** frame.
//! * [`A2pm`]: area matches → point matches with any [`PointMatcher`] (paper §3.5).
//! * [`MatchFile`]: the match file (`"format": "mesa-matches/1"`) every tool writes and reads.
//!
//! Without the `models` feature this crate does not link libtorch; bring your own similarity
//! (tests plug in a ground-truth one).
#![warn(missing_docs)]

use std::path::{Path, PathBuf};
use std::time::Instant;

use mesa_area_graph::{AreaGraph, AreaGraphConfig};
use mesa_core::{Affine2, AreaSimilarity, BoxF, CoreError, Masks, PointMatcher, RgbImage, Size};
use mesa_energy::{GraphMatcher, MatcherConfig};
use serde::{Deserialize, Serialize};

#[cfg(feature = "models")]
mod backends;
pub mod defaults;
pub mod match_file;
#[cfg(feature = "models")]
mod matchers;
#[cfg(feature = "models")]
mod options;
#[cfg(feature = "models")]
pub mod pipeline;

pub use match_file::{
    ImageAreaMatch, ImageInfo, MatchFile, MatchFileError, PairStats, PointsInfo, MATCH_FILE_FORMAT,
};
#[cfg(feature = "models")]
pub use pipeline::{
    DeviceKind, EvidenceMatcher, EvidenceOptions, PairMatches, Pipeline, PipelineOptions,
    PointMatcherKind, PointOptions, SegmenterKind, SegmenterOptions, SimilarityKind,
};

pub use mesa_a2pm::{A2pmConfig, PointMatches};
pub use mesa_energy::{AreaMatch, DirectionRule, Directions, MatchStats};
pub use mesa_image::{load_rgb, resize_bilinear, save_png, ImageError};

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
    #[error("segmenting image {image}: {source}")]
    Segment {
        /// 0 or 1.
        image: usize,
        /// The segmenter's error (its own typed error inside [`CoreError::Backend`]).
        source: CoreError,
    },
    /// A2PM failed.
    #[error("point matching: {0}")]
    A2pm(#[from] mesa_a2pm::A2pmError),
    /// An input image is empty.
    #[error("image {0} is empty")]
    EmptyImage(usize),
    /// A field of the pipeline configuration is out of range, unknown or of the wrong type.
    #[error("invalid pipeline configuration: {field}: {message}")]
    InvalidConfig {
        /// The field, as a path in the JSON (`graph.delta_low`, `matcher.lambda`, `matchr`).
        field: String,
        /// What is wrong with it.
        message: String,
    },
    /// A pipeline configuration file could not be read, or its contents are invalid.
    #[error("{}: {message}", path.display())]
    ConfigFile {
        /// The file.
        path: PathBuf,
        /// What is wrong (names the field when one is at fault).
        message: String,
    },
    /// A mask file could not be read or is invalid.
    #[error(transparent)]
    Masks(#[from] mesa_masks::MaskError),
    /// An image file could not be read or written.
    #[error(transparent)]
    Image(#[from] mesa_image::ImageError),
    /// A pipeline option is out of range.
    #[error("option {option}: {message}")]
    InvalidOption {
        /// The option.
        option: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The learned-similarity model folder could not be loaded.
    #[cfg(feature = "models")]
    #[error("similarity model in {}: {source}", path.display())]
    Model {
        /// The model folder.
        path: PathBuf,
        /// Whether the caller named the folder (an option or `MESA_MODEL_DIR`) rather than the
        /// installation providing it.
        user_supplied: bool,
        /// The cause.
        source: Box<mesa_similarity::SimilarityError>,
    },
    /// A similarity backend could not be loaded.
    #[cfg(feature = "models")]
    #[error(transparent)]
    SimilarityBackend(Box<mesa_similarity::SimilarityError>),
    /// XFeat could not be loaded.
    #[cfg(feature = "models")]
    #[error(transparent)]
    XFeat(Box<mesa_xfeat::XFeatError>),
    /// LighterGlue could not be loaded.
    #[cfg(feature = "models")]
    #[error(transparent)]
    LighterGlue(Box<mesa_lightglue::LightGlueError>),
    /// MobileSAM could not be loaded.
    #[cfg(feature = "models")]
    #[error(transparent)]
    Sam(Box<mesa_sam::SamError>),
    /// A point-matcher model file the caller named could not be loaded.
    #[cfg(feature = "models")]
    #[error("point matcher {}: {source}", path.display())]
    PointMatcherFile {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: Box<mesa_xfeat::XFeatError>,
    },
    /// `DeviceKind::Cuda` was asked for on a machine without a CUDA device.
    #[error("no CUDA device is available")]
    CudaUnavailable,
    /// The pipeline's point matcher is in use by another call on this thread.
    #[error("the point matcher is already in use (re-entrant call)")]
    Busy,
}

#[cfg(feature = "models")]
impl From<mesa_similarity::SimilarityError> for MesaError {
    fn from(e: mesa_similarity::SimilarityError) -> Self {
        Self::SimilarityBackend(Box::new(e))
    }
}

#[cfg(feature = "models")]
impl From<mesa_xfeat::XFeatError> for MesaError {
    fn from(e: mesa_xfeat::XFeatError) -> Self {
        Self::XFeat(Box::new(e))
    }
}

#[cfg(feature = "models")]
impl From<mesa_lightglue::LightGlueError> for MesaError {
    fn from(e: mesa_lightglue::LightGlueError) -> Self {
        Self::LighterGlue(Box::new(e))
    }
}

#[cfg(feature = "models")]
impl From<mesa_sam::SamError> for MesaError {
    fn from(e: mesa_sam::SamError) -> Self {
        Self::Sam(Box::new(e))
    }
}

impl MesaError {
    /// The same error naming image `index` (0 or 1) where it names an image.
    pub fn for_image(self, index: usize) -> Self {
        match self {
            Self::Segment { source, .. } => Self::Segment {
                image: index,
                source,
            },
            Self::Graph { source, .. } => Self::Graph {
                image: index,
                source,
            },
            other => other,
        }
    }

    /// Whether the error comes from the caller's input (an image, a mask file, a configuration
    /// or an option) rather than from the installation (missing weights, no CUDA) or a bug.
    pub fn is_user_input(&self) -> bool {
        match self {
            Self::Graph { .. }
            | Self::EmptyImage(_)
            | Self::InvalidConfig { .. }
            | Self::ConfigFile { .. }
            | Self::Masks(_)
            | Self::Image(
                mesa_image::ImageError::EmptyFile { .. }
                | mesa_image::ImageError::Corrupt { .. }
                | mesa_image::ImageError::TruncatedImage { .. }
                | mesa_image::ImageError::ImageTooLarge { .. }
                | mesa_image::ImageError::UnsupportedImage { .. },
            )
            | Self::InvalidOption { .. }
            | Self::CudaUnavailable => true,
            #[cfg(feature = "models")]
            Self::Model { user_supplied, .. } => *user_supplied,
            #[cfg(feature = "models")]
            Self::PointMatcherFile { .. } => true,
            Self::Energy(e) => matches!(e, mesa_energy::EnergyError::InvalidConfig { .. }),
            _ => false,
        }
    }
}

/// Makes the similarity for one image pair from the two **graph-frame** images.
pub type SimilarityFactory =
    Box<dyn Fn(&RgbImage, &RgbImage) -> Result<Box<dyn AreaSimilarity>, CoreError>>;

/// Configuration of [`AreaMatcher`]: the JSON `{"graph": {…}, "matcher": {…}}` of
/// `mesa match --config`. A file may be partial: absent sections and absent fields take the
/// values of a base configuration (the `--preset`'s, [`AreaMatcherConfig::load_over`]); unknown
/// keys are refused at every level.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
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

    /// Checks every field of both sections (ranges, consistency), naming the first bad one as
    /// `graph.<field>` or `matcher.<field>` ([`MesaError::InvalidConfig`]).
    pub fn validate(&self) -> Result<(), MesaError> {
        use mesa_area_graph::AreaGraphError;
        self.graph.validate().map_err(|e| match e {
            AreaGraphError::InvalidField { field, message } => MesaError::InvalidConfig {
                field: format!("graph.{field}"),
                message,
            },
            other => MesaError::InvalidConfig {
                field: "graph".into(),
                message: other.to_string(),
            },
        })?;
        self.matcher.validate().map_err(|e| match e {
            mesa_energy::EnergyError::InvalidConfig {
                field,
                value,
                reason,
            } => MesaError::InvalidConfig {
                field: format!("matcher.{field}"),
                message: format!("{value}: {reason}"),
            },
            other => MesaError::InvalidConfig {
                field: "matcher".into(),
                message: other.to_string(),
            },
        })?;
        Ok(())
    }

    /// Parses and validates a JSON configuration over the defaults
    /// ([`Self::from_json_str_over`] with [`AreaMatcherConfig::default`]).
    pub fn from_json_str(text: &str) -> Result<Self, MesaError> {
        Self::from_json_str_over(text, &Self::default())
    }

    /// Parses and validates a JSON configuration; sections and fields it leaves out keep their
    /// values in `base`. Unknown keys, values of the wrong type and values out of range are
    /// [`MesaError::InvalidConfig`] naming the field.
    pub fn from_json_str_over(text: &str, base: &Self) -> Result<Self, MesaError> {
        let user: serde_json::Value =
            serde_json::from_str(text).map_err(|e| parse_error(text, e))?;
        let serde_json::Value::Object(sections) = &user else {
            return Err(MesaError::InvalidConfig {
                field: "(document)".into(),
                message: format!(
                    "expected a JSON object {{\"graph\": {{…}}, \"matcher\": {{…}}}}, got {user}"
                ),
            });
        };
        let mut merged = serde_json::to_value(base).map_err(|e| MesaError::InvalidConfig {
            field: "(base)".into(),
            message: e.to_string(),
        })?;
        for (key, value) in sections {
            match (merged.get_mut(key), value) {
                (Some(serde_json::Value::Object(into)), serde_json::Value::Object(fields)) => {
                    for (field, v) in fields {
                        into.insert(field.clone(), v.clone());
                    }
                }
                // Unknown sections and sections that are not objects are refused below, naming
                // the key.
                _ => return Err(parse_error(text, serde::de::Error::custom("not merged"))),
            }
        }
        let merged_text = merged.to_string();
        let config: Self =
            serde_json::from_value(merged).map_err(|e| parse_error(&merged_text, e))?;
        config.validate()?;
        Ok(config)
    }

    /// Reads, parses and validates a JSON configuration file over the defaults.
    pub fn load(path: &Path) -> Result<Self, MesaError> {
        Self::load_over(path, &Self::default())
    }

    /// Reads, parses and validates a JSON configuration file over `base`
    /// ([`Self::from_json_str_over`]); every error names the file ([`MesaError::ConfigFile`])
    /// and, when one is at fault, the field.
    pub fn load_over(path: &Path, base: &Self) -> Result<Self, MesaError> {
        let in_file = |message: String| MesaError::ConfigFile {
            path: path.to_path_buf(),
            message,
        };
        let text = std::fs::read_to_string(path).map_err(|e| in_file(e.to_string()))?;
        Self::from_json_str_over(&text, base).map_err(|e| in_file(e.to_string()))
    }
}

/// A parse error of a pipeline configuration, with the field at fault when it can be found:
/// serde's message names an unknown key but not the field of a value of the wrong type, so each
/// field of each section is tried alone.
fn parse_error(text: &str, e: serde_json::Error) -> MesaError {
    let message = e.to_string();
    let Ok(serde_json::Value::Object(top)) = serde_json::from_str::<serde_json::Value>(text) else {
        return MesaError::InvalidConfig {
            field: "(document)".into(),
            message: format!(
                "{message} (expected a JSON object {{\"graph\": {{…}}, \"matcher\": {{…}}}})"
            ),
        };
    };
    for key in top.keys() {
        if key != "graph" && key != "matcher" {
            return MesaError::InvalidConfig {
                field: key.clone(),
                message: "unknown key (expected `graph` and `matcher`)".into(),
            };
        }
    }
    for section in ["graph", "matcher"] {
        let Some(value) = top.get(section) else {
            continue;
        };
        let check = |v: serde_json::Value| -> Result<(), serde_json::Error> {
            if section == "graph" {
                serde_json::from_value::<AreaGraphConfig>(v).map(drop)
            } else {
                serde_json::from_value::<MatcherConfig>(v).map(drop)
            }
        };
        let serde_json::Value::Object(fields) = value else {
            return MesaError::InvalidConfig {
                field: section.into(),
                message: format!("expected an object, got {value}"),
            };
        };
        if check(value.clone()).is_ok() {
            continue;
        }
        for (key, v) in fields {
            let one = serde_json::Value::Object([(key.clone(), v.clone())].into_iter().collect());
            if let Err(e) = check(one) {
                return MesaError::InvalidConfig {
                    field: format!("{section}.{key}"),
                    message: e.to_string(),
                };
            }
        }
        if let Err(e) = check(value.clone()) {
            return MesaError::InvalidConfig {
                field: section.into(),
                message: e.to_string(),
            };
        }
    }
    MesaError::InvalidConfig {
        field: "(document)".into(),
        message,
    }
}

/// Area matches of one pair, boxes in each image's **image** frame (paper §3.4 output).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PairAreaMatches {
    /// Size of image 0.
    pub image0: Size,
    /// Size of image 1.
    pub image1: Size,
    /// The matches (`box0`/`box1` in image frames).
    pub matches: Vec<ImageAreaMatch>,
    /// Counts and per-stage timings (ms), including segmentation and graph building.
    pub stats: PairStats,
}

/// The MESA area matcher.
pub struct AreaMatcher {
    config: AreaMatcherConfig,
    matcher: GraphMatcher,
    similarity: SimilarityFactory,
}

impl AreaMatcher {
    /// A matcher with `config` (validated: [`AreaMatcherConfig::validate`]), scoring areas with
    /// similarities made by `similarity`.
    pub fn new(
        config: AreaMatcherConfig,
        similarity: SimilarityFactory,
    ) -> Result<Self, MesaError> {
        config.validate()?;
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

    /// The similarity of one pair, made by the matcher's factory from the two graph-frame
    /// images ([`PreparedPair::graph_images`]).
    pub fn similarity_for(
        &self,
        graph_image0: &RgbImage,
        graph_image1: &RgbImage,
    ) -> Result<Box<dyn AreaSimilarity>, CoreError> {
        (self.similarity)(graph_image0, graph_image1)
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
        let _span = tracing::info_span!("match_areas").entered();
        let t_total = Instant::now();
        let pair = self.prepare(image0, image1, masks0, masks1)?;
        let t = Instant::now();
        let mut similarity = self
            .similarity_for(&pair.graph_images.0, &pair.graph_images.1)
            .map_err(MesaError::Similarity)?;
        let prepare_ms = t.elapsed().as_secs_f64() * 1e3;
        let mut out = self.match_prepared(&pair, similarity.as_mut())?;
        out.stats.add_stage_ms("similarity_prepare", prepare_ms);
        out.stats
            .timings_ms
            .insert("total".into(), t_total.elapsed().as_secs_f64() * 1e3);
        Ok(out)
    }

    /// The first half of [`Self::match_areas`]: both Area Graphs and both graph-frame images,
    /// which every matcher with the same `graph` configuration can match
    /// ([`Self::match_prepared`]) with any similarity.
    pub fn prepare(
        &self,
        image0: &RgbImage,
        image1: &RgbImage,
        masks0: &Masks,
        masks1: &Masks,
    ) -> Result<PreparedPair, MesaError> {
        for (i, img) in [image0, image1].iter().enumerate() {
            if img.width() == 0 || img.height() == 0 {
                return Err(MesaError::EmptyImage(i));
            }
        }
        let t = Instant::now();
        let build = |image: usize, masks: &Masks, size: Size| {
            let _s = tracing::info_span!("graph", image).entered();
            AreaGraph::build_for_image(masks, size, &self.config.graph)
                .map_err(|source| MesaError::Graph { image, source })
        };
        let graphs = (
            build(0, masks0, image0.size())?,
            build(1, masks1, image1.size())?,
        );
        let graphs_ms = t.elapsed().as_secs_f64() * 1e3;
        let frame = self.config.graph.graph_frame;
        Ok(PreparedPair {
            graph_config: self.config.graph.clone(),
            image_sizes: (image0.size(), image1.size()),
            graph_images: (
                mesa_image::resize_bilinear(image0, frame),
                mesa_image::resize_bilinear(image1, frame),
            ),
            graphs,
            graphs_ms,
        })
    }

    /// The second half of [`Self::match_areas`]: matches the prepared graphs with
    /// `similarity` (made for `pair.graph_images`). The pair must have been prepared by a
    /// matcher with this matcher's `graph` configuration ([`MesaError::InvalidOption`]
    /// otherwise). `stats.timings_ms` holds the graphs' time and the matching stages; `total`
    /// is their sum.
    pub fn match_prepared(
        &self,
        pair: &PreparedPair,
        similarity: &mut dyn AreaSimilarity,
    ) -> Result<PairAreaMatches, MesaError> {
        if pair.graph_config != self.config.graph {
            return Err(MesaError::InvalidOption {
                option: "graph",
                message: "the pair was prepared with another Area Graph configuration".into(),
            });
        }
        let t = Instant::now();
        let result = self
            .matcher
            .match_graphs(&pair.graphs.0, &pair.graphs.1, similarity)?;
        let match_ms = t.elapsed().as_secs_f64() * 1e3;
        let frame = self.config.graph.graph_frame;
        let (size0, size1) = pair.image_sizes;
        let image0_from_graph = Affine2::resize(frame, size0);
        let image1_from_graph = Affine2::resize(frame, size1);
        let matches = result
            .matches
            .iter()
            .map(|m| ImageAreaMatch {
                box0: to_image(&image0_from_graph, &m.box0, size0),
                box1: to_image(&image1_from_graph, &m.box1, size1),
                energy: m.energy,
                similarity: m.similarity,
                directions: m.directions,
            })
            .collect();

        let mut timings = std::collections::BTreeMap::new();
        timings.insert("graphs".to_string(), pair.graphs_ms);
        timings.insert("similarity".to_string(), result.stats.timings_ms.similarity);
        timings.insert("cuts".to_string(), result.stats.timings_ms.cuts);
        timings.insert("refinement".to_string(), result.stats.timings_ms.refinement);
        timings.insert("total".to_string(), pair.graphs_ms + match_ms);
        let stats = PairStats::from_matcher(&result.stats, timings);
        Ok(PairAreaMatches {
            image0: size0,
            image1: size1,
            matches,
            stats,
        })
    }
}

/// One pair made ready for matching ([`AreaMatcher::prepare`]): its Area Graphs and its
/// graph-frame images, built once and matched by as many matchers as need them.
pub struct PreparedPair {
    graph_config: AreaGraphConfig,
    /// Image sizes (image frames) of image 0 and image 1.
    pub image_sizes: (Size, Size),
    /// Both images resized to the graph frame (what similarities are made for).
    pub graph_images: (RgbImage, RgbImage),
    /// The Area Graphs of image 0 and image 1.
    pub graphs: (AreaGraph, AreaGraph),
    /// Time spent building the graphs (ms).
    pub graphs_ms: f64,
}

fn to_image(image_from_graph: &Affine2, box_in_graph: &BoxF, image: Size) -> BoxF {
    image_from_graph.apply_box(box_in_graph).clamp_to(image)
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

#[cfg(test)]
mod tests {
    use super::*;

    fn full(graph: &str, matcher: &str) -> String {
        format!(r#"{{"graph": {{{graph}}}, "matcher": {{{matcher}}}}}"#)
    }

    fn field_of(text: &str) -> String {
        match AreaMatcherConfig::from_json_str(text) {
            Err(MesaError::InvalidConfig { field, .. }) => field,
            other => panic!("{text}: expected InvalidConfig, got {other:?}"),
        }
    }

    #[test]
    fn defaults_round_trip_and_validate() {
        let c = AreaMatcherConfig::default();
        let text = serde_json::to_string(&c).unwrap();
        assert_eq!(AreaMatcherConfig::from_json_str(&text).unwrap(), c);
        let partial =
            AreaMatcherConfig::from_json_str(&full(r#""delta_high": 0.9"#, r#""max_energy": 0.2"#))
                .unwrap();
        assert_eq!(partial.graph.delta_high, 0.9);
        assert_eq!(partial.matcher.max_energy, 0.2);
    }

    #[test]
    fn partial_files_keep_the_base_values() {
        let base = AreaMatcherConfig::preset("outdoor").unwrap();
        assert_ne!(base, AreaMatcherConfig::default());
        // No section at all: the base itself.
        assert_eq!(
            AreaMatcherConfig::from_json_str_over("{}", &base).unwrap(),
            base
        );
        // One field of one section: that field changes, everything else is the base's.
        let c = AreaMatcherConfig::from_json_str_over(r#"{"matcher": {"lambda": 0.25}}"#, &base)
            .unwrap();
        let mut expected = base.clone();
        expected.matcher.lambda = 0.25;
        assert_eq!(c, expected);
        let c = AreaMatcherConfig::from_json_str_over(r#"{"graph": {"delta_high": 0.9}}"#, &base)
            .unwrap();
        assert_eq!(c.matcher, base.matcher);
        assert_eq!(c.graph.delta_high, 0.9);
    }

    #[test]
    fn bad_values_name_section_and_field() {
        let cases = [
            (full("", r#""lambda": -1"#), "matcher.lambda"),
            (full("", r#""max_energy": 2"#), "matcher.max_energy"),
            (full(r#""min_area_size": -5"#, ""), "graph.min_area_size"),
            (
                full(r#""graph_frame": {"width": 0, "height": 480}"#, ""),
                "graph.graph_frame",
            ),
            (
                full(r#""graph_frame": {"width": 20000, "height": 20000}"#, ""),
                "graph.graph_frame",
            ),
            (
                full(r#""delta_low": 0.9, "delta_high": 0.5"#, ""),
                "graph.delta_low",
            ),
            (full(r#""kmeans_max_k": 0"#, ""), "graph.kmeans_max_k"),
            // Unknown keys, at the top and inside a section.
            (
                r#"{"graph": {}, "matcher": {}, "matchr": {}}"#.to_string(),
                "matchr",
            ),
            (full("", r#""lamda": 0.1"#), "matcher.lamda"),
            (full(r#""delta_lo": 0.1"#, ""), "graph.delta_lo"),
            // Wrong types.
            (full("", r#""lambda": "big""#), "matcher.lambda"),
            (
                full(r#""graph_frame": {"width": -5, "height": 480}"#, ""),
                "graph.graph_frame",
            ),
            // Not an object.
            ("[1, 2]".to_string(), "(document)"),
            (r#"{"graph": 3}"#.to_string(), "graph"),
        ];
        for (text, field) in cases {
            assert_eq!(field_of(&text), field, "{text}");
        }
    }

    #[test]
    fn file_errors_name_the_file_and_the_field() {
        let dir = std::env::temp_dir().join(format!("mesa-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("pipeline.json");
        std::fs::write(&p, full("", r#""lambda": -1"#)).unwrap();
        let e = AreaMatcherConfig::load(&p).unwrap_err().to_string();
        assert!(
            e.contains("pipeline.json") && e.contains("matcher.lambda"),
            "{e}"
        );
        let e = AreaMatcherConfig::load(&dir.join("absent.json"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("absent.json"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn matcher_refuses_a_bad_graph_config_before_any_pair() {
        let mut config = AreaMatcherConfig::default();
        config.graph.kmeans_max_k = 0;
        let factory: SimilarityFactory =
            Box::new(|_: &RgbImage, _: &RgbImage| Err(CoreError::backend("none", "never called")));
        match AreaMatcher::new(config, factory) {
            Err(MesaError::InvalidConfig { field, .. }) => assert_eq!(field, "graph.kmeans_max_k"),
            Err(e) => panic!("expected InvalidConfig, got {e}"),
            Ok(_) => panic!("accepted kmeans_max_k = 0"),
        }
    }
}
