//! `mesa match IMG0 IMG1`: area matches (design §7, §9), optionally with A2PM point matches.

use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::Arc;

use anyhow::Context;
use mesa::{
    A2pm, A2pmConfig, AreaMatcher, AreaMatcherConfig, DirectionRule, PairAreaMatches,
    SimilarityFactory,
};
use mesa_core::{AreaSimilarity, CoreError, Masks, PointMatcher, RgbImage, Segment, Size};
use mesa_masks::{viz, LoadOptions};
use mesa_similarity::backends::calibration_key;
use mesa_similarity::{
    CoverageConfig, CoverageSimilarity, DescriptorSimilarity, FeatureMode, LearnedModel,
    LearnedSimilarity, MatchShareConfig, MatchShareSimilarity, MaxSimilarity, ModelCard,
    PointMatchEvidence,
};
use serde::Serialize;
use tch::Device;

use crate::segmenters::SegmenterOptions;
use crate::Internal;

/// Similarity backends.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum SimilarityKind {
    /// The learned patch-activity head (paper §3.3), shipped under `models/`.
    Learned,
    /// Training-free coverage of mutual-NN XFeat patch matches ("MESA-free").
    Coverage,
    /// Cosine of pooled area descriptors (DesSim ablation).
    Descriptor,
    /// Training-free share of whole-image XFeat + LighterGlue matches that link the two areas
    /// (holds on wide baselines, where patch matches vanish).
    Lighterglue,
    /// `learned` and `lighterglue` together: the larger calibrated score of the two (precise
    /// patch evidence on small viewpoint changes, LighterGlue evidence on wide ones).
    Combined,
    /// `learned` (both directions); on a pair where it finds no area match (a wide baseline,
    /// where patch matches vanish) the pair is matched again with `combined` and the
    /// `consistent` direction rule.
    Auto,
}

/// `--directions` values.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum DirectionsArg {
    /// Only matches found in both directions (the paper's rule).
    Both,
    /// Matches found in either direction (the reference code's behaviour).
    Union,
    /// Both, then one-direction matches that neither repeat nor contradict a kept match.
    Consistent,
}

impl From<DirectionsArg> for DirectionRule {
    fn from(d: DirectionsArg) -> Self {
        match d {
            DirectionsArg::Both => DirectionRule::Both,
            DirectionsArg::Union => DirectionRule::Union,
            DirectionsArg::Consistent => DirectionRule::Consistent,
        }
    }
}

/// Feature modes of the similarity backends.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Features {
    /// One backbone pass per whole image; area descriptors resampled from the map.
    SharedMap,
    /// One backbone pass per area image (crop resized to the card's area size).
    PerArea,
}

/// Compute devices.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum DeviceKind {
    /// CUDA when available, else CPU.
    Auto,
    /// CPU.
    Cpu,
    /// CUDA (error when unavailable).
    Cuda,
}

/// Refinement choice (paper Table 6).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Refine {
    /// Global matching energy E_G (the paper).
    Global,
    /// argmin E_self only (ablation).
    #[value(name = "self")]
    SelfOnly,
}

