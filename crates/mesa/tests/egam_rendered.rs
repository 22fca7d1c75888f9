//! EGAM on a rendered scene (exact depth and pose): XFeat + LighterGlue matches points inside
//! right area matches (instance masks of the same objects in both views, found by the GT warp)
//! and inside two known wrong ones: an object of view 0 paired with a different object of view 1
//! (LighterGlue finds few matches there: too few for an F of its own, it is judged by the others'
//! geometry), and a look-alike wrong match whose crops get the point matches of another area's
//! crops (many matches, as repeated structure gives, with the wrong geometry). EGAM must reject
//! both and keep every right one. Needs the
//! XFeat and LighterGlue weights (skipped loudly without them, failed under
//! `MESA_REQUIRE_ASSETS`).

use mesa_a2pm::{match_points_in_areas, A2pmConfig, EgamConfig};
use mesa_core::{BoxF, CoreError, Correspondence, PointMatcher, RgbImage};

/// A matcher that answers call `replay_at` with the inner matcher's matches of the crops of call
/// `source`.
struct Replay<M> {
    inner: M,
    calls: usize,
    source: usize,
    replay_at: usize,
    saved: Option<(RgbImage, RgbImage)>,
}

impl<M: PointMatcher> PointMatcher for Replay<M> {
    fn name(&self) -> &str {
        "replay"
    }
    fn match_pair(
        &mut self,
        c0: &RgbImage,
        c1: &RgbImage,
    ) -> Result<Vec<Correspondence>, CoreError> {
        let call = self.calls;
        self.calls += 1;
        if call == self.source {
            self.saved = Some((c0.clone(), c1.clone()));
        }
        match (&self.saved, call == self.replay_at) {
            (Some((a, b)), true) => self.inner.match_pair(a, b),
            _ => self.inner.match_pair(c0, c1),
        }
    }
}
use mesa_synth::gt::{relative_pose, warp_box, BoxWarpParams, ViewGt};
use mesa_synth::{generate_pair, PhotoSet, Viewpoint};

#[test]
fn egam_rejects_a_wrong_area_match_and_keeps_the_right_ones() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    for w in ["xfeat.safetensors", "xfeat-lighterglue.safetensors"] {
        if mesa_testkit::require_weights(root.join("weights").join(w), "XFeat-LighterGlue weights")
            .is_none()
        {
            return;
        }
    }
    let pair = generate_pair(3, &mesa_synth::PairParams::new(Viewpoint::Medium)).unwrap();
    let views = pair.render(&PhotoSet::default());
    let cams = &pair.cameras;
    let one_from_zero = relative_pose(&cams[0].world_from_camera, &cams[1].world_from_camera);
    let gt = |v: usize| ViewGt {
        intrinsics: &cams[v].intrinsics,
        depth: &views[v].depth,
    };
    let masks = |v: usize| {
        let (mut objects, surfaces) = mesa_synth::io::view_masks(&pair.scene, &views[v]);
        objects.entries.extend(surfaces.entries);
        objects
    };
    let (m0, m1) = (masks(0), masks(1));
    let frame = m0.frame;
    let image_area = (frame.width * frame.height) as f32;
    let boxes1: Vec<BoxF> = m1.entries.iter().map(|e| e.mask.bbox().to_boxf()).collect();
    // Right area matches: a view-0 mask of ≥ 3 % of the image whose warped box overlaps the box
    // of a view-1 mask with IoU ≥ 0.6.
    let mut right: Vec<(BoxF, BoxF)> = Vec::new();
    for e in &m0.entries {
        let b0 = e.mask.bbox().to_boxf();
        if b0.area() < 0.03 * image_area {
            continue;
        }
        let Some(w) = warp_box(
            &b0,
            &gt(0),
            &gt(1),
            &one_from_zero,
            &BoxWarpParams::default(),
        ) else {
            continue;
        };
        let best = boxes1
            .iter()
            .copied()
            .max_by(|a, b| a.iou(&w.box_in_dst).total_cmp(&b.iou(&w.box_in_dst)));
        if let Some(b1) = best.filter(|b1| b1.iou(&w.box_in_dst) >= 0.6) {
            right.push((b0, b1));
        }
    }
    assert!(
        right.len() >= 3,
        "the scene should have ≥ 3 right area matches, has {}",
        right.len()
    );
    right.truncate(4);
    // The wrong one: the first right area's view-0 box with the view-1 box of the right match
    // that lies farthest from its true counterpart.
    let centre = |b: &BoxF| ((b.x0 + b.x1) / 2.0, (b.y0 + b.y1) / 2.0);
    let dist = |a: &BoxF, b: &BoxF| {
        let (p, q) = (centre(a), centre(b));
        (p.0 - q.0).hypot(p.1 - q.1)
    };
    let far = right[1..]
        .iter()
        .map(|p| p.1)
        .max_by(|a, b| dist(a, &right[0].1).total_cmp(&dist(b, &right[0].1)))
        .unwrap();
    let wrong_index = right.len();
    let lookalike_index = wrong_index + 1;
    let mut pairs = right.clone();
    pairs.push((right[0].0, far));
    pairs.push((right[0].0, far));

    let mut matcher = Replay {
        inner: mesa_lightglue::XFeatLighterGlue::load(None, None, tch::Device::Cpu).unwrap(),
        calls: 0,
        source: 1,
        replay_at: lookalike_index,
        saved: None,
    };
    let config = A2pmConfig {
        egam: Some(EgamConfig::default()),
        ..A2pmConfig::default()
    };
    let points = match_points_in_areas(
        &views[0].colour,
        &views[1].colour,
        &pairs,
        &mut matcher,
        &config,
    )
    .unwrap();
    // The replay counts matcher calls: it lines up with the area indices only if no crop was
    // skipped.
    assert!(
        points.skipped_areas.is_empty(),
        "{:?}",
        points.skipped_areas
    );
    let mut counts = vec![0usize; pairs.len()];
    for a in &points.per_area {
        counts[a.area_index] = a.correspondences.len();
    }
    eprintln!(
        "per-area matches {counts:?}, rejected {:?}, unjudged {:?}, collected {}",
        points.rejected_areas, points.unjudged_areas, points.collected
    );
    assert!(
        points.rejected_areas.contains(&wrong_index)
            || points.unjudged_areas.contains(&wrong_index),
        "the wrong area match {wrong_index} must be dropped: rejected {:?}, unjudged {:?}",
        points.rejected_areas,
        points.unjudged_areas
    );
    assert!(
        counts[lookalike_index] >= 50,
        "the look-alike gets many matches: {counts:?}"
    );
    assert!(
        points.rejected_areas.contains(&lookalike_index),
        "the look-alike wrong area match {lookalike_index} must be rejected: {:?}",
        points.rejected_areas
    );
    let kept_right = (0..wrong_index)
        .filter(|i| !points.rejected_areas.contains(i) && !points.unjudged_areas.contains(i))
        .count();
    assert!(
        kept_right == wrong_index,
        "right area matches must be kept: rejected {:?}, unjudged {:?}",
        points.rejected_areas,
        points.unjudged_areas
    );
    assert!(points.collected > 0, "whole-image matches are collected");
}
