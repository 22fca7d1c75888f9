//! End to end on synthetic scenes with exact ground truth: instance masks (the SAM stand-in) →
//! Area Graphs → graph-cut matching with a ground-truth similarity → area matches whose AOR
//! (design §10, depth + pose warp) is measured. This checks everything but the learned network.

use std::sync::Arc;

use mesa::{AreaMatcher, AreaMatcherConfig, SimilarityFactory};
use mesa_core::{AreaImageRef, AreaSimilarity, BoxF, CoreError, ImageSide, Masks};
use mesa_synth::gt::{relative_pose, warp_box, BoxWarpParams, ViewGt};
use mesa_synth::{generate_pair, PhotoSet, RenderedView, SyntheticPair, Viewpoint};

struct Scene {
    pair: SyntheticPair,
    views: [RenderedView; 2],
}

fn scene(seed: u64, viewpoint: Viewpoint) -> Scene {
    let pair =
        generate_pair(seed, &mesa_synth::PairParams::new(viewpoint)).expect("scene generation");
    let views = pair.render(&PhotoSet::default());
    Scene { pair, views }
}

impl Scene {
    /// Box of view `src` warped into view `1 - src` (image frame = graph frame here: 640×480).
    fn warp(&self, src: usize, b: &BoxF) -> Option<BoxF> {
        let dst = 1 - src;
        let cams = &self.pair.cameras;
        let dst_from_src =
            relative_pose(&cams[src].world_from_camera, &cams[dst].world_from_camera);
        let s = ViewGt {
            intrinsics: &cams[src].intrinsics,
            depth: &self.views[src].depth,
        };
        let d = ViewGt {
            intrinsics: &cams[dst].intrinsics,
            depth: &self.views[dst].depth,
        };
        warp_box(b, &s, &d, &dst_from_src, &BoxWarpParams::default()).map(|w| w.box_in_dst)
    }

    /// AOR of design §10 (symmetric, divides by the warped box).
    fn aor(&self, box0: &BoxF, box1: &BoxF) -> f32 {
        let r = |src: usize, a: &BoxF, b: &BoxF| match self.warp(src, a) {
            Some(w) if w.area() > 0.0 => w.overlap(b) / w.area(),
            _ => 0.0,
        };
        (r(0, box0, box1) + r(1, box1, box0)) / 2.0
    }

    fn masks(&self, i: usize) -> Masks {
        let (mut objects, surfaces) = mesa_synth::io::view_masks(&self.pair.scene, &self.views[i]);
        objects.entries.extend(surfaces.entries);
        objects
    }
}

/// Ground-truth similarity: the mean of both directions' warped-box IoU.
struct GtSimilarity {
    scene: Arc<Scene>,
}

impl AreaSimilarity for GtSimilarity {
    fn name(&self) -> &str {
        "ground-truth"
    }
    fn score(&mut self, pairs: &[(AreaImageRef, AreaImageRef)]) -> Result<Vec<f32>, CoreError> {
        Ok(pairs
            .iter()
            .map(|(a, b)| {
                let (a, b) = if a.side == ImageSide::First {
                    (a, b)
                } else {
                    (b, a)
                };
                let f = self
                    .scene
                    .warp(0, &a.box_in_graph)
                    .map_or(0.0, |w| w.iou(&b.box_in_graph));
                let g = self
                    .scene
                    .warp(1, &b.box_in_graph)
                    .map_or(0.0, |w| w.iou(&a.box_in_graph));
                (f + g) / 2.0
            })
            .collect())
    }
}

fn run(seed: u64, viewpoint: Viewpoint) -> (usize, f32) {
    let s = Arc::new(scene(seed, viewpoint));
    let for_factory = Arc::clone(&s);
    let factory: SimilarityFactory = Box::new(move |_, _| {
        Ok(Box::new(GtSimilarity {
            scene: Arc::clone(&for_factory),
        }) as Box<dyn AreaSimilarity>)
    });
    let matcher = AreaMatcher::new(
        AreaMatcherConfig::preset("indoor").expect("preset"),
        factory,
    )
    .expect("matcher");
    let result = matcher
        .match_areas(
            &s.views[0].colour,
            &s.views[1].colour,
            &s.masks(0),
            &s.masks(1),
        )
        .expect("matching");
    for m in &result.matches {
        assert!(m.box0.is_inside(result.image0) && m.box1.is_inside(result.image1));
    }
    let aors: Vec<f32> = result
        .matches
        .iter()
        .map(|m| s.aor(&m.box0, &m.box1))
        .collect();
    let mean = if aors.is_empty() {
        0.0
    } else {
        aors.iter().sum::<f32>() / aors.len() as f32
    };
    eprintln!(
        "seed {seed} {viewpoint:?}: {} matches, mean AOR {mean:.3}, nodes {}/{}, computed {}, pruned {}",
        aors.len(),
        result.stats.nodes0,
        result.stats.nodes1,
        result.stats.similarity_calls,
        result.stats.pruned
    );
    (aors.len(), mean)
}

#[test]
fn gt_similarity_gives_high_aor_on_synthetic_scenes() {
    let mut total = 0usize;
    let mut weighted = 0.0f32;
    for seed in 0..4u64 {
        for vp in [Viewpoint::Small, Viewpoint::Medium] {
            let (n, mean) = run(seed, vp);
            total += n;
            weighted += mean * n as f32;
        }
    }
    let mean = weighted / total.max(1) as f32;
    eprintln!("overall: {total} matches, mean AOR {mean:.3}");
    assert!(total >= 8, "too few matches: {total}");
    assert!(mean >= 0.7, "mean AOR {mean:.3} < 0.7");
}