/// Matcher options shared by `mesa match` and `mesa batch`.
#[derive(clap::Args, Debug, Clone)]
pub struct MatchOptions {
    /// Area similarity backend (default: the best one recorded in the shipped model card).
    #[arg(long, value_enum)]
    pub similarity: Option<SimilarityKind>,
    /// Learned-similarity model folder (weights + card.json).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Matcher preset: indoor, outdoor or driving.
    #[arg(long, default_value = "indoor")]
    pub preset: String,
    /// Full pipeline configuration (JSON: {"graph": …, "matcher": …}, both sections required;
    /// validated whole at load: unknown keys and values out of range are refused;
    /// graph.graph_frame at most 4096x4096); overrides --preset.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Refinement: global energy (paper) or E_self only (ablation).
    #[arg(long, value_enum, default_value = "global")]
    pub refine: Refine,
    /// Dense similarity: no ABN pruning (ablation).
    #[arg(long)]
    pub no_abn: bool,
    /// No graph: best-similarity match among all proper-size areas (ablation).
    #[arg(long)]
    pub dense_csd: bool,
    /// How the two directions' matches are combined: `both` (found in both directions, the
    /// paper's rule), `union` (either direction, the reference code's behaviour) or `consistent`
    /// (both, then one-direction matches that neither repeat nor contradict a kept one).
    /// Default: the preset's (or `--config`'s) rule.
    #[arg(long, value_enum)]
    pub directions: Option<DirectionsArg>,
    /// Same as `--directions union`.
    #[arg(long, conflicts_with = "directions")]
    pub union: bool,
    /// Where area descriptors come from: `shared-map` (one backbone pass per image, matches
    /// between the whole maps; fast) or `per-area` (one pass per area image, the paper's way).
    /// Default: the mode recorded as best in the model card.
    #[arg(long, value_enum)]
    pub features: Option<Features>,
    /// Learned similarity, shared-map features: pairs whose calibrated coverage is below this
    /// skip the head and score 0 (a cheap cascade; 0 = only pairs with no patch match at all
    /// skip it). In [0, 1].
    #[arg(long, default_value_t = mesa_similarity::backends::DEFAULT_GATE_MIN_COVERAGE,
          allow_negative_numbers = true,
          value_parser = parse_gate_coverage)]
    pub gate_coverage: f32,
    /// Learned similarity, shared-map features: per matcher query, the head re-scores only each
    /// area's this many best coverage candidates; the others keep their coverage score
    /// (0 = the head scores every pair through the gate). In 0..=65536.
    #[arg(long, default_value_t = mesa_similarity::backends::DEFAULT_HEAD_TOP_K,
          value_parser = |s: &str| crate::cmd_crop::count_in(s, 0, 65536))]
    pub head_top_k: usize,
    /// `--similarity lighterglue`: XFeat keypoints per graph-frame image for the LighterGlue
    /// pass, in 1..=16384.
    #[arg(long, default_value_t = DEFAULT_EVIDENCE_TOP_K,
          value_parser = clap::value_parser!(u32).range(1..=16384))]
    pub evidence_top_k: u32,
    /// `--similarity lighterglue`: weigh each match by LighterGlue's confidence instead of
    /// counting it once.
    #[arg(long)]
    pub evidence_weighted: bool,
    /// `--similarity lighterglue`: pseudo-count κ of the match share (match-weight units), in
    /// [0, 1000000].
    #[arg(long, default_value_t = mesa_similarity::point_matches::DEFAULT_MATCH_SHARE_KAPPA,
          allow_negative_numbers = true,
          value_parser = |s: &str| crate::cmd_crop::finite_in(s, 0.0, 1e6))]
    pub kappa: f32,
    /// `--similarity lighterglue`/`combined`: exponent γ of the box-agreement factor (how well
    /// each box, mapped by the similarity transform of the matches that link the two, covers
    /// the other box; 0 = the match share alone), in [0, 10].
    #[arg(long, default_value_t = mesa_similarity::point_matches::DEFAULT_BOX_CONSISTENCY,
          allow_negative_numbers = true,
          value_parser = |s: &str| crate::cmd_crop::finite_in(s, 0.0, 10.0))]
    pub box_consistency: f32,
    /// `--similarity lighterglue`/`combined`/`auto`: count a LighterGlue match in an area only
    /// when its point lies on the area's masks (within 2 graph-frame px), not anywhere in its box.
    #[arg(long)]
    pub evidence_pixels: bool,
    /// `--similarity lighterglue`/`combined`/`auto`: keep only the LighterGlue matches that agree
    /// with a fundamental matrix fitted by RANSAC (Sampson distance below this many graph-frame
    /// px; 0 = keep every match). In [0, 100].
    #[arg(long, default_value_t = 0.0,
          allow_negative_numbers = true,
          value_parser = |s: &str| crate::cmd_crop::finite_in(s, 0.0, 100.0))]
    pub evidence_ransac: f32,
    /// `--similarity auto`: the level of the source areas of the second (wide-baseline) attempt,
    /// in 0..=3 (level 0 smallest; the first attempt keeps the preset's, 1). Small areas seen
    /// tens of degrees apart rarely have a counterpart whose box overlaps theirs well.
    #[arg(long, default_value_t = DEFAULT_WIDE_SOURCE_LEVEL,
          value_parser = clap::value_parser!(u8).range(0..=3))]
    pub wide_source_level: u8,
    /// Segmenter for images without masks.
    #[command(flatten)]
    pub segmentation: SegmenterOptions,
    /// Compute device.
    #[arg(long, value_enum, default_value = "auto")]
    pub device: DeviceKind,
    /// Also match points inside the matched areas (A2PM with XFeat) and write `correspondences`.
    #[arg(long)]
    pub points: bool,
    /// Keypoints per crop for --points, in 1..=16384.
    #[arg(long, default_value_t = 2048, value_parser = crate::cmd_features::parse_top_k)]
    pub top_k: usize,
    /// With --points: the point matcher inside the crops: `xfeat-lighterglue` (XFeat keypoints
    /// matched by LighterGlue), `xfeat` (XFeat mutual nearest neighbours) or `torchscript:PATH`
    /// (a TorchScript module `forward(image0, image1) -> (N, 4|5)`, see docs/a2pm.md).
    #[arg(long, default_value = "xfeat-lighterglue")]
    pub matcher: String,
    /// With --points: also match the whole images when the matched areas cover less than this
    /// share of either image (global match collection, design §8; 0 = never). In [0, 1].
    #[arg(long, default_value_t = mesa::GLOBAL_COLLECT_BELOW,
          allow_negative_numbers = true,
          value_parser = crate::cmd_crop::unit_interval)]
    pub global_collect: f32,
    /// With --points: drop the matches of areas that disagree with the fundamental matrix fitted
    /// to all areas' matches (geometric area filter, design §8).
    #[arg(long)]
    pub geo_filter: bool,
}

