//! Trains the learned area-similarity head on homography pairs from real photos and
//! synthetic 3-D scene pairs, fits the calibration of every backend on validation pairs,
//! evaluates on held-out sets and writes `head.safetensors` + `card.json` into `--out`.
//!
//! `cargo xtask train-similarity` shells out to this binary.
// The backbone and model are shared within one thread only (tch tensors are not Sync).
#![allow(clippy::arc_with_non_send_sync)]

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Parser;
use mesa_similarity::area::{AreaImageConfig, GrayImage};
use mesa_similarity::backbone::{patch_descriptors, DenseBackbone, RandomProjectionBackbone};
use mesa_similarity::backends::{
    calibration_key, coverage_raw, descriptor_raw, point_channel_tensors, shared_map_descriptors,
    CoverageConfig, CoverageSimilarity, DescriptorSimilarity, FeatureMode, LearnedSimilarity,
};
use mesa_similarity::calibration::{fit_anchored_overlap, Calibration};
use mesa_similarity::head::HeadConfig;
use mesa_similarity::model::{blank_card, LearnedModel};
use mesa_similarity::PointMatchEvidence;
use mesa_similarity_train::data::{
    homography_pair, list_photos, load_rgb, sample_training_pair, AreaPairSample, GeometricPair,
};
use mesa_similarity_train::eval::{
    area_refs, figures, load_homography_pair, load_rgbd_pair, open_rgbd_kinect, sample_triplets,
    BackendFigures, EvalPair, GRAPH_SIZE,
};
use mesa_similarity_train::metrics::{ranking_accuracy, roc_auc};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;
use tch::nn::OptimizerConfig;
use tch::{Device, Kind, Tensor};

/// `--device` values.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum DeviceArg {
    /// CPU.
    Cpu,
    /// CUDA device 0 (an error when none is available).
    Cuda,
}

/// `--features` values.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum FeaturesArg {
    /// One backbone pass per area image (the paper's way).
    PerArea,
    /// Resampled from one whole-image pass (the `mesa match` default).
    SharedMap,
}

#[derive(Parser, Debug)]
#[command(
    about = "Train the learned area-similarity head (mesa-similarity; crate mesa-similarity-train)"
)]
struct Args {
    /// Optimisation steps.
    #[arg(long, default_value_t = 300)]
    steps: usize,
    /// Compute device (`cuda` is an error when no CUDA device is available).
    #[arg(long, value_enum, default_value = "cpu")]
    device: DeviceArg,
    /// Output model folder (head.safetensors + card.json).
    #[arg(long)]
    out: PathBuf,
    /// Seed of data sampling and initialisation.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Extra photo folders (recursively). The Debian opencv-doc examples are always used when present.
    #[arg(long, num_args = 0..)]
    data: Vec<PathBuf>,
    /// Held-out data sets root (default: $MESA_DATA_DIR): oxford-graf, oxford-boat, rgbd-kinect.
    #[arg(long)]
    eval_data: Option<PathBuf>,
    /// Area pairs per step.
    #[arg(long, default_value_t = 8)]
    batch: usize,
    /// Attention width d.
    #[arg(long, default_value_t = 64)]
    d_model: i64,
    /// Attention heads.
    #[arg(long, default_value_t = 4)]
    heads: i64,
    /// (self + cross) rounds.
    #[arg(long, default_value_t = 2)]
    layers: i64,
    /// Area image side (default 320 for per-area features, 128 — a 16×16 patch grid — for
    /// shared-map features).
    #[arg(long)]
    area_px: Option<u32>,
    /// Where the head's area descriptors come from: `per-area` (one backbone pass per area
    /// image, the paper's way) or `shared-map` (resampled from one whole-image pass, the fast
    /// `mesa match` default).
    #[arg(long, value_enum, default_value = "shared-map")]
    features: FeaturesArg,
    /// AdamW learning rate.
    #[arg(long, default_value_t = 1e-3)]
    lr: f64,
    /// Validate every this many steps.
    #[arg(long, default_value_t = 50)]
    val_every: usize,
    /// Validation area pairs.
    #[arg(long, default_value_t = 96)]
    val_pairs: usize,
    /// Synthetic scene pairs rendered for training (0 = none); half as many for validation.
    #[arg(long, default_value_t = 24)]
    synth_pairs: usize,
    /// Fraction of training samples drawn from synthetic pairs.
    #[arg(long, default_value_t = 0.35)]
    synth_fraction: f64,
    /// Triplets per held-out image pair.
    #[arg(long, default_value_t = 24)]
    eval_triplets: usize,
    /// Torch intra-op threads (0 = libtorch default).
    #[arg(long, default_value_t = 2)]
    threads: i32,
    /// Backbone: xfeat, or random-projection (pipeline smoke tests only).
    #[arg(long, default_value = "xfeat")]
    backbone: String,
    /// XFeat weights (safetensors).
    #[arg(long, default_value = "weights/xfeat.safetensors")]
    xfeat_weights: PathBuf,
    /// Disable the correlation evidence (ablation).
    #[arg(long)]
    no_evidence: bool,
    /// Stop training after this many seconds of training (0 = no limit); the card records the
    /// steps actually run.
    #[arg(long, default_value_t = 0)]
    time_budget_s: u64,
    /// Skip training: load `--out`, refit calibration, re-evaluate and rewrite its card.
    #[arg(long)]
    eval_only: bool,
    /// With --eval-only: print the tables but leave the model folder untouched.
    #[arg(long)]
    no_save: bool,
    /// Feed the head per-patch LighterGlue evidence (one XFeat + LighterGlue pass per image
    /// pair, `--evidence-top-k` keypoints; the weights of `cargo xtask setup`).
    #[arg(long)]
    point_evidence: bool,
    /// Keypoints per image of the LighterGlue pass (as `mesa match`'s `--evidence-top-k`).
    #[arg(long, default_value_t = 2048)]
    evidence_top_k: usize,
    /// Training photo pairs drawn once and reused (0: a fresh random homography for every
    /// sample). With `--point-evidence` a pool keeps the LighterGlue passes to one per pair.
    #[arg(long, default_value_t = 0)]
    photo_pool: usize,
    /// Viewpoint levels of the synthetic scene pairs, cycled over the seeds
    /// (small, medium, large, wide).
    #[arg(long, value_delimiter = ',', default_value = "small,medium,large")]
    synth_viewpoints: Vec<mesa_synth::Viewpoint>,
}

