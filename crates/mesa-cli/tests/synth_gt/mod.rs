//! Ground truth of the rendered synthetic pairs for the `mesa` binary's tests: the exact depth
//! and pose of a mesa-synth pair as the evaluation's [`DepthPose`], and the evaluation's area
//! metrics (AOR, docs/evaluation.md) of a match file against it.
//! `mod synth_gt;` in each test file that uses it.
#![allow(dead_code)]

use mesa_core::BoxF;
use mesa_eval::{AreaPairMetrics, DepthMap, DepthPose, GtGeometry};

/// The depth + pose ground truth of synthetic pair `seed` at `viewpoint` (the pair
/// `common::synthetic_pair_with` renders for the same arguments).
pub fn depth_pose(seed: u64, viewpoint: mesa_synth::Viewpoint) -> DepthPose {
    let pair = mesa_synth::generate_pair(seed, &mesa_synth::PairParams::new(viewpoint))
        .expect("scene generation");
    let views = pair.render(&mesa_synth::PhotoSet::default());
    let depth = |i: usize| {
        let d = &views[i].depth;
        DepthMap::new(d.size(), d.as_slice().to_vec()).expect("depth map")
    };
    DepthPose::new(
        depth(0),
        depth(1),
        pair.cameras[0].intrinsics,
        pair.cameras[1].intrinsics,
        views[0].depth.size(),
        views[1].depth.size(),
        pair.cam1_from_cam0(),
    )
    .expect("depth + pose ground truth")
}

/// The evaluation's area metrics ([`mesa_eval::evaluate_area_pair`]: AOR of every match, mean
/// AOR, ACR) of the area matches of `file` under `gt`.
pub fn pair_metrics(gt: &DepthPose, file: &mesa::MatchFile) -> AreaPairMetrics {
    let boxes: Vec<_> = file.matches.iter().map(|m| (m.box0, m.box1)).collect();
    mesa_eval::evaluate_area_pair(gt, &boxes)
}

/// The AOR that chance gives an area match `box0 ↔ box1` under `gt`: the mean AOR of `box0`
/// with a box of `box1`'s size placed at each point of a 10 × 10 grid spanning image 1. Large
/// areas seen from far apart overlap much of the other view wherever they are put; a matcher
/// is right only by as much as its AOR exceeds this.
pub fn chance_aor(gt: &dyn GtGeometry, box0: &BoxF, box1: &BoxF) -> f64 {
    const STEPS: u32 = 10;
    let size1 = gt.size1();
    let (w, h) = (box1.x1 - box1.x0, box1.y1 - box1.y0);
    let (free_x, free_y) = (size1.width as f32 - w, size1.height as f32 - h);
    let mut sum = 0.0;
    for i in 0..STEPS {
        for j in 0..STEPS {
            let x = free_x * i as f32 / (STEPS - 1) as f32;
            let y = free_y * j as f32 / (STEPS - 1) as f32;
            sum += mesa_eval::aor(gt, box0, &BoxF::new(x, y, x + w, y + h)).aor;
        }
    }
    sum / f64::from(STEPS * STEPS)
}