/// `--gate-coverage`: a finite number in [0, 1].
fn parse_gate_coverage(s: &str) -> Result<f32, String> {
    crate::cmd_crop::unit_interval(s)
        .map_err(|_| format!("--gate-coverage {s}: must lie in [0, 1]"))
}

/// Arguments of `mesa match`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// First image.
    pub image0: PathBuf,
    /// Second image.
    pub image1: PathBuf,
    /// Masks of the first image (SAM folder, COCO RLE JSON, label PNG or .npy).
    #[arg(long, requires = "masks1")]
    pub masks0: Option<PathBuf>,
    /// Masks of the second image.
    #[arg(long, requires = "masks0")]
    pub masks1: Option<PathBuf>,
    /// Matcher options.
    #[command(flatten)]
    pub options: MatchOptions,
    /// Output JSON (its folder is created; checked before any work, written atomically).
    #[arg(long)]
    pub out: PathBuf,
    /// Side-by-side PNG of the matches.
    #[arg(long)]
    pub viz: Option<PathBuf>,
}

#[derive(Serialize)]
struct ImageInfo {
    path: String,
    width: u32,
    height: u32,
}

#[derive(Serialize)]
struct Output<'a> {
    image0: ImageInfo,
    image1: ImageInfo,
    similarity: &'a str,
    matches: &'a [mesa::AreaMatch],
    stats: &'a mesa::PairStats,
    #[serde(skip_serializing_if = "Option::is_none")]
    correspondences: Option<Vec<[f32; 5]>>,
    /// With --points: how the correspondences were made.
    #[serde(skip_serializing_if = "Option::is_none")]
    points: Option<PointsInfo>,
}

/// A2PM facts of one pair (with --points).
#[derive(Serialize)]
struct PointsInfo {
    /// Share of image 0 / image 1 covered by the matched area boxes.
    cover0: f32,
    cover1: f32,
    /// Whole-image matches added by global collection (0 when it did not run).
    global_matches: usize,
    /// Matches inside areas, before merging.
    area_matches: usize,
    /// Area matches whose point matches the geometric filter dropped (indices into `matches`).
    rejected_areas: Vec<usize>,
    /// Area matches not point-matched because a crop would be under 32 px on a side (areas of
    /// images with an extreme aspect ratio; indices into `matches`).
    skipped_areas: Vec<usize>,
}

/// The project's shipped model folder.
pub fn default_model_dir() -> PathBuf {
    let root = option_env!("MESA_PROJECT_ROOT")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("."));
    std::env::var_os("MESA_MODEL_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join(mesa_core::DEFAULT_SIMILARITY_MODEL_DIR))
}

/// Default `--evidence-top-k`.
pub const DEFAULT_EVIDENCE_TOP_K: u32 = 2048;

/// The backend the card says scores best (`best_backend`), else coverage.
fn default_similarity(card: &ModelCard) -> SimilarityKind {
    match card.best_backend.as_str() {
        "learned" => SimilarityKind::Learned,
        "descriptor" => SimilarityKind::Descriptor,
        "lighterglue" => SimilarityKind::Lighterglue,
        "combined" => SimilarityKind::Combined,
        "auto" => SimilarityKind::Auto,
        _ => SimilarityKind::Coverage,
    }
}

/// The point matcher named by `--matcher`.
pub fn point_matcher(
    name: &str,
    top_k: usize,
    dev: Device,
) -> anyhow::Result<Box<dyn PointMatcher>> {
    Ok(match name.strip_prefix("torchscript:") {
        Some(path) => Box::new(
            mesa_xfeat::TorchScriptMatcher::load(Path::new(path), dev)
                .with_context(|| format!("--matcher {name}"))?,
        ),
        None if name == "xfeat" => {
            let mut m = mesa_xfeat::XFeatMatcher::new(mesa_xfeat::XFeat::load(None, dev)?);
            m.top_k = top_k;
            Box::new(m)
        }
        None if name == "xfeat-lighterglue" => {
            let mut m = mesa_lightglue::XFeatLighterGlue::load(None, None, dev)?;
            m.top_k = top_k;
            Box::new(m)
        }
        None => anyhow::bail!(
            "--matcher {name}: expected `xfeat-lighterglue`, `xfeat` or `torchscript:PATH`"
        ),
    })
}