const OPENCV_DOC: &str = "/usr/share/doc/opencv-doc/examples/data";
/// Names never used for training: the held-out evaluation images.
const HELD_OUT: &[&str] = &["graf", "oxford-", "rgbd-kinect", "boat"];

/// The backends the held-out evaluation scores, in column order: per-area learned, coverage and
/// descriptor similarities, then learned and coverage in shared-map mode.
const BACKEND_COLUMNS: [&str; 5] = [
    "learned",
    "coverage",
    "descriptor",
    "learned_shared_map",
    "coverage_shared_map",
];

fn load_backbone(args: &Args, device: Device) -> Result<Box<dyn DenseBackbone>> {
    match args.backbone.as_str() {
        "random-projection" => Ok(Box::new(RandomProjectionBackbone::new(7, 64))),
        "xfeat" => mesa_similarity::xfeat::load(&args.xfeat_weights, device)
            .map(|b| Box::new(b) as Box<dyn DenseBackbone>)
            .with_context(|| format!("loading XFeat from {}", args.xfeat_weights.display())),
        other => bail!("unknown backbone {other:?} (xfeat | random-projection)"),
    }
}

struct Batch {
    desc0: Tensor,
    desc1: Tensor,
    /// Per-patch point-match channels of both sides (with `--point-evidence`).
    points: Option<(Tensor, Tensor)>,
    labels0: Tensor,
    labels1: Tensor,
    overlap: Vec<f32>,
}

impl Batch {
    fn points(&self) -> Option<(&Tensor, &Tensor)> {
        self.points.as_ref().map(|(a, b)| (a, b))
    }
}

/// Area-pair samples drawn on one geometric pair.
struct Group {
    pair: GeometricPair,
    samples: Vec<AreaPairSample>,
    /// The pair's LighterGlue matches (graph frame), once computed.
    points: Option<PointMatchEvidence>,
}

/// The XFeat + LighterGlue pass that gives the head its point evidence.
struct PointMatcher {
    matcher: mesa_lightglue::XFeatLighterGlue,
}

impl PointMatcher {
    fn load(device: Device, top_k: usize) -> Result<Self> {
        let mut matcher = mesa_lightglue::XFeatLighterGlue::load(None, None, device)
            .context("loading XFeat + LighterGlue for --point-evidence")?;
        matcher.top_k = top_k;
        Ok(Self { matcher })
    }

    /// The matches of two graph-frame images as point evidence (unit weights, as the
    /// `mesa match` default).
    fn evidence(
        &self,
        rgb0: &mesa_core::RgbImage,
        rgb1: &mesa_core::RgbImage,
    ) -> Result<PointMatchEvidence> {
        let m = self.matcher.match_images(rgb0, rgb1)?;
        Ok(PointMatchEvidence::from_correspondences(&m, false)?)
    }

    fn evidence_of(&self, pair: &GeometricPair) -> Result<PointMatchEvidence> {
        self.evidence(&gray_to_rgb(&pair.gray0)?, &gray_to_rgb(&pair.gray1)?)
    }

    /// Computes the points of every group that has none yet.
    fn fill(&self, groups: &mut [Group]) -> Result<()> {
        for g in groups.iter_mut().filter(|g| g.points.is_none()) {
            g.points = Some(self.evidence_of(&g.pair)?);
        }
        Ok(())
    }
}

fn describe(
    backbone: &dyn DenseBackbone,
    groups: &[Group],
    n_patch: i64,
    mode: FeatureMode,
) -> Result<Batch> {
    let samples: Vec<&AreaPairSample> = groups.iter().flat_map(|g| &g.samples).collect();
    let (desc0, desc1) = match mode {
        FeatureMode::PerArea => {
            let a0: Vec<&GrayImage> = samples.iter().map(|s| &s.area0).collect();
            let a1: Vec<&GrayImage> = samples.iter().map(|s| &s.area1).collect();
            (
                patch_descriptors(backbone, &a0, 16)?,
                patch_descriptors(backbone, &a1, 16)?,
            )
        }
        FeatureMode::SharedMap => {
            let grid = (n_patch as f64).sqrt().round() as i64;
            let (mut d0, mut d1) = (Vec::new(), Vec::new());
            for g in groups {
                let b0: Vec<_> = g.samples.iter().map(|s| s.box0).collect();
                let b1: Vec<_> = g.samples.iter().map(|s| s.box1).collect();
                d0.extend(shared_map_descriptors(backbone, &g.pair.gray0, &b0, grid)?);
                d1.extend(shared_map_descriptors(backbone, &g.pair.gray1, &b1, grid)?);
            }
            (Tensor::stack(&d0, 0), Tensor::stack(&d1, 0))
        }
    };
    let b = samples.len() as i64;
    let grid = (n_patch as f64).sqrt().round() as i64;
    let points = if groups.iter().all(|g| g.points.is_some()) && !groups.is_empty() {
        let (mut c0, mut c1) = (Vec::new(), Vec::new());
        for g in groups {
            if let Some(p) = &g.points {
                let boxes: Vec<_> = g.samples.iter().map(|s| (s.box0, s.box1)).collect();
                let (a, b) = point_channel_tensors(p, &boxes, grid);
                c0.push(a);
                c1.push(b);
            }
        }
        Some((Tensor::cat(&c0, 0), Tensor::cat(&c1, 0)))
    } else {
        None
    };
    let l0: Vec<f32> = samples
        .iter()
        .flat_map(|s| s.labels0.iter().copied())
        .collect();
    let l1: Vec<f32> = samples
        .iter()
        .flat_map(|s| s.labels1.iter().copied())
        .collect();
    Ok(Batch {
        desc0,
        desc1,
        points,
        labels0: Tensor::from_slice(&l0).view([b, n_patch]),
        labels1: Tensor::from_slice(&l1).view([b, n_patch]),
        overlap: samples.iter().map(|s| s.overlap).collect(),
    })
}

