//! `mesa match` end to end with no weights file: a model folder holding only a card that names
//! the `random-projection` backbone (training-free, nothing to load), the `coverage` similarity
//! and the built-in segmenter, on a rendered picture and its shifted copy, whose exact
//! homography says whether the area matches are right; and a corrupt image on that path.
#![cfg(feature = "torch")]

use std::path::{Path, PathBuf};
use std::process::Output;

use mesa_eval::geometry::Mat3;
use mesa_eval::{summarise_areas, Homography};

mod common;
use common::mesa;

fn dir(name: &str) -> PathBuf {
    common::dir("cli_match_no_weights", name)
}

/// A model folder `d/model` holding only a `card.json` that names the `random-projection`
/// backbone (its projection width is the head's `descriptor_dim`); everything else is the
/// blank card's (coverage: mutual nearest neighbours of cosine ≥ 0.8, identity calibration).
fn random_projection_model(d: &Path) -> PathBuf {
    let model = d.join("model");
    std::fs::create_dir_all(&model).unwrap();
    mesa_similarity::model::blank_card(
        "random-projection",
        mesa_similarity::AreaImageConfig {
            area_px: 128,
            spread: 1.0,
        },
        mesa_similarity::HeadConfig::default(),
    )
    .save(&model)
    .unwrap();
    model
}

/// How far image 1's content is moved against image 0's, pixels (left, up). Whole 8-pixel
/// blocks: the random projections describe each 8×8 block of the graph frame on its own, so
/// only a shift by whole blocks keeps the descriptors of the shifted content. On two views of
/// a rendered scene (mesa-synth's `Small` viewpoint change, seed 3) the coverage of the
/// ground-truth counterpart of an area is about 0.006, no higher than that of a wrong one:
/// the stand-in backbone sees nothing across a real viewpoint change.
const SHIFT_PX: (u32, u32) = (64, 32);

/// Synthetic scene 3's first view as image 0 and, as image 1, the same picture moved by
/// [`SHIFT_PX`] (image-1 pixel `(x, y)` is image-0 pixel `(x + dx, y + dy)`), the uncovered
/// strips filled from the scene's second view (content without a counterpart); both written
/// as PNG into `d`. Returns their paths and the ground truth (a translation).
fn shifted_pair(d: &Path) -> ([PathBuf; 2], Homography) {
    let pair = mesa_synth::generate_pair(
        3,
        &mesa_synth::PairParams::new(mesa_synth::Viewpoint::Small),
    )
    .unwrap();
    let views = pair.render(&mesa_synth::PhotoSet::default());
    let image0 = &views[0].colour;
    let mut image1 = views[1].colour.clone();
    let (w, h) = (image0.width(), image0.height());
    let (dx, dy) = SHIFT_PX;
    for y in 0..h - dy {
        for x in 0..w - dx {
            image1.put(x, y, image0.get(x + dx, y + dy).unwrap());
        }
    }
    let paths = [d.join("image0.png"), d.join("image1.png")];
    mesa_synth::io::write_rgb_png(&paths[0], image0).unwrap();
    mesa_synth::io::write_rgb_png(&paths[1], &image1).unwrap();
    let image1_from_image0 = Mat3([
        [1.0, 0.0, -f64::from(dx)],
        [0.0, 1.0, -f64::from(dy)],
        [0.0, 0.0, 1.0],
    ]);
    let gt = Homography::new(image1_from_image0, image0.size(), image1.size()).unwrap();
    (paths, gt)
}

/// `mesa match IMG0 IMG1 --model MODEL --similarity coverage --segmenter builtin --out OUT`.
fn match_without_weights(images: [&Path; 2], model: &Path, out: &Path) -> Output {
    mesa()
        .arg("match")
        .args(images)
        .arg("--model")
        .arg(model)
        .args(["--similarity", "coverage", "--segmenter", "builtin"])
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

#[test]
fn coverage_with_random_projection_matches_areas_where_the_ground_truth_puts_them() {
    let d = dir("shifted");
    let ([image0, image1], gt) = shifted_pair(&d);
    let model = random_projection_model(&d);
    let out = d.join("matches.json");
    let o = match_without_weights([&image0, &image1], &model, &out);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "stderr: {err}");
    let file: mesa::MatchFile = serde_json::from_str(&std::fs::read_to_string(&out).unwrap())
        .unwrap_or_else(|e| panic!("{}: {e}", out.display()));
    assert_eq!(file.similarity, "coverage");
    let boxes: Vec<_> = file.matches.iter().map(|m| (m.box0, m.box1)).collect();
    let pair = mesa_eval::evaluate_area_pair(&gt, &boxes);
    let summary = summarise_areas(std::slice::from_ref(&pair), &[0.6, 0.8]);
    let aors: Vec<f64> = pair.aors.iter().map(|a| a.aor).collect();
    let amp = |i: usize| summary.amp_per_match[i];
    eprintln!(
        "{} matches, mean AOR {:.3}, AMP@0.6 {:.3}, AMP@0.8 {:.3}, ACR {:.3}: {aors:.2?}",
        pair.num_matches,
        pair.mean_aor,
        amp(0),
        amp(1),
        pair.acr
    );
    // Measured: 8 matches, mean AOR 0.974, AMP@0.6 = AMP@0.8 = 1 (the worst AOR 0.87), ACR
    // 0.57. The bounds leave room for half the matches, a quarter of them wrong and half the
    // covered area; an identity "ground truth" (no shift) gives AMP@0.6 0.25, mean AOR 0.49.
    assert!(pair.num_matches >= 4, "{} matches", pair.num_matches);
    assert!(amp(0) >= 0.75, "AMP@0.6 {:.3}: {aors:.2?}", amp(0));
    assert!(
        pair.mean_aor >= 0.8,
        "mean AOR {:.3}: {aors:.2?}",
        pair.mean_aor
    );
    assert!(pair.acr >= 0.3, "ACR {:.3}", pair.acr);
}

/// A corrupt second image on the weight-free path: a bad-input exit (2) naming the file, no
/// panic and no match file.
#[test]
fn corrupt_image_exits_2_naming_it() {
    let d = dir("corrupt");
    let ([image0, _], _) = shifted_pair(&d);
    let corrupt = d.join("corrupt.png");
    std::fs::write(&corrupt, b"\x89PNG\r\n\x1a\nnot really a png").unwrap();
    let model = random_projection_model(&d);
    let out = d.join("matches.json");
    let o = match_without_weights([&image0, &corrupt], &model, &out);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "stderr: {err}");
    assert!(err.contains(&corrupt.display().to_string()), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        !out.exists(),
        "a match file was written for a corrupt input"
    );
}