fn device(kind: DeviceKind) -> anyhow::Result<Device> {
    Ok(match kind {
        DeviceKind::Auto => Device::cuda_if_available(),
        DeviceKind::Cpu => Device::Cpu,
        DeviceKind::Cuda => {
            if !tch::Cuda::is_available() {
                anyhow::bail!("--device cuda: no CUDA device is available");
            }
            Device::Cuda(0)
        }
    })
}

/// Loads the masks of one image, in the graph frame.
pub fn load_masks(path: &Path, image: &RgbImage, frame: Size) -> anyhow::Result<Masks> {
    let opts = LoadOptions {
        graph_frame: Some(frame),
        expected_image_size: Some(image.size()),
        ..LoadOptions::default()
    };
    Ok(mesa_masks::load(path, &opts)?.masks)
}

/// Builds the similarity factory for `kind` (backbone and head warmed up for `graph_frame`;
/// the learned cascade is `(gate_coverage, head_top_k)`).
///
/// The backbone and model are shared by the factory's similarities within one thread (tch
/// tensors are not `Sync`); `mesa batch` builds one pipeline per worker thread.
#[allow(clippy::arc_with_non_send_sync)]
pub fn similarity_factory(
    kind: SimilarityKind,
    model_dir: &Path,
    card: &ModelCard,
    dev: Device,
    mode: FeatureMode,
    graph_frame: Size,
    options: &MatchOptions,
) -> anyhow::Result<SimilarityFactory> {
    let (gate_coverage, head_top_k) = (options.gate_coverage, options.head_top_k);
    if !(0.0..=1.0).contains(&gate_coverage) {
        anyhow::bail!("--gate-coverage {gate_coverage}: must lie in [0, 1]");
    }
    // Every backend's calibration (raw score → [0, 1] with true ≈ 1, false ≈ 0) is fitted on
    // validation pairs and stored in the model card.
    let area = card.area;
    let coverage = CoverageConfig {
        calibration: card.matcher_calibration_for(&calibration_key("coverage", mode)),
        ..card.coverage
    };
    let descriptor_calibration = card.matcher_calibration_for(&calibration_key("descriptor", mode));
    // The dense backbone of the learned, coverage and descriptor backends, loaded only for them.
    let load_backbone = || -> anyhow::Result<_> {
        let weights = mesa_similarity::xfeat::default_weights();
        let backbone = Arc::new(mesa_similarity::xfeat::load(&weights, dev)?);
        // One-time libtorch set-up at load time rather than inside the first pair's timings.
        backbone.warm_up(graph_frame.width, graph_frame.height)?;
        Ok(backbone)
    };
    let backend = |e: mesa_similarity::SimilarityError| CoreError::Backend {
        backend: "similarity".into(),
        message: e.to_string(),
    };
    Ok(match kind {
        SimilarityKind::Lighterglue => lighterglue_factory(card, dev, graph_frame, options)?,
        // `Auto`'s two attempts are assembled by `Pipeline::new`; alone it scores as `combined`.
        SimilarityKind::Auto | SimilarityKind::Combined => {
            let learned = similarity_factory(
                SimilarityKind::Learned,
                model_dir,
                card,
                dev,
                mode,
                graph_frame,
                options,
            )?;
            let lighterglue = lighterglue_factory(card, dev, graph_frame, options)?;
            combined_factory(Rc::new(learned), lighterglue)
        }
        SimilarityKind::Learned => {
            let backbone = load_backbone()?;
            let model = Arc::new(LearnedModel::load(model_dir, dev).with_context(|| {
                format!(
                    "loading the learned similarity from {}",
                    model_dir.display()
                )
            })?);
            model.warm_up(16)?;
            Box::new(move |i0: &RgbImage, i1: &RgbImage| {
                let mut s =
                    LearnedSimilarity::new(Arc::clone(&backbone), Arc::clone(&model), i0, i1, mode)
                        .map_err(backend)?;
                s.gate_min_coverage = gate_coverage;
                s.head_top_k = head_top_k;
                Ok(Box::new(s) as Box<dyn AreaSimilarity>)
            })
        }
        SimilarityKind::Coverage => {
            let backbone = load_backbone()?;
            Box::new(move |i0: &RgbImage, i1: &RgbImage| {
                let s =
                    CoverageSimilarity::new(Arc::clone(&backbone), i0, i1, area, mode, coverage)
                        .map_err(backend)?;
                Ok(Box::new(s) as Box<dyn AreaSimilarity>)
            })
        }
        SimilarityKind::Descriptor => {
            let backbone = load_backbone()?;
            Box::new(move |i0: &RgbImage, i1: &RgbImage| {
                let s = DescriptorSimilarity::new(
                    Arc::clone(&backbone),
                    i0,
                    i1,
                    area,
                    mode,
                    descriptor_calibration,
                )
                .map_err(backend)?;
                Ok(Box::new(s) as Box<dyn AreaSimilarity>)
            })
        }
    })
}

