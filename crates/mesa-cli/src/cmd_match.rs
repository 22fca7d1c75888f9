//! `mesa match IMG0 IMG1`: area matches (paper §3), optionally with A2PM point matches
//! (paper §3.5). The pipeline itself is `mesa::Pipeline`; this module parses the options,
//! handles mask files and the mask cache, and writes the match file.

use std::path::PathBuf;

use anyhow::Context;
use mesa::{
    AreaMatcherConfig, DeviceKind, DirectionRule, EvidenceMatcher, EvidenceOptions,
    PipelineOptions, PointMatcherKind, PointOptions, SimilarityKind,
};
use mesa_similarity::FeatureMode;

use crate::atomic_out::AtomicOut;
use crate::pair_runner::PairRunner;
use crate::segmenters::SegmenterArgs;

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

/// Matcher presets (`mesa_energy::MatcherConfig::preset`).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preset {
    /// Indoor scenes (ScanNet-like).
    Indoor,
    /// Outdoor scenes (MegaDepth-like).
    Outdoor,
    /// Driving scenes (KITTI-like).
    Driving,
}

impl Preset {
    /// The preset's name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Indoor => "indoor",
            Self::Outdoor => "outdoor",
            Self::Driving => "driving",
        }
    }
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

/// Help heading of the options a newcomer needs first (masks, backend, A2PM).
const MAIN: &str = "Matching";
/// Help heading of the tuning knobs and the paper's ablations.
const TUNING: &str = "Tuning and ablations";

/// Matcher options shared by `mesa match` and `mesa batch`. Every default comes from
/// `mesa::defaults`.
#[derive(clap::Args, Debug, Clone)]
pub struct MatchOptions {
    /// Area similarity backend: `auto` (the default: `learned`, then `combined` with
    /// wide-baseline settings on pairs it leaves empty), `learned`, `combined`, `lighterglue`,
    /// `coverage` or `descriptor`.
    #[arg(long, value_enum, help_heading = MAIN)]
    pub similarity: Option<SimilarityKind>,
    /// Segmenter for images without masks.
    #[command(flatten)]
    pub segmentation: SegmenterArgs,
    /// Also match points inside the matched areas (A2PM) and write `correspondences`.
    #[arg(long, help_heading = MAIN)]
    pub points: bool,
    /// With --points: the point matcher inside the crops: `xfeat-lighterglue` (the default;
    /// XFeat keypoints matched by LighterGlue), `aliked-lightglue` (ALIKED keypoints, longer
    /// side resized to 1024, matched by LightGlue), `xfeat` (XFeat mutual nearest neighbours)
    /// or `torchscript:PATH` (a TorchScript module `forward(image0, image1) -> (N, 4|5)`, see
    /// docs/a2pm.md).
    #[arg(long, value_parser = parse_point_matcher, help_heading = MAIN)]
    pub matcher: Option<PointMatcherKind>,
    /// Matcher preset.
    #[arg(long, value_enum, default_value = mesa::defaults::PRESET, help_heading = MAIN)]
    pub preset: Preset,
    /// Compute device.
    #[arg(long, value_enum, default_value = "auto", help_heading = MAIN)]
    pub device: DeviceKind,

