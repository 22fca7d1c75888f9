//! Held-out evaluation of similarity backends on area pairs with ground-truth overlap:
//! ROC-AUC of "overlap > 30 %" vs score, Spearman correlation of score with overlap, ranking
//! accuracy (the true counterpart above a disjoint area for the same source area), and the mean
//! calibrated score of true (> 30 %) and disjoint (< 5 %) pairs.

use std::path::Path;

use mesa_core::{AreaImageRef, BoxF, ImageSide, RgbImage, Size};
use rand::Rng;
use serde::{Deserialize, Serialize};

use mesa_eval::datasets::{read_matrix3, GtSpec, RgbdSequence};
use mesa_eval::{DepthMap, DepthPose, EvalError, Homography};
use mesa_geometry::Intrinsics;
use mesa_image::resize_bilinear;
use mesa_similarity::{AreaImageConfig, Calibration, GrayImage};

use crate::data::{
    label_box_pair, load_rgb, pair_from_gt, sample_box_pair, GeometricPair, PairKind,
};
use crate::geometry::scale_offset;
use crate::metrics::{ranking_accuracy, roc_auc, spearman};
use crate::TrainError;

/// The graph frame evaluation images are resized to.
pub const GRAPH_SIZE: Size = mesa_core::DEFAULT_GRAPH_FRAME;

/// An evaluation image pair: RGB images (graph frame) and the GT geometry.
#[derive(Debug, Clone)]
pub struct EvalPair {
    /// Image 0 (graph frame).
    pub rgb0: RgbImage,
    /// Image 1 (graph frame).
    pub rgb1: RgbImage,
    /// Geometry (grayscale copies + fields).
    pub geometry: GeometricPair,
}

fn gray_to_rgb(g: &GrayImage) -> RgbImage {
    let data = g.data.iter().flat_map(|v| {
        let b = (v * 255.0).round().clamp(0.0, 255.0) as u8;
        [b, b, b]
    });
    RgbImage::from_raw(g.size.width, g.size.height, data.collect()).expect("3·w·h bytes")
}

impl EvalPair {
    /// From a geometric pair (its grayscale images become the RGB inputs).
    pub fn from_geometry(geometry: GeometricPair) -> Self {
        Self {
            rgb0: gray_to_rgb(&geometry.gray0),
            rgb1: gray_to_rgb(&geometry.gray1),
            geometry,
        }
    }
}

/// A homography pair from two image files and an `H` file (Oxford convention: pixel centres on
/// integers, converted by mesa-eval's [`Homography::from_pixel_centre_convention`]), resized to
/// the graph frame.
pub fn load_homography_pair(
    img0: &Path,
    img1: &Path,
    h_file: &Path,
) -> Result<EvalPair, TrainError> {
    let a = load_rgb(img0)?;
    let b = load_rgb(img1)?;
    let h = read_matrix3(h_file)?;
    let h = Homography::from_pixel_centre_convention(h, a.size(), b.size())?.image1_from_image0;
    let s0 = scale_offset(
        a.width() as f64 / GRAPH_SIZE.width as f64,
        a.height() as f64 / GRAPH_SIZE.height as f64,
        0.0,
        0.0,
    );
    let s1 = scale_offset(
        GRAPH_SIZE.width as f64 / b.width() as f64,
        GRAPH_SIZE.height as f64 / b.height() as f64,
        0.0,
        0.0,
    );
    let gt = Homography::new(s1.mul(&h).mul(&s0), GRAPH_SIZE, GRAPH_SIZE)?;
    let (a, b) = (
        resize_bilinear(&a, GRAPH_SIZE),
        resize_bilinear(&b, GRAPH_SIZE),
    );
    let name = format!("{} → {}", img0.display(), img1.display());
    let geometry = pair_from_gt(name, GrayImage::from_rgb(&a), GrayImage::from_rgb(&b), &gt);
    Ok(EvalPair {
        rgb0: a,
        rgb1: b,
        geometry,
    })
}

/// Intrinsics of the `rgbd-kinect` set (colour and depth registered), OpenCV convention.
pub const RGBD_KINECT_INTRINSICS: Intrinsics = Intrinsics::new(518.0, 519.0, 325.5, 253.5);

/// Relative depth tolerance of the RGB-D occlusion test (mesa-eval's
/// `|d₁ − z| / z < tolerance`, see [`DepthPose`]).
pub const RGBD_DEPTH_CONSISTENCY: f64 = 0.05;