/// The `combined` similarity: the larger score of `learned` (shared, so that `auto` loads the
/// backbone and head once for both of its attempts) and `lighterglue`.
fn combined_factory(
    learned: Rc<SimilarityFactory>,
    lighterglue: SimilarityFactory,
) -> SimilarityFactory {
    Box::new(move |i0: &RgbImage, i1: &RgbImage| {
        let parts = vec![(*learned)(i0, i1)?, lighterglue(i0, i1)?];
        Ok(Box::new(MaxSimilarity::new(parts, "combined")?) as Box<dyn AreaSimilarity>)
    })
}

/// The `lighterglue` similarity: one XFeat + LighterGlue pass per pair on the graph-frame images
/// (no dense backbone), scored by [`MatchShareSimilarity`].
fn lighterglue_factory(
    card: &ModelCard,
    dev: Device,
    graph_frame: Size,
    options: &MatchOptions,
) -> anyhow::Result<SimilarityFactory> {
    let config = MatchShareConfig {
        kappa: options.kappa,
        calibration: card.matcher_calibration_for("lighterglue"),
        box_consistency: options.box_consistency,
        area_pixels: options.evidence_pixels,
        ..MatchShareConfig::default()
    };
    config.validate().map_err(|e| {
        anyhow::anyhow!(
            "--kappa {} / --box-consistency {}: {e}",
            options.kappa,
            options.box_consistency
        )
    })?;
    let mut matcher = mesa_lightglue::XFeatLighterGlue::load(None, None, dev)?;
    matcher.top_k = options.evidence_top_k as usize;
    matcher.warm_up(graph_frame)?;
    let weighted = options.evidence_weighted;
    let ransac_px = options.evidence_ransac;
    Ok(Box::new(move |i0: &RgbImage, i1: &RgbImage| {
        let backend = |message: String| CoreError::Backend {
            backend: "lighterglue".into(),
            message,
        };
        let mut m = matcher
            .match_images(i0, i1)
            .map_err(|e| backend(e.to_string()))?;
        if ransac_px > 0.0 {
            // A fixed seed: the same pair always gives the same evidence.
            if let Some((_, inlier)) =
                mesa_a2pm::geometric::ransac_fundamental(&m, ransac_px as f64, 1000, 0)
            {
                let mut keep = inlier.into_iter();
                m.retain(|_| keep.next().unwrap_or(false));
            }
        }
        let evidence = PointMatchEvidence::new(
            m.iter().map(|c| [c.x0, c.y0]).collect(),
            m.iter().map(|c| [c.x1, c.y1]).collect(),
            m.iter()
                .map(|c| {
                    if weighted {
                        c.score.clamp(0.0, 1.0)
                    } else {
                        1.0
                    }
                })
                .collect(),
        )
        .map_err(|e| backend(e.to_string()))?
        .with_frames(i0.size(), i1.size());
        let s = MatchShareSimilarity::new(evidence, config, "lighterglue")
            .map_err(|e| backend(e.to_string()))?;
        Ok(Box::new(s) as Box<dyn AreaSimilarity>)
    }))
}

/// The pipeline configuration from the arguments, validated as a whole (a `--config` file:
/// unknown keys, wrong types and values out of range are refused naming the file and the field).
fn pipeline_config(args: &MatchOptions) -> anyhow::Result<AreaMatcherConfig> {
    let mut config = match &args.config {
        Some(p) => AreaMatcherConfig::load(p).context("--config")?,
        None => AreaMatcherConfig::preset(&args.preset)
            .with_context(|| format!("--preset {}", args.preset))?,
    };
    let m = &mut config.matcher;
    m.refine_self |= args.refine == Refine::SelfOnly;
    m.no_abn |= args.no_abn;
    m.dense_csd |= args.dense_csd;
    if args.union {
        m.directions = DirectionRule::Union;
    }
    if let Some(d) = args.directions {
        m.directions = d.into();
    }
    config.validate().map_err(|e| match &args.config {
        Some(p) => anyhow::Error::new(e).context(format!("--config {}", p.display())),
        None => anyhow::Error::new(e),
    })?;
    Ok(config)
}

/// Default `--wide-source-level` (see `docs/similarity.md`, "Wide baselines").
pub const DEFAULT_WIDE_SOURCE_LEVEL: u8 = 2;

