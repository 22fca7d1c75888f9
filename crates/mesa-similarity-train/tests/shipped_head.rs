//! The shipped head on XFeat, on a pair with homography ground truth made by this crate's pair
//! generation (runs when the weights exist, skipped loudly otherwise).

// The backbone and model are shared within one thread only (tch tensors are not Sync).
#![allow(clippy::arc_with_non_send_sync)]

use std::sync::Arc;

use mesa_core::{AreaImageRef, AreaSimilarity, BoxF, ImageSide, RgbImage};
use mesa_eval::Homography;
use mesa_geometry::homography_from_four_points;
use mesa_similarity::{AreaImageConfig, FeatureMode, GrayImage, LearnedModel, LearnedSimilarity};
use mesa_similarity_train::data::{counterpart_box, label_box_pair, pair_from_gt};
use mesa_similarity_train::eval::EvalPair;
use mesa_similarity_train::geometry::warp_into_image1;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::Device;

/// Smooth random texture: a sum of random-phase sinusoids, deterministic from `seed`.
fn texture(seed: u64, w: u32, h: u32) -> RgbImage {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let waves: Vec<(f32, f32, f32, f32)> = (0..24)
        .map(|_| {
            (
                rng.random_range(0.02..0.35),
                rng.random_range(-1.0..1.0f32),
                rng.random_range(0.0..std::f32::consts::TAU),
                rng.random_range(0.2..1.0),
            )
        })
        .collect();
    let mut data = Vec::with_capacity((w * h * 3) as usize);
    for y in 0..h {
        for x in 0..w {
            let mut v = 0.0;
            for &(f, dir, ph, a) in &waves {
                let (c, s) = (dir.cos(), dir.sin());
                v += a * ((x as f32 * c + y as f32 * s) * f + ph).sin();
            }
            let b = (128.0 + 25.0 * v).clamp(0.0, 255.0) as u8;
            data.extend([b, b, b]);
        }
    }
    RgbImage::from_raw(w, h, data).unwrap()
}

fn pair_refs(b0: BoxF, b1: BoxF, node: usize) -> (AreaImageRef, AreaImageRef) {
    (
        AreaImageRef {
            side: ImageSide::First,
            node,
            box_in_graph: b0,
        },
        AreaImageRef {
            side: ImageSide::Second,
            node,
            box_in_graph: b1,
        },
    )
}

/// The shipped head on XFeat scores a drawn homography pair's true counterpart above a
/// non-overlapping area, with calibrated scores in [0, 1].
#[test]
fn shipped_head_ranks_a_homography_pair_above_a_disjoint_one() {
    let model_dir = mesa_testkit::project_root().join(mesa_core::DEFAULT_SIMILARITY_MODEL_DIR);
    let Some(weights) = mesa_testkit::require_weights("weights/xfeat.safetensors", "XFeat weights")
    else {
        return;
    };
    if mesa_testkit::require_weights(model_dir.join("head.safetensors"), "similarity head")
        .is_none()
    {
        return;
    }
    let xfeat = mesa_similarity::xfeat::load(&weights, Device::Cpu).unwrap();
    let model = Arc::new(LearnedModel::load(&model_dir, Device::Cpu).unwrap());
    // A textured image and its warp by a known homography (rotation + perspective).
    let img0 = texture(11, 640, 480);
    let g0 = GrayImage::from_rgb(&img0);
    let h = homography_from_four_points(
        [(0.0, 0.0), (640.0, 0.0), (640.0, 480.0), (0.0, 480.0)],
        [(40.0, 20.0), (610.0, -10.0), (660.0, 470.0), (-20.0, 500.0)],
    )
    .unwrap();
    let gt = Homography::new(h, g0.size, g0.size).unwrap();
    let g1 = warp_into_image1(&g0, &gt, 0.0);
    let pair = EvalPair::from_geometry(pair_from_gt("test".into(), g0, g1, &gt));
    let box0 = BoxF::new(100.0, 80.0, 300.0, 260.0);
    let box1 = counterpart_box(&pair.geometry.field01, &box0, 0.5).unwrap();
    let far = BoxF::new(420.0, 300.0, 620.0, 470.0);
    let (_, _, ov) = label_box_pair(&pair.geometry, &box0, &far, &AreaImageConfig::default());
    assert!(ov < 0.01);
    let refs = [pair_refs(box0, box1, 0), pair_refs(box0, far, 1)];
    // The head in the feature mode it was trained for.
    let mode = model.card.feature_mode;
    let coverage_cfg = mesa_similarity::CoverageConfig {
        calibration: model.calibration_for(&mesa_similarity::backends::calibration_key(
            "coverage",
            FeatureMode::SharedMap,
        )),
        ..model.card.coverage
    };
    let area = model.card.area;
    let mut sim = LearnedSimilarity::new(&xfeat, model, &pair.rgb0, &pair.rgb1, mode).unwrap();
    let s = sim.score(&refs).unwrap();
    assert!(s.iter().all(|x| (0.0..=1.0).contains(x)));
    assert!(
        s[0] > s[1] + 0.3,
        "learned: true {} vs disjoint {}",
        s[0],
        s[1]
    );
    // Shared-map coverage (whole-image patch matches) with the card's calibration.
    let mut cov = mesa_similarity::CoverageSimilarity::new(
        &xfeat,
        &pair.rgb0,
        &pair.rgb1,
        area,
        FeatureMode::SharedMap,
        coverage_cfg,
    )
    .unwrap();
    let c = cov.score(&refs).unwrap();
    assert!(c.iter().all(|x| (0.0..=1.0).contains(x)));
    assert!(
        c[0] > 0.5 && c[1] < 0.1,
        "coverage: true {} vs disjoint {}",
        c[0],
        c[1]
    );
}