struct Source {
    photos: Vec<GrayImage>,
    photo_names: Vec<String>,
    synth: Vec<GeometricPair>,
    /// Point evidence of each synthetic pair (computed once, with `--point-evidence`).
    synth_points: Vec<PointMatchEvidence>,
    /// Photo homography pairs drawn once (`--photo-pool`), with their point evidence.
    photo_pool: Vec<(GeometricPair, Option<PointMatchEvidence>)>,
}

impl Source {
    /// About `n` samples, two per geometric pair, grouped by pair.
    fn draw(
        &self,
        rng: &mut ChaCha8Rng,
        cfg: &AreaImageConfig,
        n: usize,
        synth_fraction: f64,
    ) -> Vec<Group> {
        let mut out: Vec<Group> = Vec::new();
        let mut count = 0;
        while count < n {
            let use_synth = !self.synth.is_empty() && rng.random::<f64>() < synth_fraction;
            let (pair, points) = if use_synth {
                let k = rng.random_range(0..self.synth.len());
                (self.synth[k].clone(), self.synth_points.get(k).cloned())
            } else if !self.photo_pool.is_empty() {
                self.photo_pool[rng.random_range(0..self.photo_pool.len())].clone()
            } else {
                let k = rng.random_range(0..self.photos.len());
                (
                    homography_pair(rng, &self.photos[k], &self.photo_names[k]),
                    None,
                )
            };
            let mut samples = Vec::new();
            for _ in 0..2 {
                if count + samples.len() < n {
                    if let Some(s) = sample_training_pair(rng, &pair, cfg) {
                        samples.push(s);
                    }
                }
            }
            count += samples.len();
            if !samples.is_empty() {
                out.push(Group {
                    pair,
                    samples,
                    points,
                });
            }
        }
        out
    }
}

fn render_synth(seeds: std::ops::Range<u64>, levels: &[mesa_synth::Viewpoint]) -> Vec<EvalPair> {
    let photos = mesa_synth::PhotoSet::default();
    seeds
        .filter_map(|s| {
            match mesa_similarity_train::synthetic::synthetic_pair(
                s,
                levels[(s % levels.len() as u64) as usize],
                &photos,
            ) {
                Ok(p) => Some(p),
                Err(e) => {
                    eprintln!("synthetic seed {s} skipped: {e}");
                    None
                }
            }
        })
        .collect()
}

fn pair_metrics(raw: &[f32], overlap: &[f32]) -> (Option<f64>, Option<f64>) {
    let labels: Vec<bool> = overlap.iter().map(|&o| o > 0.3).collect();
    // Ranking: every (true, disjoint) pair of the set.
    let pos: Vec<f32> = raw
        .iter()
        .zip(overlap)
        .filter(|(_, &o)| o > 0.3)
        .map(|(s, _)| *s)
        .collect();
    let neg: Vec<f32> = raw
        .iter()
        .zip(overlap)
        .filter(|(_, &o)| o < 0.05)
        .map(|(s, _)| *s)
        .collect();
    let pairs: Vec<(f32, f32)> = pos
        .iter()
        .flat_map(|&p| neg.iter().map(move |&n| (p, n)))
        .collect();
    (roc_auc(raw, &labels), ranking_accuracy(&pairs))
}

struct Validation {
    batches: Vec<Batch>,
    groups: Vec<Group>,
}

fn gray_to_rgb(g: &GrayImage) -> Result<mesa_core::RgbImage> {
    let data = g
        .data
        .iter()
        .flat_map(|&v| {
            let u = (v.clamp(0.0, 1.0) * 255.0).round() as u8;
            [u, u, u]
        })
        .collect();
    Ok(mesa_core::RgbImage::from_raw(
        g.size.width,
        g.size.height,
        data,
    )?)
}