/// A prepared pipeline: configuration, similarity backend and (optionally) the point matcher,
/// loaded once and reused for every pair.
pub struct Pipeline {
    matcher: AreaMatcher,
    /// `--similarity auto`: the `combined` + `consistent` matcher for pairs the first finds
    /// nothing on.
    fallback: Option<AreaMatcher>,
    frame: Size,
    kind: SimilarityKind,
    points: Option<Box<dyn PointMatcher>>,
    /// Loaded on the first image without masks (never when every pair brings its masks).
    segmenter: Option<Box<dyn Segment>>,
    segmentation: SegmenterOptions,
    device: Device,
    segmenter_tag: String,
    mask_cache: Option<PathBuf>,
    global_collect: f32,
    geo_filter: bool,
}

/// One matched pair: the §9 JSON and what it was made from.
pub struct PairOutput {
    /// The JSON text (design §9).
    pub json: String,
    /// The matches.
    pub result: PairAreaMatches,
    /// The two images.
    pub images: (RgbImage, RgbImage),
}

impl Pipeline {
    /// Loads everything `options` asks for.
    pub fn new(options: &MatchOptions) -> anyhow::Result<Self> {
        let config = pipeline_config(options)?;
        let frame = config.graph.graph_frame;
        let model_dir = options.model.clone().unwrap_or_else(default_model_dir);
        let card = ModelCard::load(&model_dir).with_context(|| {
            format!(
                "reading the similarity model card in {}",
                model_dir.display()
            )
        })?;
        let kind = options
            .similarity
            .unwrap_or_else(|| default_similarity(&card));
        let dev = device(options.device)?;
        let mode = match options.features {
            Some(Features::SharedMap) => FeatureMode::SharedMap,
            Some(Features::PerArea) => FeatureMode::PerArea,
            None => card.best_feature_mode,
        };
        let (factory, fallback) = if kind == SimilarityKind::Auto {
            // One learned backend (backbone + head loaded once) for both attempts.
            let learned = Rc::new(similarity_factory(
                SimilarityKind::Learned,
                &model_dir,
                &card,
                dev,
                mode,
                frame,
                options,
            )?);
            let first = Rc::clone(&learned);
            let first: SimilarityFactory =
                Box::new(move |i0: &RgbImage, i1: &RgbImage| (*first)(i0, i1));
            let lighterglue = lighterglue_factory(&card, dev, frame, options)?;
            let mut wide = config.clone();
            if options.directions.is_none() && !options.union {
                wide.matcher.directions = DirectionRule::Consistent;
            }
            wide.graph.source_level = options.wide_source_level;
            wide.matcher.source_level = options.wide_source_level;
            let wide = AreaMatcher::new(wide, combined_factory(learned, lighterglue))?;
            (first, Some(wide))
        } else {
            let factory = similarity_factory(kind, &model_dir, &card, dev, mode, frame, options)?;
            (factory, None)
        };
        let matcher = AreaMatcher::new(config, factory)?;
        let points = if options.points {
            Some(point_matcher(&options.matcher, options.top_k, dev)?)
        } else {
            None
        };
        Ok(Self {
            matcher,
            fallback,
            frame,
            kind,
            points,
            segmenter: None,
            segmentation: options.segmentation.clone(),
            device: dev,
            segmenter_tag: options.segmentation.cache_tag(frame),
            mask_cache: None,
            global_collect: options.global_collect,
            geo_filter: options.geo_filter,
        })
    }