    /// Learned-similarity model folder (weights + card.json).
    #[arg(long, help_heading = TUNING)]
    pub model: Option<PathBuf>,
    /// Pipeline configuration (JSON: {"graph": …, "matcher": …}; absent sections and fields take
    /// the --preset's values;
    /// validated whole at load: unknown keys and values out of range are refused;
    /// graph.graph_frame at most 4096x4096).
    #[arg(long, help_heading = TUNING)]
    pub config: Option<PathBuf>,
    /// Refinement: global energy (paper) or E_self only (ablation).
    #[arg(long, value_enum, default_value = "global", help_heading = TUNING)]
    pub refine: Refine,
    /// Dense similarity: no ABN pruning (ablation).
    #[arg(long, help_heading = TUNING)]
    pub no_abn: bool,
    /// No graph: best-similarity match among all proper-size areas (ablation).
    #[arg(long, help_heading = TUNING)]
    pub dense_csd: bool,
    /// How the two directions' matches are combined: `both` (found in both directions, the
    /// paper's rule), `union` (either direction, the reference code's behaviour) or `consistent`
    /// (both, then one-direction matches that neither repeat nor contradict a kept one).
    /// Default: the preset's (or `--config`'s) rule; `consistent` for `auto`'s wide attempt.
    #[arg(long, value_enum, help_heading = TUNING)]
    pub directions: Option<DirectionsArg>,
    /// Where area descriptors come from: `shared-map` (the default: one backbone pass per image,
    /// matches between the whole maps) or `per-area` (one pass per area image, the paper's way).
    #[arg(long, value_enum, help_heading = TUNING)]
    pub features: Option<Features>,
    /// Learned similarity, shared-map features: pairs whose calibrated coverage is below this
    /// skip the head and score 0 (a cheap cascade; 0 = only pairs with no patch match at all
    /// skip it). In [0, 1].
    #[arg(long, default_value_t = mesa::defaults::GATE_COVERAGE,
          allow_negative_numbers = true,
          value_parser = parse_gate_coverage, help_heading = TUNING)]
    pub gate_coverage: f32,
    /// Learned similarity, shared-map features: per matcher query, the head re-scores only each
    /// area's this many best coverage candidates; the others keep their coverage score
    /// (0 = the head scores every pair through the gate). In 0..=65536.
    #[arg(long, default_value_t = mesa::defaults::HEAD_TOP_K,
          value_parser = |s: &str| crate::cmd_crop::count_in(s, 0, 65536), help_heading = TUNING)]
    pub head_top_k: usize,
    /// `--similarity lighterglue` (and `auto`'s wide attempt): the point matcher whose
    /// whole-image matches are the evidence: `xfeat-lighterglue` (the default) or
    /// `aliked-lightglue`.
    #[arg(long, value_enum, help_heading = TUNING)]
    pub evidence_matcher: Option<EvidenceMatcher>,
    /// `--similarity lighterglue`: XFeat keypoints per graph-frame image for the LighterGlue
    /// pass, in 1..=16384.
    #[arg(long, default_value_t = mesa::defaults::EVIDENCE_TOP_K,
          value_parser = clap::value_parser!(u32).range(1..=16384), help_heading = TUNING)]
    pub evidence_top_k: u32,
    /// `--similarity lighterglue`: weigh each match by LighterGlue's confidence instead of
    /// counting it once.
    #[arg(long, help_heading = TUNING)]
    pub evidence_weighted: bool,
    /// `--similarity lighterglue`: pseudo-count κ of the match share (match-weight units), in
    /// [0, 1000000].
    #[arg(long, default_value_t = mesa::defaults::EVIDENCE_KAPPA,
          allow_negative_numbers = true,
          value_parser = |s: &str| crate::cmd_crop::finite_in(s, 0.0, 1e6), help_heading = TUNING)]
    pub kappa: f32,
    /// `--similarity auto`: the level of the source areas of the second (wide-baseline) attempt,
    /// in 0..=3 (level 0 smallest; the first attempt keeps the preset's, 1). Small areas seen
    /// tens of degrees apart rarely have a counterpart whose box overlaps theirs well.
    #[arg(long, default_value_t = mesa::defaults::WIDE_SOURCE_LEVEL,
          value_parser = clap::value_parser!(u8).range(0..=3), help_heading = TUNING)]
    pub wide_source_level: u8,
    /// Keypoints per crop for --points, in 1..=16384.
    #[arg(long, default_value_t = mesa::defaults::POINT_TOP_K,
          value_parser = crate::cmd_features::parse_top_k, help_heading = TUNING)]
    pub top_k: usize,
    /// With --points: also match the whole images when the matched areas cover less than this
    /// share of either image (global match collection; 0 = never). In [0, 1].
    #[arg(long, default_value_t = mesa::defaults::GLOBAL_COLLECT_BELOW,
          allow_negative_numbers = true,
          value_parser = crate::cmd_crop::unit_interval, help_heading = TUNING)]
    pub global_collect: f32,
    /// With --points and `--similarity auto`: the global-collection threshold of the pairs that
    /// the second (wide-baseline) attempt answers, in place of --global-collect (default 1:
    /// always match the whole images too). In [0, 1].
    #[arg(long, default_value_t = mesa::defaults::WIDE_GLOBAL_COLLECT,
          allow_negative_numbers = true,
          value_parser = crate::cmd_crop::unit_interval, help_heading = TUNING)]
    pub wide_global_collect: f32,
    /// With --points: EGAM (docs/a2pm.md): reject area matches whose epipolar geometry disagrees
    /// with the other areas', and collect the whole-image matches that agree with the kept ones
    /// (whenever --global-collect > 0). `true` or `false`.
    #[arg(long, default_value_t = mesa::defaults::EGAM, action = clap::ArgAction::Set,
          help_heading = TUNING)]
    pub egam: bool,
    /// With --egam true: the rejection factor α on the areas' mean self distance (squared
    /// Sampson); larger keeps more areas. In [1, 1000].
    #[arg(long, default_value_t = mesa::defaults::EGAM_ALPHA,
          value_parser = parse_egam_alpha, help_heading = TUNING)]
    pub egam_alpha: f64,
}

/// `--egam-alpha`: a finite number in [1, 1000].
fn parse_egam_alpha(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && (1.0..=1000.0).contains(&v) => Ok(v),
        _ => Err(format!("--egam-alpha {s}: must lie in [1, 1000]")),
    }
}