/// Raw scores of a backend run through its real `AreaSimilarity` path (shared-map mode) on the
/// validation groups, with the samples' GT overlaps.
fn shared_map_raw(
    groups: &[Group],
    backbone: &dyn DenseBackbone,
    model: &Arc<LearnedModel>,
    backend: &str,
) -> Result<(Vec<f32>, Vec<f32>)> {
    let mut raw = Vec::new();
    let mut overlap = Vec::new();
    for g in groups {
        let (rgb0, rgb1) = (gray_to_rgb(&g.pair.gray0)?, gray_to_rgb(&g.pair.gray1)?);
        let refs: Vec<_> = g
            .samples
            .iter()
            .enumerate()
            .map(|(i, s)| {
                (
                    mesa_core::AreaImageRef {
                        side: mesa_core::ImageSide::First,
                        node: i,
                        box_in_graph: s.box0,
                    },
                    mesa_core::AreaImageRef {
                        side: mesa_core::ImageSide::Second,
                        node: i,
                        box_in_graph: s.box1,
                    },
                )
            })
            .collect();
        let area = model.card.area;
        let cov = model.card.coverage;
        let r = match backend {
            "learned" => {
                let mut s = LearnedSimilarity::new(
                    backbone,
                    model.clone(),
                    &rgb0,
                    &rgb1,
                    FeatureMode::SharedMap,
                )?
                .head_only();
                if let Some(p) = &g.points {
                    s = s.with_point_evidence(p.clone());
                }
                s.raw_scores(&refs)?
            }
            "coverage" => {
                CoverageSimilarity::new(backbone, &rgb0, &rgb1, area, FeatureMode::SharedMap, cov)?
                    .raw_scores(&refs)?
            }
            _ => DescriptorSimilarity::new(
                backbone,
                &rgb0,
                &rgb1,
                area,
                FeatureMode::SharedMap,
                Calibration::Identity,
            )?
            .raw_scores(&refs)?,
        };
        raw.extend(r);
        overlap.extend(g.samples.iter().map(|s| s.overlap));
    }
    Ok((raw, overlap))
}

impl Validation {
    fn run(&self, model: &LearnedModel, grid: i64) -> (f64, serde_json::Value, Vec<f32>, Vec<f32>) {
        let mut patch_scores = Vec::new();
        let mut patch_labels = Vec::new();
        let mut raw = Vec::new();
        let mut overlap = Vec::new();
        let mut loss_sum = 0.0;
        for b in &self.batches {
            let (l0, l1) = tch::no_grad(|| {
                model
                    .head
                    .forward(&b.desc0, &b.desc1, (grid, grid), (grid, grid), b.points())
            });
            let loss = (l0.binary_cross_entropy_with_logits::<Tensor>(
                &b.labels0,
                None,
                None,
                tch::Reduction::Mean,
            ) + l1.binary_cross_entropy_with_logits::<Tensor>(
                &b.labels1,
                None,
                None,
                tch::Reduction::Mean,
            )) / 2.0;
            loss_sum += loss.double_value(&[]);
            let (s0, s1) = (l0.sigmoid(), l1.sigmoid());
            let sim = s0.mean_dim([1i64].as_slice(), false, Kind::Float)
                * s1.mean_dim([1i64].as_slice(), false, Kind::Float);
            raw.extend(Vec::<f32>::try_from(sim).unwrap_or_default());
            overlap.extend(&b.overlap);
            for (s, l) in [(&s0, &b.labels0), (&s1, &b.labels1)] {
                patch_scores.extend(Vec::<f32>::try_from(s.flatten(0, -1)).unwrap_or_default());
                patch_labels.extend(
                    Vec::<f32>::try_from(l.flatten(0, -1))
                        .unwrap_or_default()
                        .into_iter()
                        .map(|x| x > 0.5),
                );
            }
        }
        let patch_auc = roc_auc(&patch_scores, &patch_labels);
        let (pair_auc, rank) = pair_metrics(&raw, &overlap);
        let loss = loss_sum / self.batches.len().max(1) as f64;
        (
            loss,
            json!({"loss": loss, "patch_roc_auc": patch_auc, "pair_roc_auc": pair_auc, "ranking_accuracy": rank,
                   "pairs": raw.len(), "patches_positive_fraction": patch_labels.iter().filter(|&&l| l).count() as f64 / patch_labels.len().max(1) as f64}),
            raw,
            overlap,
        )
    }
}

fn baseline_raw(batches: &[Batch], grid: i64, cov: &CoverageConfig) -> (Vec<f32>, Vec<f32>) {
    let mut c = Vec::new();
    let mut d = Vec::new();
    for b in batches {
        for i in 0..b.desc0.size()[0] {
            let (x, y) = (b.desc0.get(i), b.desc1.get(i));
            c.push(coverage_raw(&x, &y, grid, cov.min_cosine, cov.cover_radius).0);
            d.push(descriptor_raw(&x, &y));
        }
    }
    (c, d)
}

fn fmt(x: Option<f64>) -> String {
    x.map_or("  n/a".into(), |v| format!("{v:.3}"))
}