    /// Matches one pair; `masks` = `None` segments with the built-in segmenter.
    pub fn run_pair(
        &mut self,
        image0_path: &Path,
        image1_path: &Path,
        masks: Option<(&Path, &Path)>,
    ) -> anyhow::Result<PairOutput> {
        let image0 = viz::load_rgb(image0_path)?;
        let image1 = viz::load_rgb(image1_path)?;
        let t = std::time::Instant::now();
        let (masks0, masks1, segmented) = match masks {
            Some((m0, m1)) => (
                load_masks(m0, &image0, self.frame)?,
                load_masks(m1, &image1, self.frame)?,
                false,
            ),
            None => (
                self.cached_masks(image0_path, &image0)?,
                self.cached_masks(image1_path, &image1)?,
                true,
            ),
        };
        let masks_ms = t.elapsed().as_secs_f64() * 1e3;
        let mut result: PairAreaMatches = self
            .matcher
            .match_areas(&image0, &image1, &masks0, &masks1)?;
        let mut used_fallback = false;
        if let Some(wide) = self.fallback.as_ref().filter(|_| result.matches.is_empty()) {
            let _span = tracing::info_span!("auto_fallback").entered();
            let first_ms = result.stats.timings_ms.get("total").copied().unwrap_or(0.0);
            let mut r = wide.match_areas(&image0, &image1, &masks0, &masks1)?;
            r.stats.timings_ms.insert("first_attempt".into(), first_ms);
            if let Some(total) = r.stats.timings_ms.get_mut("total") {
                *total += first_ms;
            }
            result = r;
            used_fallback = true;
        }
        if segmented {
            result
                .stats
                .timings_ms
                .insert("segmentation".into(), masks_ms);
            if let Some(total) = result.stats.timings_ms.get_mut("total") {
                *total += masks_ms;
            }
        }
        let mut points_info = None;
        let correspondences = match self.points.as_mut() {
            Some(point_matcher) => {
                let started = std::time::Instant::now();
                let config = A2pmConfig {
                    global_collect_below: self.global_collect,
                    geometric_filter: self.geo_filter.then(Default::default),
                    ..A2pmConfig::default()
                };
                let points = A2pm::new(config).match_points(
                    &image0,
                    &image1,
                    &result,
                    point_matcher.as_mut(),
                )?;
                result
                    .stats
                    .timings_ms
                    .insert("points".into(), started.elapsed().as_secs_f64() * 1e3);
                points_info = Some(PointsInfo {
                    cover0: points.cover.0,
                    cover1: points.cover.1,
                    global_matches: points.global.as_ref().map_or(0, |g| g.len()),
                    area_matches: points
                        .per_area
                        .iter()
                        .map(|a| a.correspondences.len())
                        .sum(),
                    rejected_areas: points.rejected_areas.clone(),
                    skipped_areas: points.skipped_areas.clone(),
                });
                Some(
                    points
                        .merged
                        .iter()
                        .map(|c| [c.x0, c.y0, c.x1, c.y1, c.score])
                        .collect(),
                )
            }
            None => None,
        };
        let out = Output {
            image0: ImageInfo {
                path: crate::cmd_crop::absolute(image0_path).display().to_string(),
                width: image0.width(),
                height: image0.height(),
            },
            image1: ImageInfo {
                path: crate::cmd_crop::absolute(image1_path).display().to_string(),
                width: image1.width(),
                height: image1.height(),
            },
            similarity: match (self.kind, used_fallback) {
                (SimilarityKind::Auto, true) => "auto:combined",
                (SimilarityKind::Auto, false) => "auto:learned",
                _ => self.similarity_name(),
            },
            matches: &result.matches,
            stats: &result.stats,
            correspondences,
            points: points_info,
        };
        let json = serde_json::to_string_pretty(&out).map_err(|e| Internal(e.to_string()))? + "\n";
        tracing::info!(timings_ms = ?result.stats.timings_ms, "stage timings");
        Ok(PairOutput {
            json,
            result,
            images: (image0, image1),
        })
    }

    /// The similarity backend in use.
    pub fn similarity_name(&self) -> &'static str {
        match self.kind {
            SimilarityKind::Learned => "learned",
            SimilarityKind::Coverage => "coverage",
            SimilarityKind::Descriptor => "descriptor",
            SimilarityKind::Lighterglue => "lighterglue",
            SimilarityKind::Combined => "combined",
            SimilarityKind::Auto => "auto",
        }
    }

    /// Keeps each segmented image's masks in `dir` (COCO RLE JSON named by the image file's
    /// content hash and the segmenter settings), so an image in many pairs is segmented once and
    /// a resumed batch segments nothing twice.
    pub fn with_mask_cache(mut self, dir: PathBuf) -> Self {
        self.mask_cache = Some(dir);
        self
    }

    /// The segmenter, loaded on first use.
    fn segmenter(&mut self) -> anyhow::Result<&dyn Segment> {
        let s = match self.segmenter.take() {
            Some(s) => s,
            None => self.segmentation.load(self.frame, self.device)?,
        };
        Ok(&**self.segmenter.insert(s))
    }

    /// The masks of `image` (read from `path`): from the mask cache when there, else segmented
    /// (and stored there when there is a cache).
    fn cached_masks(&mut self, path: &Path, image: &RgbImage) -> anyhow::Result<Masks> {
        let segment = |s: &dyn Segment| {
            s.segment_image(image)
                .map_err(|e| anyhow::anyhow!("segmenting {}: {e}", path.display()))
        };
        let Some(dir) = self.mask_cache.clone() else {
            return segment(self.segmenter()?);
        };
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        let file = dir.join(format!(
            "{}-{}.json",
            crate::content_hash(&bytes),
            self.segmenter_tag
        ));
        if file.is_file() {
            match load_masks(&file, image, self.frame) {
                Ok(m) => return Ok(m),
                Err(e) => tracing::warn!("mask cache {}: {e:#}; segmenting again", file.display()),
            }
        }
        let masks = segment(self.segmenter()?)?;
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let tmp = file.with_extension(format!("tmp{}", std::process::id()));
        mesa_masks::write_coco_rle_json(&tmp, &masks)
            .with_context(|| format!("writing {}", tmp.display()))?;
        std::fs::rename(&tmp, &file)
            .with_context(|| format!("renaming {} to {}", tmp.display(), file.display()))?;
        Ok(masks)
    }
}

