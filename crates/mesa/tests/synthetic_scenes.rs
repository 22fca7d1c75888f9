//! End to end on synthetic scenes with exact ground truth: instance masks (the SAM stand-in) →
//! Area Graphs → graph-cut matching with a ground-truth similarity → area matches whose AOR
//! (depth + pose warp, docs/evaluation.md) is measured. This checks all but the learned network.

use std::sync::Arc;

use mesa::{AreaMatcher, AreaMatcherConfig, DirectionRule, SimilarityFactory};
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

    /// The paper's AOR (symmetric, divides by the warped box).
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

/// Ground-truth similarity: the mean of both directions' warped-box IoU (`aor_map: None`), or
/// the evaluation's AOR mapped linearly from `[lo, hi]` to `[0, 1]`.
struct GtSimilarity {
    scene: Arc<Scene>,
    aor_map: Option<(f32, f32)>,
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
                if let Some((lo, hi)) = self.aor_map {
                    let r = self.scene.aor(&a.box_in_graph, &b.box_in_graph);
                    return ((r - lo) / (hi - lo)).clamp(0.0, 1.0);
                }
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
    let config = AreaMatcherConfig::preset("indoor").expect("preset");
    let aors = run_aors(seed, viewpoint, None, config);
    let mean = if aors.is_empty() {
        0.0
    } else {
        aors.iter().sum::<f32>() / aors.len() as f32
    };
    (aors.len(), mean)
}

/// The AOR of every match on scene `seed` with the ground-truth similarity (`aor_map`: see
/// [`GtSimilarity`]) and `config`.
fn run_aors(
    seed: u64,
    viewpoint: Viewpoint,
    aor_map: Option<(f32, f32)>,
    config: AreaMatcherConfig,
) -> Vec<f32> {
    let s = Arc::new(scene(seed, viewpoint));
    let for_factory = Arc::clone(&s);
    let factory: SimilarityFactory = Box::new(move |_, _| {
        Ok(Box::new(GtSimilarity {
            scene: Arc::clone(&for_factory),
            aor_map,
        }) as Box<dyn AreaSimilarity>)
    });
    let matcher = AreaMatcher::new(config, factory).expect("matcher");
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
    eprintln!(
        "seed {seed} {viewpoint:?}: {} matches, nodes {}/{}, computed {}, pruned {}",
        aors.len(),
        result.stats.nodes0,
        result.stats.nodes1,
        result.stats.similarity_calls,
        result.stats.pruned
    );
    aors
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

/// The matcher's ceiling on wide baselines (30–106° apart): the similarity is the evaluation's
/// own AOR ramped from 0 at AOR ≤ 0.35 to 1 at AOR ≥ 0.75 (an oracle: every score says exactly
/// how well the two boxes overlap). With the paper's source level (1) and `both` rule the
/// matcher finds about one area in two pairs even so; small areas seen 60° apart rarely have a
/// counterpart whose box overlaps theirs well, and differently decomposed views rarely give the
/// same pair in both directions. Larger source areas (level 2 and 3) and the `consistent` rule
/// find several per pair at high AMP. A learned similarity, which only estimates that overlap,
/// is not expected to beat these figures on these scenes.
#[test]
fn oracle_similarity_bounds_the_matcher_on_wide_scenes() {
    let seeds = 0..20u64;
    let n = seeds.clone().count() as f32;
    let mut figures = std::collections::BTreeMap::new();
    for level in 1..=3u8 {
        for dirs in [
            DirectionRule::Both,
            DirectionRule::Consistent,
            DirectionRule::Union,
        ] {
            let mut config = AreaMatcherConfig::preset("indoor").expect("preset");
            config.matcher.source_level = level;
            config.matcher.directions = dirs;
            let aors: Vec<f32> = seeds
                .clone()
                .flat_map(|seed| {
                    run_aors(seed, Viewpoint::Wide, Some((0.35, 0.75)), config.clone())
                })
                .collect();
            let per_pair = aors.len() as f32 / n;
            let mean = aors.iter().sum::<f32>() / aors.len().max(1) as f32;
            let amp = aors.iter().filter(|&&a| a >= 0.6).count() as f32 / aors.len().max(1) as f32;
            eprintln!(
                "oracle similarity, wide, source level {level}, {dirs:?}: {per_pair:.2} matches per pair, mean AOR {mean:.3}, AMP@0.6 {amp:.3}"
            );
            figures.insert((level, format!("{dirs:?}")), (per_pair, mean, amp));
        }
    }
    let f = |level: u8, dirs: &str| figures[&(level, dirs.to_string())];
    for level in 1..=3 {
        assert!(
            f(level, "Union").0 >= f(level, "Consistent").0
                && f(level, "Consistent").0 >= f(level, "Both").0,
            "{figures:?}"
        );
    }
    // The paper's settings (level 1, `both`) and level 1 with `consistent`, against the
    // ground truth: lower bounds only, below the measured figures (level 1 `both`: 0.45 matches
    // per pair, AMP@0.6 0.89, i.e. 8 of 9; `consistent`: 1.70 per pair, AMP@0.6 0.76) by about
    // a third of the matches and two wrong ones of nine.
    assert!(
        f(1, "Both").0 >= 0.3 && f(1, "Both").2 >= 0.75,
        "{figures:?}"
    );
    assert!(
        f(1, "Consistent").0 >= 1.2 && f(1, "Consistent").2 >= 0.65,
        "{figures:?}"
    );
    assert!(
        f(3, "Consistent").0 >= 2.0 && f(3, "Consistent").2 >= 0.9,
        "{figures:?}"
    );
    assert!(f(2, "Consistent").2 >= f(1, "Consistent").2, "{figures:?}");
}