fn evaluate(
    model: &Arc<LearnedModel>,
    backbone: &dyn DenseBackbone,
    sets: &[(String, Vec<EvalPair>)],
    triplets: usize,
    seed: u64,
    points: Option<&PointMatcher>,
) -> Result<serde_json::Value> {
    let mut out = serde_json::Map::new();
    let area = model.card.area;
    let cov_cfg = CoverageConfig {
        calibration: model.calibration_for("coverage"),
        ..model.card.coverage
    };
    for (set_name, pairs) in sets {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xE7A1);
        let mut all_pairs = Vec::new();
        let mut raws: [Vec<f32>; 5] = Default::default();
        let mut secs = [0f64; 5];
        let mut triplet_base = 0;
        for p in pairs {
            let mut ap = sample_triplets(&mut rng, p, triplets, &area);
            if ap.is_empty() {
                continue;
            }
            for a in ap.iter_mut() {
                a.triplet += triplet_base;
            }
            triplet_base = ap
                .iter()
                .map(|a| a.triplet + 1)
                .max()
                .unwrap_or(triplet_base);
            let refs = area_refs(&ap);
            let evidence = match points {
                Some(m) => Some(m.evidence(&p.rgb0, &p.rgb1)?),
                None => None,
            };
            let learned = |mode: FeatureMode| -> Result<LearnedSimilarity<&dyn DenseBackbone>> {
                let s = LearnedSimilarity::new(backbone, model.clone(), &p.rgb0, &p.rgb1, mode)?;
                Ok(match &evidence {
                    Some(e) => s.with_point_evidence(e.clone()),
                    None => s,
                })
            };
            let coverage = |mode: FeatureMode| -> Result<Vec<f32>> {
                let mut s =
                    CoverageSimilarity::new(backbone, &p.rgb0, &p.rgb1, area, mode, cov_cfg)?;
                Ok(s.raw_scores(&refs)?)
            };
            // The backends in the order of `BACKEND_COLUMNS`, each timed with its feature set-up.
            let scorers: [&dyn Fn() -> Result<Vec<f32>>; 5] = [
                &|| Ok(learned(FeatureMode::PerArea)?.raw_scores(&refs)?),
                &|| coverage(FeatureMode::PerArea),
                &|| {
                    let mut s = DescriptorSimilarity::new(
                        backbone,
                        &p.rgb0,
                        &p.rgb1,
                        area,
                        FeatureMode::PerArea,
                        Calibration::Identity,
                    )?;
                    Ok(s.raw_scores(&refs)?)
                },
                &|| {
                    Ok(learned(FeatureMode::SharedMap)?
                        .head_only()
                        .raw_scores(&refs)?)
                },
                &|| coverage(FeatureMode::SharedMap),
            ];
            for (k, scores) in scorers.iter().enumerate() {
                let t = Instant::now();
                raws[k].extend(scores()?);
                secs[k] += t.elapsed().as_secs_f64();
            }
            all_pairs.extend(ap);
        }
        let names = BACKEND_COLUMNS;
        let cals = [
            model.calibration_for("learned"),
            model.calibration_for("coverage"),
            model.calibration_for("descriptor"),
            model.calibration_for(&calibration_key("learned", FeatureMode::SharedMap)),
            model.calibration_for(&calibration_key("coverage", FeatureMode::SharedMap)),
        ];
        let mut set_out = serde_json::Map::new();
        println!(
            "eval {set_name}: {} area pairs ({} image pairs)",
            all_pairs.len(),
            pairs.len()
        );
        println!(
            "  {:<22} {:>7} {:>8} {:>7} {:>9} {:>9} {:>8}",
            "backend", "ROC-AUC", "Spearman", "rank", "cal.true", "cal.disj", "ms/pair"
        );
        for k in 0..5 {
            let f: BackendFigures = figures(&all_pairs, &raws[k], &cals[k]);
            let ms = 1000.0 * secs[k] / all_pairs.len().max(1) as f64;
            println!(
                "  {:<22} {:>7} {:>8} {:>7} {:>9} {:>9} {:>8.1}",
                names[k],
                fmt(f.roc_auc),
                fmt(f.spearman),
                fmt(f.ranking_accuracy),
                fmt(f.mean_calibrated_true),
                fmt(f.mean_calibrated_disjoint),
                ms
            );
            let mut v = serde_json::to_value(f)?;
            v["ms_per_pair_including_features"] = json!(ms);
            set_out.insert(names[k].into(), v);
        }
        out.insert(set_name.clone(), serde_json::Value::Object(set_out));
    }
    Ok(serde_json::Value::Object(out))
}

fn held_out_sets(root: Option<PathBuf>, synth: Vec<EvalPair>) -> Vec<(String, Vec<EvalPair>)> {
    let mut sets = Vec::new();
    if let Some(root) = root {
        // Oxford pairs: (folder, the second image's number).
        for (folder, j) in [("oxford-graf", 3), ("oxford-boat", 2)] {
            let dir = root.join(folder);
            match load_homography_pair(
                &dir.join("img1.png"),
                &dir.join(format!("img{j}.png")),
                &dir.join(format!("H1to{j}.txt")),
            ) {
                Ok(p) => sets.push((format!("{folder} 1→{j}"), vec![p])),
                Err(e) => eprintln!("{folder} skipped: {e}"),
            }
        }
        let pairs: Vec<EvalPair> = match open_rgbd_kinect(&root.join("rgbd-kinect")) {
            Ok(rgbd) => [(1, 2), (2, 3), (3, 4), (4, 5), (1, 3), (2, 4), (3, 5)]
                .iter()
                .filter_map(|&(i, j)| {
                    load_rgbd_pair(&rgbd, i, j)
                        .map_err(|e| eprintln!("rgbd {i}-{j} skipped: {e}"))
                        .ok()
                })
                .collect(),
            Err(e) => {
                eprintln!("rgbd-kinect skipped: {e}");
                Vec::new()
            }
        };
        if !pairs.is_empty() {
            sets.push(("rgbd-kinect".to_string(), pairs));
        }
    } else {
        eprintln!("SKIPPED held-out real sets: MESA_DATA_DIR unset and no --eval-data");
    }
    if !synth.is_empty() {
        sets.push(("synthetic 3-D scenes".to_string(), synth));
    }
    sets
}