/// `--gate-coverage`: a finite number in [0, 1].
fn parse_gate_coverage(s: &str) -> Result<f32, String> {
    crate::cmd_crop::unit_interval(s)
        .map_err(|_| format!("--gate-coverage {s}: must lie in [0, 1]"))
}

/// `--matcher`: `xfeat-lighterglue`, `aliked-lightglue`, `xfeat` or `torchscript:PATH`.
fn parse_point_matcher(s: &str) -> Result<PointMatcherKind, String> {
    s.parse().map_err(|e| format!("--matcher {e}"))
}

impl MatchOptions {
    /// The graph and matcher configuration: `--config` (validated whole: unknown keys, wrong
    /// types and values out of range are refused naming the file and the field) or `--preset`,
    /// with the ablation flags applied.
    pub fn pipeline_config(&self) -> anyhow::Result<AreaMatcherConfig> {
        let preset = AreaMatcherConfig::preset(self.preset.name())
            .with_context(|| format!("--preset {}", self.preset.name()))?;
        let mut config = match &self.config {
            Some(p) => AreaMatcherConfig::load_over(p, &preset).context("--config")?,
            None => preset,
        };
        let m = &mut config.matcher;
        m.refine_self |= self.refine == Refine::SelfOnly;
        m.no_abn |= self.no_abn;
        m.dense_csd |= self.dense_csd;
        if let Some(d) = self.directions {
            m.directions = d.into();
        }
        config.validate().map_err(|e| match &self.config {
            Some(p) => anyhow::Error::new(e).context(format!("--config {}", p.display())),
            None => anyhow::Error::new(e),
        })?;
        Ok(config)
    }

    /// The library's pipeline options.
    pub fn pipeline_options(&self) -> anyhow::Result<PipelineOptions> {
        let config = self.pipeline_config()?;
        // `auto`'s wide attempt keeps a rule the user chose (`mesa::defaults` otherwise).
        let wide_directions = self.directions.map(|_| config.matcher.directions);
        Ok(PipelineOptions {
            config,
            similarity: self.similarity,
            model_dir: self.model.clone(),
            features: self.features.map(|f| match f {
                Features::SharedMap => FeatureMode::SharedMap,
                Features::PerArea => FeatureMode::PerArea,
            }),
            gate_coverage: self.gate_coverage,
            head_top_k: self.head_top_k,
            evidence: EvidenceOptions {
                matcher: self
                    .evidence_matcher
                    .unwrap_or(mesa::defaults::EVIDENCE_MATCHER),
                top_k: self.evidence_top_k,
                weighted: self.evidence_weighted,
                kappa: self.kappa,
            },
            wide_source_level: self.wide_source_level,
            wide_directions,
            segmenter: self.segmentation.options(),
            device: self.device,
            points: self.points.then(|| PointOptions {
                matcher: self
                    .matcher
                    .clone()
                    .unwrap_or(mesa::defaults::POINT_MATCHER),
                top_k: self.top_k,
                global_collect: self.global_collect,
                egam: self.egam,
                egam_alpha: self.egam_alpha,
                wide_global_collect: self.wide_global_collect,
            }),
        })
    }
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
    /// PNG of the matches: both images with the boxes, then one panel per match (its two crops).
    #[arg(long)]
    pub viz: Option<PathBuf>,
}

/// Runs `mesa match`.
pub fn run(args: Args) -> anyhow::Result<()> {
    // The outputs are checked before any work (model loading, matching).
    let out_file = AtomicOut::reserve(&args.out, "--out")?;
    let viz_file = AtomicOut::reserve_optional(args.viz.as_deref(), "--viz")?;
    let runner = PairRunner::new(&args.options)?;
    let masks = match (&args.masks0, &args.masks1) {
        (Some(m0), Some(m1)) => Some((m0.as_path(), m1.as_path())),
        _ => None,
    };
    let out = runner.run_pair(&args.image0, &args.image1, masks)?;
    out_file.commit(out.file.to_json_string().as_bytes())?;
    let f = &out.file;
    println!(
        "{} matches ({} similarity; nodes {}/{}, {} similarities computed, {} pruned) -> {}",
        f.matches.len(),
        runner.similarity_name(),
        f.stats.nodes0,
        f.stats.nodes1,
        f.stats.similarity_calls,
        f.stats.pruned,
        args.out.display()
    );
    if let (Some(p), Some(viz_file)) = (&args.viz, viz_file) {
        let canvas = crate::viz::area_matches(&out.images.0, &out.images.1, &f.matches);
        viz_file.commit_with(|tmp| Ok(mesa::save_png(tmp, &canvas)?))?;
        println!("viz: {}", p.display());
    }
    Ok(())
}
