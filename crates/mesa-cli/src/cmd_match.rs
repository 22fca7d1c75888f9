//! `mesa match IMG0 IMG1`: area matches (paper §3), optionally with A2PM point matches
//! (paper §3.5). The pipeline itself is `mesa::Pipeline`; this module parses the options,
//! handles mask files and the mask cache, and writes the match file.

use std::path::{Path, PathBuf};

use anyhow::Context;
use mesa::{
    AreaMatcherConfig, DeviceKind, DirectionRule, EvidenceMatcher, EvidenceOptions, MatchFile,
    Pipeline, PipelineOptions, PointMatcherKind, PointOptions, SimilarityKind,
};
use mesa_core::{Masks, RgbImage};
use mesa_similarity::FeatureMode;

use crate::exit::InputContext;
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

/// Matcher options shared by `mesa match` and `mesa batch`.
#[derive(clap::Args, Debug, Clone)]
pub struct MatchOptions {
    /// Area similarity backend (default: the best one recorded in the shipped model card).
    #[arg(long, value_enum)]
    pub similarity: Option<SimilarityKind>,
    /// Learned-similarity model folder (weights + card.json).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Matcher preset.
    #[arg(long, value_enum, default_value = "indoor")]
    pub preset: Preset,
    /// Pipeline configuration (JSON: {"graph": …, "matcher": …}; absent sections and fields take
    /// the --preset's values;
    /// validated whole at load: unknown keys and values out of range are refused;
    /// graph.graph_frame at most 4096x4096).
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
    /// `--similarity lighterglue` (and `auto`'s wide attempt): the point matcher whose
    /// whole-image matches are the evidence: `xfeat-lighterglue` or `aliked-lightglue`.
    #[arg(long, value_enum, default_value = "xfeat-lighterglue")]
    pub evidence_matcher: EvidenceMatcher,
    /// `--similarity lighterglue`: XFeat keypoints per graph-frame image for the LighterGlue
    /// pass, in 1..=16384.
    #[arg(long, default_value_t = mesa::pipeline::DEFAULT_EVIDENCE_TOP_K,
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
    #[arg(long, default_value_t = mesa::pipeline::DEFAULT_WIDE_SOURCE_LEVEL,
          value_parser = clap::value_parser!(u8).range(0..=3))]
    pub wide_source_level: u8,
    /// Segmenter for images without masks.
    #[command(flatten)]
    pub segmentation: SegmenterArgs,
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
    /// matched by LighterGlue), `aliked-lightglue` (ALIKED keypoints, longer side resized to
    /// 1024, matched by LightGlue), `xfeat` (XFeat mutual nearest neighbours) or
    /// `torchscript:PATH` (a TorchScript module `forward(image0, image1) -> (N, 4|5)`, see
    /// docs/a2pm.md).
    #[arg(long, default_value = "xfeat-lighterglue", value_parser = parse_point_matcher)]
    pub matcher: PointMatcherKind,
    /// With --points: also match the whole images when the matched areas cover less than this
    /// share of either image (global match collection; 0 = never). In [0, 1].
    #[arg(long, default_value_t = mesa::GLOBAL_COLLECT_BELOW,
          allow_negative_numbers = true,
          value_parser = crate::cmd_crop::unit_interval)]
    pub global_collect: f32,
    /// With --points and `--similarity auto`: the global-collection threshold of the pairs that
    /// the second (wide-baseline) attempt answers, in place of --global-collect (default 1:
    /// always match the whole images too). In [0, 1].
    #[arg(long, default_value_t = mesa::pipeline::DEFAULT_WIDE_GLOBAL_COLLECT,
          allow_negative_numbers = true,
          value_parser = crate::cmd_crop::unit_interval)]
    pub wide_global_collect: f32,
    /// With --points: drop the matches of areas that disagree with the fundamental matrix fitted
    /// to all areas' matches (geometric area filter).
    #[arg(long)]
    pub geo_filter: bool,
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
        if self.union {
            m.directions = DirectionRule::Union;
        }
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
        // `auto`'s wide attempt uses `consistent` unless the user chose a rule.
        let wide_directions = if self.directions.is_some() || self.union {
            config.matcher.directions
        } else {
            DirectionRule::Consistent
        };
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
                matcher: self.evidence_matcher,
                top_k: self.evidence_top_k,
                weighted: self.evidence_weighted,
                kappa: self.kappa,
                box_consistency: self.box_consistency,
                pixels: self.evidence_pixels,
                ransac_px: self.evidence_ransac,
            },
            wide_source_level: self.wide_source_level,
            wide_directions,
            segmenter: self.segmentation.options(),
            device: self.device,
            points: self.points.then(|| PointOptions {
                matcher: self.matcher.clone(),
                top_k: self.top_k,
                global_collect: self.global_collect,
                geo_filter: self.geo_filter,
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
    /// Side-by-side PNG of the matches.
    #[arg(long)]
    pub viz: Option<PathBuf>,
}

/// One matched pair: its match file and the two images.
pub struct PairOutput {
    /// The match file.
    pub file: MatchFile,
    /// The two images.
    pub images: (RgbImage, RgbImage),
}

/// A [`Pipeline`] reading images and mask files by path, with an optional mask cache.
pub struct PairRunner {
    pipeline: Pipeline,
    mask_cache: Option<PathBuf>,
}

impl PairRunner {
    /// Loads the pipeline `options` ask for.
    pub fn new(options: &MatchOptions) -> anyhow::Result<Self> {
        Ok(Self {
            pipeline: Pipeline::new(options.pipeline_options()?)?,
            mask_cache: None,
        })
    }

    /// Keeps each segmented image's masks in `dir` (COCO RLE JSON named by the image file's
    /// content hash and the segmenter settings), so an image in many pairs is segmented once and
    /// a resumed batch segments nothing twice.
    pub fn with_mask_cache(mut self, dir: PathBuf) -> Self {
        self.mask_cache = Some(dir);
        self
    }

    /// The similarity backend in use.
    pub fn similarity_name(&self) -> &'static str {
        self.pipeline.similarity_kind().name()
    }

    /// Matches one pair; `masks` = `None` segments the images (through the mask cache).
    pub fn run_pair(
        &self,
        image0_path: &Path,
        image1_path: &Path,
        masks: Option<(&Path, &Path)>,
    ) -> anyhow::Result<PairOutput> {
        let image0 = mesa::load_rgb(image0_path)?;
        let image1 = mesa::load_rgb(image1_path)?;
        let p = &self.pipeline;
        let t = std::time::Instant::now();
        let (masks0, masks1, segmented) = match masks {
            Some((m0, m1)) => (
                p.load_masks(m0, &image0)?,
                p.load_masks(m1, &image1)?,
                false,
            ),
            None => (
                self.cached_masks(image0_path, &image0)?,
                self.cached_masks(image1_path, &image1)?,
                true,
            ),
        };
        let masks_ms = t.elapsed().as_secs_f64() * 1e3;
        let mut pair = p.match_pair_with_masks(&image0, &image1, &masks0, &masks1)?;
        if segmented {
            pair.areas.stats.add_stage_ms("segmentation", masks_ms);
        }
        let file = pair.to_match_file(
            &crate::cmd_crop::absolute(image0_path),
            &crate::cmd_crop::absolute(image1_path),
        );
        Ok(PairOutput {
            file,
            images: (image0, image1),
        })
    }

    /// The masks of `image` (read from `path`): from the mask cache when there, else segmented
    /// (and stored there when there is a cache).
    fn cached_masks(&self, path: &Path, image: &RgbImage) -> anyhow::Result<Masks> {
        let segment = || {
            self.pipeline
                .segment(image)
                .with_context(|| format!("segmenting {}", path.display()))
        };
        let Some(dir) = &self.mask_cache else {
            return segment();
        };
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        let file = dir.join(format!(
            "{}-{}.json",
            crate::content_hash(&bytes),
            self.pipeline.segmenter_tag()
        ));
        if file.is_file() {
            match self.pipeline.load_masks(&file, image) {
                Ok(m) => return Ok(m),
                Err(e) => tracing::warn!("mask cache {}: {e}; segmenting again", file.display()),
            }
        }
        let masks = segment()?;
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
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
            crate::input_bail!(
                "{flag} {}: the path is a folder, not a file",
                target.display()
            );
        }
        let name = target
            .file_name()
            .input_context(|| format!("{flag} {}: not a file name", target.display()))?;
        if let Some(parent) = target.parent().filter(|p| !p.as_os_str().is_empty()) {
            if parent.exists() && !parent.is_dir() {
                crate::input_bail!(
                    "{flag} {}: {} is a file, not a folder",
                    target.display(),
                    parent.display()
                );
            }
            std::fs::create_dir_all(parent).input_context(|| {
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
        let file = std::fs::File::create(&tmp).input_context(|| {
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
        let canvas = crate::viz_match::side_by_side(&out.images.0, &out.images.1, &f.matches);
        viz_file.commit_with(|tmp| Ok(mesa::save_png(tmp, &canvas)?))?;
        println!("viz: {}", p.display());
    }
    Ok(())
}