fn main() -> Result<()> {
    let args = Args::parse();
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    if args.threads > 0 {
        tch::set_num_threads(args.threads);
    }
    let device = match args.device {
        DeviceArg::Cpu => Device::Cpu,
        DeviceArg::Cuda if tch::Cuda::is_available() => Device::Cuda(0),
        DeviceArg::Cuda => bail!("--device cuda: no CUDA device is available"),
    };
    tch::manual_seed(args.seed as i64);
    let started = Instant::now();
    // Argument checks before anything slow is loaded.
    let mode = match args.features {
        FeaturesArg::PerArea => FeatureMode::PerArea,
        FeaturesArg::SharedMap => FeatureMode::SharedMap,
    };
    let backbone = load_backbone(&args, device)?;
    let area = AreaImageConfig {
        area_px: args.area_px.unwrap_or(match mode {
            FeatureMode::PerArea => 320,
            FeatureMode::SharedMap => 128,
        }),
        spread: 1.0,
    };
    let grid = area.grid() as i64;
    let n_patch = grid * grid;

    // Photos: opencv-doc + given folders, held-out names excluded; split by file.
    let mut dirs = vec![PathBuf::from(OPENCV_DOC)];
    dirs.extend(args.data.iter().cloned());
    let files = list_photos(&dirs, HELD_OUT);
    let mut photos = Vec::new();
    let mut names = Vec::new();
    for f in &files {
        match load_rgb(f) {
            Ok(img) if img.width() >= 128 && img.height() >= 128 => {
                photos.push(GrayImage::from_rgb(&mesa_image::resize_bilinear(
                    &img, GRAPH_SIZE,
                )));
                names.push(f.display().to_string());
            }
            Ok(_) => {}
            Err(e) => eprintln!("skipping {}: {e}", f.display()),
        }
    }
    if photos.len() < 4 && !args.eval_only {
        bail!(
            "only {} usable photos found under {:?}; install opencv-doc or pass --data",
            photos.len(),
            dirs
        );
    }
    let mut order: Vec<usize> = (0..photos.len()).collect();
    {
        let mut rng = ChaCha8Rng::seed_from_u64(args.seed ^ 0x5EED);
        for i in (1..order.len()).rev() {
            order.swap(i, rng.random_range(0..=i));
        }
    }
    let n_val = (photos.len() / 7).max(1);
    let pick = |idx: &[usize]| Source {
        photos: idx.iter().map(|&i| photos[i].clone()).collect(),
        photo_names: idx.iter().map(|&i| names[i].clone()).collect(),
        synth: Vec::new(),
        synth_points: Vec::new(),
        photo_pool: Vec::new(),
    };
    let mut val_src = pick(&order[..n_val]);
    let mut train_src = pick(&order[n_val..]);
    println!(
        "photos: {} train, {} validation (from {:?}; held out: {:?})",
        train_src.photos.len(),
        val_src.photos.len(),
        dirs,
        HELD_OUT
    );

    // Synthetic scenes: disjoint seed ranges for train / validation / held-out evaluation.
    let t = Instant::now();
    // --eval-only renders no training scenes but the same validation scenes as training did.
    let n_syn = args.synth_pairs as u64;
    let n_train_syn = if args.eval_only { 0 } else { n_syn };
    let levels = &args.synth_viewpoints;
    if levels.is_empty() {
        bail!("--synth-viewpoints: give at least one of small, medium, large, wide");
    }
    train_src.synth = render_synth(1000..1000 + n_train_syn, levels)
        .into_iter()
        .map(|p| p.geometry)
        .collect();
    val_src.synth = render_synth(5000..5000 + n_syn.div_ceil(2), levels)
        .into_iter()
        .map(|p| p.geometry)
        .collect();
    let eval_synth = render_synth(9000..9006, levels);
    // The head reads LighterGlue evidence when asked to, or when the card to re-evaluate does.
    let point_evidence = if args.eval_only {
        mesa_similarity::ModelCard::load(&args.out)?
            .head
            .point_evidence
    } else {
        args.point_evidence
    };
    let matcher = if point_evidence {
        let t = Instant::now();
        let m = PointMatcher::load(device, args.evidence_top_k)?;
        for src in [&mut train_src, &mut val_src] {
            src.synth_points = src
                .synth
                .iter()
                .map(|p| m.evidence_of(p))
                .collect::<Result<_>>()?;
        }
        println!(
            "LighterGlue evidence of the synthetic pairs: {:.1} s",
            t.elapsed().as_secs_f64()
        );
        Some(m)
    } else {
        None
    };
    if args.photo_pool > 0 && !args.eval_only {
        let t = Instant::now();
        let mut prng = ChaCha8Rng::seed_from_u64(args.seed ^ 0x9001);
        let mut pool = Vec::with_capacity(args.photo_pool);
        for _ in 0..args.photo_pool {
            let k = prng.random_range(0..train_src.photos.len());
            let pair = homography_pair(&mut prng, &train_src.photos[k], &train_src.photo_names[k]);
            let points = match &matcher {
                Some(m) => Some(m.evidence_of(&pair)?),
                None => None,
            };
            pool.push((pair, points));
        }
        train_src.photo_pool = pool;
        println!(
            "photo pool: {} training pairs ({:.1} s)",
            args.photo_pool,
            t.elapsed().as_secs_f64()
        );
    }
    println!(
        "synthetic pairs: {} train, {} validation, {} held-out ({:.1} s)",
        train_src.synth.len(),
        val_src.synth.len(),
        eval_synth.len(),
        t.elapsed().as_secs_f64()
    );

    // Fixed validation set, described once.
    let mut vrng = ChaCha8Rng::seed_from_u64(args.seed ^ 0xA11D);
    let mut val_groups = val_src.draw(&mut vrng, &area, args.val_pairs, args.synth_fraction);
    if let Some(m) = &matcher {
        m.fill(&mut val_groups)?;
    }
    let val = Validation {
        batches: val_groups
            .chunks((args.batch / 2).max(1))
            .map(|c| describe(backbone.as_ref(), c, n_patch, mode))
            .collect::<Result<_>>()?,
        groups: val_groups,
    };

    let head_cfg = HeadConfig {
        d_model: args.d_model,
        n_heads: args.heads,
        n_layers: args.layers,
        use_evidence: !args.no_evidence,
        point_evidence,
        ..HeadConfig::default()
    };
    let model = if args.eval_only {
        LearnedModel::load(&args.out, device)?
    } else {
        let mut card = blank_card(backbone.name(), area, head_cfg);
        card.feature_mode = mode;
        LearnedModel::new(card, device)
    };
    let mode = model.card.feature_mode;
    let n_params: i64 = model
        .vs
        .trainable_variables()
        .iter()
        .map(|t| t.numel() as i64)
        .sum();
    println!("head: {:?}, {} parameters", model.card.head, n_params);

    let mut curve = Vec::new();
    let mut val_log = Vec::new();
    let mut last_loss = f64::NAN;
    let mut steps_run = 0usize;
    let train_start = Instant::now();
    if !args.eval_only {
        let mut opt = tch::nn::AdamW::default().build(&model.vs, args.lr)?;
        let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
        let mut ema = f64::NAN;
        for step in 1..=args.steps {
            if args.time_budget_s > 0 && train_start.elapsed().as_secs() >= args.time_budget_s {
                println!(
                    "time budget of {} s reached after {} steps",
                    args.time_budget_s,
                    step - 1
                );
                let (vl, v, _, _) = val.run(&model, grid);
                println!("validation @ {}: loss {vl:.4} {v}", step - 1);
                let mut v = v;
                v["step"] = json!(step - 1);
                val_log.push(v);
                break;
            }
            steps_run = step;
            let t = Instant::now();
            let mut groups = train_src.draw(&mut rng, &area, args.batch, args.synth_fraction);
            if let Some(m) = &matcher {
                m.fill(&mut groups)?;
            }
            let b = describe(backbone.as_ref(), &groups, n_patch, mode)?;
            let t_feat = t.elapsed().as_secs_f64();
            let dev = model.vs.device();
            let (l0, l1) = model.head.forward(
                &b.desc0.to_device(dev),
                &b.desc1.to_device(dev),
                (grid, grid),
                (grid, grid),
                b.points(),
            );
            let loss = (l0.binary_cross_entropy_with_logits::<Tensor>(
                &b.labels0.to_device(dev),
                None,
                None,
                tch::Reduction::Mean,
            ) + l1.binary_cross_entropy_with_logits::<Tensor>(
                &b.labels1.to_device(dev),
                None,
                None,
                tch::Reduction::Mean,
            )) / 2.0;
            opt.backward_step(&loss);
            let lv = loss.double_value(&[]);
            last_loss = lv;
            ema = if ema.is_nan() {
                lv
            } else {
                0.9 * ema + 0.1 * lv
            };
            if step % 10 == 0 || step == 1 {
                let el = train_start.elapsed().as_secs_f64();
                let eta = el / step as f64 * (args.steps - step) as f64;
                println!("step {step:>5}/{} loss {lv:.4} (ema {ema:.4}) {:.2} s/step (features {t_feat:.2} s) elapsed {el:.0} s eta {eta:.0} s", args.steps, t.elapsed().as_secs_f64());
                curve.push(json!({"step": step, "loss": lv, "loss_ema": ema, "elapsed_s": el}));
            }
            if step % args.val_every == 0 || step == args.steps {
                let (vl, v, _, _) = val.run(&model, grid);
                println!("validation @ {step}: loss {vl:.4} {v}");
                let mut v = v;
                v["step"] = json!(step);
                val_log.push(v);
                model.save(&args.out)?;
            }
        }
    }
    let train_secs = train_start.elapsed().as_secs_f64();

    // Calibration per backend on the validation pairs.
    let (vl, vfig, learned_raw, overlap) = val.run(&model, grid);
    // Per-area baselines always on per-area descriptors (the validation batches hold the
    // head's own feature mode).
    let (cov_raw, des_raw) = match mode {
        FeatureMode::PerArea => baseline_raw(&val.batches, grid, &model.card.coverage),
        FeatureMode::SharedMap => {
            let per_area: Vec<Batch> = val
                .groups
                .chunks((args.batch / 2).max(1))
                .map(|c| describe(backbone.as_ref(), c, n_patch, FeatureMode::PerArea))
                .collect::<Result<_>>()?;
            baseline_raw(&per_area, grid, &model.card.coverage)
        }
    };
    let mut validation = json!({"learned": vfig});
    // Every backend × feature mode is calibrated on the validation pairs through the path it
    // runs at inference: per-area scores on the area images of the validation batches (valid for
    // coverage and descriptor always, for the head when it was trained per area); shared-map
    // scores through the real `AreaSimilarity` backends on the validation images.
    let model = Arc::new(model);
    let mut fits: Vec<(String, Vec<f32>, Vec<f32>)> = vec![
        ("coverage".into(), cov_raw, overlap.clone()),
        ("descriptor".into(), des_raw, overlap.clone()),
    ];
    match mode {
        FeatureMode::PerArea => fits.insert(0, ("learned".into(), learned_raw, overlap.clone())),
        FeatureMode::SharedMap => {
            let (r, o) = shared_map_raw(&val.groups, backbone.as_ref(), &model, "learned")?;
            fits.insert(
                0,
                (calibration_key("learned", FeatureMode::SharedMap), r, o),
            );
        }
    }
    for b in ["coverage", "descriptor"] {
        let (r, o) = shared_map_raw(&val.groups, backbone.as_ref(), &model, b)?;
        fits.push((calibration_key(b, FeatureMode::SharedMap), r, o));
    }
    let mut model = Arc::try_unwrap(model).map_err(|_| anyhow::anyhow!("model still shared"))?;
    for (name, raw, overlap) in &fits {
        let cal = fit_anchored_overlap(raw, overlap).unwrap_or(Calibration::Identity);
        model.card.calibration.insert(name.clone(), cal);
        let c = cal.apply(raw);
        let (auc, rank) = pair_metrics(raw, overlap);
        let mt = c
            .iter()
            .zip(overlap)
            .filter(|(_, &o)| o > 0.3)
            .map(|(s, _)| *s as f64)
            .collect::<Vec<_>>();
        let md = c
            .iter()
            .zip(overlap)
            .filter(|(_, &o)| o < 0.05)
            .map(|(s, _)| *s as f64)
            .collect::<Vec<_>>();
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        validation[name]["pair_roc_auc"] = json!(auc);
        validation[name]["ranking_accuracy"] = json!(rank);
        validation[name]["mean_calibrated_true"] = json!(mean(&mt));
        validation[name]["mean_calibrated_disjoint"] = json!(mean(&md));
        println!("validation {name}: pair ROC-AUC {} ranking {} calibrated true {:.3} disjoint {:.3} ({cal:?})", fmt(auc), fmt(rank), mean(&mt), mean(&md));
    }
    validation["learned"]["loss"] = json!(vl);
    validation["history"] = json!(val_log);

    let model = Arc::new(model);
    let sets = held_out_sets(
        args.eval_data
            .clone()
            .or_else(|| std::env::var_os("MESA_DATA_DIR").map(PathBuf::from)),
        eval_synth,
    );
    let evaluation = evaluate(
        &model,
        backbone.as_ref(),
        &sets,
        args.eval_triplets,
        args.seed,
        matcher.as_ref(),
    )?;
    // Best backend: mean held-out ROC-AUC (ties → coverage, which needs no head).
    let mean_auc = |b: &str| {
        let v: Vec<f64> = evaluation
            .as_object()
            .map(|o| {
                o.values()
                    .filter_map(|s| s[b]["roc_auc"].as_f64())
                    .collect()
            })
            .unwrap_or_default();
        v.iter().sum::<f64>() / v.len().max(1) as f64
    };
    // `mesa match` runs in shared-map mode by default (the ≤ 300 ms budget), so the default
    // backend is the better of the two shared-map columns; every column is printed and carded.
    let names = BACKEND_COLUMNS;
    let aucs: Vec<f64> = names.iter().map(|n| mean_auc(n)).collect();
    let best = if aucs[3] > aucs[4] {
        "learned"
    } else {
        "coverage"
    };
    println!(
        "mean held-out ROC-AUC: {} → default backend {best} (shared map)",
        names
            .iter()
            .zip(&aucs)
            .map(|(n, a)| format!("{n} {a:.4}"))
            .collect::<Vec<_>>()
            .join(", ")
    );

    let mut model = Arc::try_unwrap(model).map_err(|_| anyhow::anyhow!("model still shared"))?;
    let machine = format!(
        "{} ({} CPU threads available, torch threads {})",
        if device == Device::Cpu {
            "CPU".to_string()
        } else {
            format!("{device:?}")
        },
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(0),
        tch::get_num_threads()
    );
    if !args.eval_only {
        model.card.training = json!({
            "command": command,
            "steps": steps_run, "steps_requested": args.steps, "time_budget_s": args.time_budget_s, "batch_pairs": args.batch, "lr": args.lr, "optimizer": "AdamW (wd 0.01)", "seed": args.seed,
            "loss": "mean BCE over patches (both sides); patch positive iff > 60 % of its pixels correspond inside the other area",
            "final_train_loss": last_loss, "wall_time_s": train_secs, "total_time_s": started.elapsed().as_secs_f64(), "machine": machine,
            "data": {
                "photo_folders": dirs, "train_photos": train_src.photo_names, "validation_photos": val_src.photo_names,
                "held_out_names_excluded": HELD_OUT,
                "synthetic_pairs": {"train_seeds": format!("1000..{}", 1000 + n_syn), "validation_seeds": format!("5000..{}", 5000 + n_syn.div_ceil(2)), "fraction_of_samples": args.synth_fraction},
                "pair_mix": "50 % counterpart (small jitter), 15 % partial (large shift), 35 % disjoint",
                "homography": "rotation ±0.5 rad, scale 1/1.6–1.6, corner jitter ±12 %, shift ±10 %; photometric gain/bias/gamma/noise",
            },
            "loss_curve": curve,
            "backbone": backbone.name(),
        });
    } else if let Some(t) = model.card.training.as_object_mut() {
        t.insert("last_eval_command".into(), json!(command));
    }
    model.card.validation = validation;
    model.card.evaluation = evaluation;
    model.card.best_backend = best.into();
    model.card.best_feature_mode = FeatureMode::SharedMap;
    if args.eval_only && args.no_save {
        println!("--no-save: {} left unchanged", args.out.display());
        return Ok(());
    }
    model.save(&args.out)?;
    println!(
        "wrote {} ({:.0} s)",
        args.out.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