/// Opens the `rgbd-kinect` set: `color/N.png`, `depth/N.pgm` (mm), `poses.txt` camera-to-world
/// `tx ty tz qx qy qz qw` (mesa-eval's [`RgbdSequence`]), intrinsics [`RGBD_KINECT_INTRINSICS`].
pub fn open_rgbd_kinect(dir: &Path) -> Result<RgbdSequence, TrainError> {
    Ok(RgbdSequence::open(
        dir,
        Some(RGBD_KINECT_INTRINSICS),
        0.001,
    )?)
}

/// The RGB-D pair of 1-based frames `(i, j)` of `sequence`, with mesa-eval's [`DepthPose`]
/// ground truth (tolerance [`RGBD_DEPTH_CONSISTENCY`]).
pub fn load_rgbd_pair(sequence: &RgbdSequence, i: usize, j: usize) -> Result<EvalPair, TrainError> {
    let pair = sequence.pair(i, j)?;
    let GtSpec::Depth {
        depth0,
        depth1,
        metres_per_unit,
    } = &pair.gt
    else {
        return Err(TrainError::GroundTruth(EvalError::Invalid(format!(
            "{}: an RGB-D pair without depth",
            pair.name
        ))));
    };
    let (Some(k0), Some(k1), Some(cam1_from_cam0)) = (pair.k0, pair.k1, pair.cam1_from_cam0) else {
        return Err(TrainError::GroundTruth(EvalError::Invalid(format!(
            "{}: an RGB-D pair without intrinsics or pose",
            pair.name
        ))));
    };
    let rgb0 = load_rgb(&pair.image0)?;
    let rgb1 = load_rgb(&pair.image1)?;
    let d0 = DepthMap::load(depth0, *metres_per_unit)?;
    let d1 = DepthMap::load(depth1, *metres_per_unit)?;
    if d0.size != rgb0.size() || d1.size != rgb1.size() || d0.size != d1.size {
        return Err(TrainError::BadFile {
            path: sequence.dir.clone(),
            message: "colour and depth sizes differ".into(),
        });
    }
    let (s0, s1) = (rgb0.size(), rgb1.size());
    let mut gt = DepthPose::new(d0, d1, k0, k1, s0, s1, cam1_from_cam0)?;
    gt.depth_consistency = RGBD_DEPTH_CONSISTENCY;
    let geometry = pair_from_gt(
        format!("rgbd-kinect {i}→{j}"),
        GrayImage::from_rgb(&rgb0),
        GrayImage::from_rgb(&rgb1),
        &gt,
    );
    Ok(EvalPair {
        rgb0,
        rgb1,
        geometry,
    })
}

/// One evaluation area pair.
#[derive(Debug, Clone, Copy)]
pub struct EvalAreaPair {
    /// Box in image 0 (graph frame).
    pub box0: BoxF,
    /// Box in image 1.
    pub box1: BoxF,
    /// GT overlap.
    pub overlap: f32,
    /// Index of the triplet (same source box) it belongs to.
    pub triplet: usize,
    /// Its kind.
    pub kind: PairKind,
}

/// Samples `n` triplets (positive, partial, disjoint for one source box each).
pub fn sample_triplets(
    rng: &mut impl Rng,
    pair: &EvalPair,
    n: usize,
    cfg: &AreaImageConfig,
) -> Vec<EvalAreaPair> {
    let mut out = Vec::new();
    let mut t = 0;
    for _ in 0..n * 4 {
        if t >= n {
            break;
        }
        let Some((b0, b1)) = sample_box_pair(rng, &pair.geometry, PairKind::Positive) else {
            continue;
        };
        let (_, _, ov) = label_box_pair(&pair.geometry, &b0, &b1, cfg);
        if ov <= 0.3 {
            continue;
        }
        // Disjoint and partial partners for the same source box.
        let mut partners = vec![(b1, ov, PairKind::Positive)];
        for kind in [PairKind::Disjoint, PairKind::Partial] {
            for _ in 0..10 {
                if let Some((_, c1)) = sample_box_pair_for(rng, pair, &b0, kind) {
                    let (_, _, o) = label_box_pair(&pair.geometry, &b0, &c1, cfg);
                    partners.push((c1, o, kind));
                    break;
                }
            }
        }
        if !partners.iter().any(|p| p.2 == PairKind::Disjoint) {
            continue;
        }
        for (b, o, kind) in partners {
            out.push(EvalAreaPair {
                box0: b0,
                box1: b,
                overlap: o,
                triplet: t,
                kind,
            });
        }
        t += 1;
    }
    out
}