/// An output file reserved before the work: its folder exists and a temporary file next to it
/// is open for writing; [`AtomicOut::commit`] writes it and renames it over the target. Dropped
/// uncommitted, it removes the temporary file.
pub struct AtomicOut {
    target: PathBuf,
    tmp: PathBuf,
    file: Option<std::fs::File>,
}

impl AtomicOut {
    /// Reserves `target` (`flag` names the option in errors): refuses a folder, creates the
    /// parent folder, opens `<stem>.tmp<pid>.<ext>` next to it.
    pub fn reserve(target: &Path, flag: &str) -> anyhow::Result<Self> {
        if target.is_dir() {
            anyhow::bail!(
                "{flag} {}: the path is a folder, not a file",
                target.display()
            );
        }
        let name = target
            .file_name()
            .with_context(|| format!("{flag} {}: not a file name", target.display()))?;
        if let Some(parent) = target.parent().filter(|p| !p.as_os_str().is_empty()) {
            if parent.exists() && !parent.is_dir() {
                anyhow::bail!(
                    "{flag} {}: {} is a file, not a folder",
                    target.display(),
                    parent.display()
                );
            }
            std::fs::create_dir_all(parent).with_context(|| {
                format!("{flag} {}: creating {}", target.display(), parent.display())
            })?;
        }
        // `name.tmp<pid>.ext`: the extension stays last (image writers choose the format by it).
        let mut tmp_name = Path::new(name).file_stem().unwrap_or(name).to_os_string();
        tmp_name.push(format!(".tmp{}", std::process::id()));
        if let Some(ext) = Path::new(name).extension() {
            tmp_name.push(".");
            tmp_name.push(ext);
        }
        let tmp = target.with_file_name(tmp_name);
        let file = std::fs::File::create(&tmp).with_context(|| {
            format!(
                "{flag} {}: cannot write next to it ({})",
                target.display(),
                tmp.display()
            )
        })?;
        Ok(Self {
            target: target.to_path_buf(),
            tmp,
            file: Some(file),
        })
    }

    /// Writes `contents` to the temporary file and renames it to the target.
    pub fn commit(self, contents: &[u8]) -> anyhow::Result<()> {
        self.commit_with(|tmp| {
            std::fs::write(tmp, contents).with_context(|| format!("writing {}", tmp.display()))
        })
    }

    /// Lets `write` write the temporary file (by its path), then renames it to the target.
    pub fn commit_with(
        mut self,
        write: impl FnOnce(&Path) -> anyhow::Result<()>,
    ) -> anyhow::Result<()> {
        drop(self.file.take());
        let written = write(&self.tmp);
        if written.is_err() {
            let _ = std::fs::remove_file(&self.tmp);
        }
        written?;
        std::fs::rename(&self.tmp, &self.target).map_err(|e| {
            let _ = std::fs::remove_file(&self.tmp);
            anyhow::anyhow!(
                "renaming {} to {}: {e}",
                self.tmp.display(),
                self.target.display()
            )
        })
    }
}

impl Drop for AtomicOut {
    fn drop(&mut self) {
        // Still holding the file: never committed (an error on the way); leave no temporary.
        if self.file.is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Runs `mesa match`.
pub fn run(args: Args) -> anyhow::Result<()> {
    // The outputs are checked before any work (model loading, matching).
    let out_file = AtomicOut::reserve(&args.out, "--out")?;
    let viz_file = args
        .viz
        .as_deref()
        .map(|p| AtomicOut::reserve(p, "--viz"))
        .transpose()?;
    let mut pipeline = Pipeline::new(&args.options)?;
    let masks = match (&args.masks0, &args.masks1) {
        (Some(m0), Some(m1)) => Some((m0.as_path(), m1.as_path())),
        _ => None,
    };
    let out = pipeline.run_pair(&args.image0, &args.image1, masks)?;
    out_file.commit(out.json.as_bytes())?;
    let r = &out.result;
    println!(
        "{} matches ({} similarity; nodes {}/{}, {} similarities computed, {} pruned) -> {}",
        r.matches.len(),
        pipeline.similarity_name(),
        r.stats.nodes0,
        r.stats.nodes1,
        r.stats.similarity_calls,
        r.stats.pruned,
        args.out.display()
    );
    if let (Some(p), Some(viz_file)) = (&args.viz, viz_file) {
        let canvas = crate::viz_match::side_by_side(&out.images.0, &out.images.1, &r.matches);
        viz_file.commit_with(|tmp| crate::viz_match::save_png(tmp, &canvas))?;
        println!("viz: {}", p.display());
    }
    Ok(())
}
