//! Held-out evaluation of similarity backends on area pairs with ground-truth overlap:
//! ROC-AUC of "overlap > 30 %" vs score, Spearman correlation of score with overlap, ranking
//! accuracy (the true counterpart above a disjoint area for the same source area), and the mean
//! calibrated score of true (> 30 %) and disjoint (< 5 %) pairs.

use std::path::Path;

use mesa_core::{AreaImageRef, BoxF, ImageSide, RgbImage, Size};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::area::GrayImage;
use crate::calibration::Calibration;
use crate::data::{
    label_box_pair, load_rgb, pair_from_homography, resize_rgb, sample_box_pair, GeometricPair,
    PairKind,
};
use crate::geometry::{field_from_depth, quaternion_to_matrix, Homography, PosedCamera};
use crate::metrics::{ranking_accuracy, roc_auc, spearman};
use crate::{AreaImageConfig, SimilarityError};

/// The graph frame evaluation images are resized to.
pub const GRAPH_SIZE: Size = Size::new(640, 480);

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
/// integers), resized to the graph frame.
pub fn load_homography_pair(
    img0: &Path,
    img1: &Path,
    h_file: &Path,
) -> Result<EvalPair, SimilarityError> {
    let a = load_rgb(img0)?;
    let b = load_rgb(img1)?;
    let text = std::fs::read_to_string(h_file).map_err(|e| SimilarityError::BadFile {
        path: h_file.into(),
        message: e.to_string(),
    })?;
    let h = Homography::parse(&text).ok_or_else(|| SimilarityError::BadFile {
        path: h_file.into(),
        message: "expected 9 finite numbers".into(),
    })?;
    let h = Homography::from_centre_convention(h);
    let s0 = Homography::scale_offset(
        a.width() as f64 / GRAPH_SIZE.width as f64,
        a.height() as f64 / GRAPH_SIZE.height as f64,
        0.0,
        0.0,
    );
    let s1 = Homography::scale_offset(
        GRAPH_SIZE.width as f64 / b.width() as f64,
        GRAPH_SIZE.height as f64 / b.height() as f64,
        0.0,
        0.0,
    );
    let h_graph = s1.then_after(&h).then_after(&s0);
    let (a, b) = (resize_rgb(&a, GRAPH_SIZE), resize_rgb(&b, GRAPH_SIZE));
    let name = format!("{} → {}", img0.display(), img1.display());
    let geometry = pair_from_homography(
        name,
        GrayImage::from_rgb(&a),
        GrayImage::from_rgb(&b),
        &h_graph,
    );
    Ok(EvalPair {
        rgb0: a,
        rgb1: b,
        geometry,
    })
}

fn read_pgm16(path: &Path) -> Result<(Size, Vec<u16>), SimilarityError> {
    let bad = |m: &str| SimilarityError::BadFile {
        path: path.into(),
        message: m.into(),
    };
    let bytes = std::fs::read(path).map_err(|e| bad(&e.to_string()))?;
    // Header: P5 <ws> width <ws> height <ws> maxval <single ws> data (comments not supported).
    let mut fields = Vec::new();
    let mut i = 0;
    while fields.len() < 4 && i < bytes.len() {
        while i < bytes.len() && bytes[i].is_ascii_whitespace() {
            i += 1;
        }
        let s = i;
        while i < bytes.len() && !bytes[i].is_ascii_whitespace() {
            i += 1;
        }
        fields.push(String::from_utf8_lossy(&bytes[s..i]).to_string());
    }
    i += 1;
    if fields.len() < 4 || fields[0] != "P5" {
        return Err(bad("not a binary PGM (P5)"));
    }
    let w: u32 = fields[1].parse().map_err(|_| bad("bad width"))?;
    let h: u32 = fields[2].parse().map_err(|_| bad("bad height"))?;
    let maxval: u32 = fields[3].parse().map_err(|_| bad("bad maxval"))?;
    let n = (w * h) as usize;
    let data = &bytes[i.min(bytes.len())..];
    let v = if maxval > 255 {
        if data.len() < 2 * n {
            return Err(bad("truncated 16-bit data"));
        }
        data.chunks_exact(2)
            .take(n)
            .map(|c| u16::from_be_bytes([c[0], c[1]]))
            .collect()
    } else {
        if data.len() < n {
            return Err(bad("truncated 8-bit data"));
        }
        data[..n].iter().map(|&b| b as u16).collect()
    };
    Ok((Size::new(w, h), v))
}