fn sample_box_pair_for(
    rng: &mut impl Rng,
    pair: &EvalPair,
    box0: &BoxF,
    kind: PairKind,
) -> Option<(BoxF, BoxF)> {
    // Re-use the generic sampler with the source box fixed: draw partner boxes until one fits.
    for _ in 0..10 {
        let (_, b1) = sample_box_pair(rng, &pair.geometry, kind)?;
        let b1 = match kind {
            PairKind::Disjoint => b1,
            _ => {
                let c = crate::data::counterpart_box(&pair.geometry.field01, box0, 0.3)?;
                let (w, h) = (c.width(), c.height());
                let dx = rng.random_range(-0.7..=0.7f32) * w;
                let dy = rng.random_range(-0.7..=0.7f32) * h;
                let (cx, cy) = c.centre();
                BoxF::from_centre(cx + dx, cy + dy, w, h).clamp_to(pair.geometry.gray1.size)
            }
        };
        if b1.width() < 32.0 || b1.height() < 32.0 {
            continue;
        }
        if kind == PairKind::Disjoint {
            let cfg = AreaImageConfig {
                area_px: 64,
                spread: 1.0,
            };
            let (_, _, o) = label_box_pair(&pair.geometry, box0, &b1, &cfg);
            if o > 0.01 {
                continue;
            }
        }
        return Some((*box0, b1));
    }
    None
}

/// Area references for the pairs (node ids: index in the list, per side).
pub fn area_refs(pairs: &[EvalAreaPair]) -> Vec<(AreaImageRef, AreaImageRef)> {
    pairs
        .iter()
        .enumerate()
        .map(|(k, p)| {
            (
                AreaImageRef {
                    side: ImageSide::First,
                    node: k,
                    box_in_graph: p.box0,
                },
                AreaImageRef {
                    side: ImageSide::Second,
                    node: k,
                    box_in_graph: p.box1,
                },
            )
        })
        .collect()
}

/// Figures of one backend on one set.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, Default)]
pub struct BackendFigures {
    /// Area pairs scored.
    pub pairs: usize,
    /// ROC-AUC of overlap > 30 % vs raw score.
    pub roc_auc: Option<f64>,
    /// Spearman correlation of raw score with GT overlap.
    pub spearman: Option<f64>,
    /// Fraction of triplets where the true counterpart outranks the disjoint area.
    pub ranking_accuracy: Option<f64>,
    /// Mean calibrated score of pairs with overlap > 30 %.
    pub mean_calibrated_true: Option<f64>,
    /// Mean calibrated score of pairs with overlap < 5 %.
    pub mean_calibrated_disjoint: Option<f64>,
    /// Mean raw score of pairs with overlap > 30 %.
    pub mean_raw_true: Option<f64>,
    /// Mean raw score of pairs with overlap < 5 %.
    pub mean_raw_disjoint: Option<f64>,
}

fn mean(v: impl Iterator<Item = f32>) -> Option<f64> {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x as f64, n + 1));
    (n > 0).then(|| s / n as f64)
}

/// The mean of `scores` over the pairs whose overlap (in `overlaps`) satisfies `keep`.
fn mean_where(scores: &[f32], overlaps: &[f32], keep: impl Fn(f32) -> bool) -> Option<f64> {
    mean(
        scores
            .iter()
            .zip(overlaps)
            .filter(|(_, &o)| keep(o))
            .map(|(s, _)| *s),
    )
}

/// Computes the figures from raw scores of `pairs`.
pub fn figures(pairs: &[EvalAreaPair], raw: &[f32], calibration: &Calibration) -> BackendFigures {
    let ov: Vec<f32> = pairs.iter().map(|p| p.overlap).collect();
    let labels: Vec<bool> = ov.iter().map(|&o| o > 0.3).collect();
    let cal = calibration.apply(raw);
    let mut rank = Vec::new();
    let n_t = pairs.iter().map(|p| p.triplet + 1).max().unwrap_or(0);
    for t in 0..n_t {
        let pos = pairs
            .iter()
            .zip(raw)
            .find(|(p, _)| p.triplet == t && p.kind == PairKind::Positive);
        let neg = pairs
            .iter()
            .zip(raw)
            .find(|(p, _)| p.triplet == t && p.kind == PairKind::Disjoint);
        if let (Some((_, &a)), Some((_, &b))) = (pos, neg) {
            rank.push((a, b));
        }
    }
    BackendFigures {
        pairs: pairs.len(),
        roc_auc: roc_auc(raw, &labels),
        spearman: spearman(raw, &ov),
        ranking_accuracy: ranking_accuracy(&rank),
        mean_calibrated_true: mean_where(&cal, &ov, |o| o > 0.3),
        mean_calibrated_disjoint: mean_where(&cal, &ov, |o| o < 0.05),
        mean_raw_true: mean_where(raw, &ov, |o| o > 0.3),
        mean_raw_disjoint: mean_where(raw, &ov, |o| o < 0.05),
    }
}