/// The RGB-D pair `(i, j)` of the `rgbd-kinect` set (colour/N.png, depth/N.pgm in mm,
/// poses.txt camera-to-world `tx ty tz qx qy qz qw`, intrinsics 518/519/325.5/253.5).
pub fn load_rgbd_pair(dir: &Path, i: usize, j: usize) -> Result<EvalPair, SimilarityError> {
    let poses_path = dir.join("poses.txt");
    let text = std::fs::read_to_string(&poses_path).map_err(|e| SimilarityError::BadFile {
        path: poses_path.clone(),
        message: e.to_string(),
    })?;
    let poses: Vec<Vec<f64>> = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            l.split_whitespace()
                .filter_map(|t| t.parse().ok())
                .collect()
        })
        .collect();
    let cam =
        |k: usize| -> Result<PosedCamera, SimilarityError> {
            let p = poses.get(k - 1).filter(|p| p.len() == 7).ok_or_else(|| {
                SimilarityError::BadFile {
                    path: poses_path.clone(),
                    message: format!("line {k}: expected 7 numbers"),
                }
            })?;
            Ok(PosedCamera {
                intrinsics: [518.0, 519.0, 325.5, 253.5],
                world_from_camera_r: quaternion_to_matrix([p[3], p[4], p[5], p[6]]),
                world_from_camera_t: [p[0], p[1], p[2]],
            })
        };
    let (c0, c1) = (cam(i)?, cam(j)?);
    let rgb0 = load_rgb(&dir.join(format!("color/{i}.png")))?;
    let rgb1 = load_rgb(&dir.join(format!("color/{j}.png")))?;
    let (s0, d0) = read_pgm16(&dir.join(format!("depth/{i}.pgm")))?;
    let (s1, d1) = read_pgm16(&dir.join(format!("depth/{j}.pgm")))?;
    if s0 != rgb0.size() || s1 != rgb1.size() || s0 != s1 {
        return Err(SimilarityError::BadFile {
            path: dir.into(),
            message: "colour and depth sizes differ".into(),
        });
    }
    let m0: Vec<f32> = d0.iter().map(|&v| v as f32 / 1000.0).collect();
    let m1: Vec<f32> = d1.iter().map(|&v| v as f32 / 1000.0).collect();
    let field01 = field_from_depth(&m0, &m1, s0, &c0, &c1, 0.05);
    let field10 = field_from_depth(&m1, &m0, s0, &c1, &c0, 0.05);
    let geometry = GeometricPair {
        name: format!("rgbd-kinect {i}→{j}"),
        gray0: GrayImage::from_rgb(&rgb0),
        gray1: GrayImage::from_rgb(&rgb1),
        field01,
        field10,
    };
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
        mean_calibrated_true: mean(
            cal.iter()
                .zip(&ov)
                .filter(|(_, &o)| o > 0.3)
                .map(|(s, _)| *s),
        ),
        mean_calibrated_disjoint: mean(
            cal.iter()
                .zip(&ov)
                .filter(|(_, &o)| o < 0.05)
                .map(|(s, _)| *s),
        ),
        mean_raw_true: mean(
            raw.iter()
                .zip(&ov)
                .filter(|(_, &o)| o > 0.3)
                .map(|(s, _)| *s),
        ),
        mean_raw_disjoint: mean(
            raw.iter()
                .zip(&ov)
                .filter(|(_, &o)| o < 0.05)
                .map(|(s, _)| *s),
        ),
    }
}
