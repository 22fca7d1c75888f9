//! `mesa match` and `mesa batch` end to end (the binary) on a synthetic scene with its exact
//! instance masks, plus bad inputs.
#![cfg(feature = "torch")]

use std::path::{Path, PathBuf};

mod common;
mod synth_gt;
use common::{
    lighterglue_weights_present, mesa, synthetic_pair, synthetic_pair_with, weights_present,
};

fn dir(name: &str) -> PathBuf {
    common::dir("cli_match", name)
}

fn match_json(
    d: &Path,
    name: &str,
    images: (&Path, &Path),
    masks: (&Path, &Path),
    extra: &[&str],
) -> serde_json::Value {
    let out = d.join(format!("{name}.json"));
    let o = mesa()
        .arg("match")
        .args([images.0, images.1])
        .arg("--masks0")
        .arg(masks.0)
        .arg("--masks1")
        .arg(masks.1)
        .args(extra)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap()
}

fn boxes(v: &serde_json::Value, swap: bool) -> Vec<[f64; 8]> {
    let mut out: Vec<[f64; 8]> = v["matches"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| {
            let b = |k: &str| -> Vec<f64> {
                m[k].as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap())
                    .collect()
            };
            let (p, q) = if swap {
                (b("box1"), b("box0"))
            } else {
                (b("box0"), b("box1"))
            };
            [p[0], p[1], p[2], p[3], q[0], q[1], q[2], q[3]]
        })
        .collect();
    out.sort_by(|a, b| a.partial_cmp(b).unwrap());
    out
}

#[test]
fn reversed_pair_gives_mirrored_matches() {
    if !weights_present() {
        return;
    }
    let d = dir("mirror");
    let [v0, v1, m0, m1] = synthetic_pair(&d);
    let args = ["--similarity", "coverage", "--features", "shared-map"];
    let ab = match_json(&d, "ab", (&v0, &v1), (&m0, &m1), &args);
    let ba = match_json(&d, "ba", (&v1, &v0), (&m1, &m0), &args);
    let (x, y) = (boxes(&ab, false), boxes(&ba, true));
    assert!(!x.is_empty());
    assert_eq!(x.len(), y.len(), "{x:?}\n{y:?}");
    for (p, q) in x.iter().zip(&y) {
        for k in 0..8 {
            assert!((p[k] - q[k]).abs() < 0.5, "{p:?} vs {q:?}");
        }
    }
}

#[test]
fn ablation_switches_change_behaviour_in_the_expected_direction() {
    if !weights_present() {
        return;
    }
    let d = dir("ablation");
    let [v0, v1, m0, m1] = synthetic_pair(&d);
    let base = ["--similarity", "coverage", "--features", "shared-map"];
    let with = |name: &str, extra: &[&str]| {
        let mut a: Vec<&str> = base.to_vec();
        a.extend_from_slice(extra);
        match_json(&d, name, (&v0, &v1), (&m0, &m1), &a)
    };
    let paper = with("paper", &[]);
    let n = |v: &serde_json::Value| v["matches"].as_array().unwrap().len();
    let stat = |v: &serde_json::Value, k: &str| v["stats"][k].as_u64().unwrap();
    // ABN prunes some entries; without it nothing is pruned and at least as many are scored.
    let dense = with("no_abn", &["--no-abn"]);
    assert!(stat(&paper, "pruned") > 0, "ABN pruned nothing");
    assert_eq!(stat(&dense, "pruned"), 0);
    assert!(stat(&dense, "similarity_calls") > stat(&paper, "similarity_calls"));
    // The union of both directions keeps at least the intersection's matches.
    let union = with("union", &["--directions", "union"]);
    assert!(
        n(&union) >= n(&paper),
        "union {} < both {}",
        n(&union),
        n(&paper)
    );
    // The consistent rule keeps the pairs of both directions and at most the union's matches.
    let consistent = with("consistent", &["--directions", "consistent"]);
    assert!(
        n(&consistent) >= n(&paper) && n(&consistent) <= n(&union),
        "both {} <= consistent {} <= union {} does not hold",
        n(&paper),
        n(&consistent),
        n(&union)
    );
    // E_self alone and the graph-free dense CSD still run and produce matches.
    assert!(n(&with("self", &["--refine", "self"])) > 0);
    assert!(n(&with("csd", &["--dense-csd"])) > 0);
}

/// The training-free LighterGlue share and the combined backend (max of learned and
/// LighterGlue) both find areas on the synthetic pair, name themselves in the output and score
/// every match in [0, 1].
#[test]
fn lighterglue_and_combined_similarities_find_areas() {
    if !weights_present() || !lighterglue_weights_present() {
        return;
    }
    let d = dir("lighterglue");
    let [v0, v1, m0, m1] = synthetic_pair(&d);
    for (name, rule) in [("lighterglue", "both"), ("combined", "consistent")] {
        let v = match_json(
            &d,
            name,
            (&v0, &v1),
            (&m0, &m1),
            &["--similarity", name, "--directions", rule],
        );
        assert_eq!(v["similarity"], name);
        let matches = v["matches"].as_array().unwrap();
        assert!(!matches.is_empty(), "{name}: no match");
        for m in matches {
            let s = m["similarity"].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&s), "{name}: similarity {s}");
        }
    }
}

/// The default backend is `auto` (the shipped card's `best_backend`): on a pair where `learned`
/// finds matches it returns exactly them (`auto:learned`); on a wide pair where `learned` finds
/// none its second attempt (LighterGlue evidence, `consistent`, larger sources) answers
/// (`auto:combined`) with area matches that the rendered pair's exact depth and pose confirm.
#[test]
fn default_auto_keeps_learned_matches_and_answers_wide_pairs() {
    if !weights_present() || !lighterglue_weights_present() {
        return;
    }
    let d = dir("default_auto");
    let [v0, v1, m0, m1] = synthetic_pair(&d);
    let learned = match_json(
        &d,
        "learned",
        (&v0, &v1),
        (&m0, &m1),
        &["--similarity", "learned"],
    );
    let default = match_json(&d, "default", (&v0, &v1), (&m0, &m1), &[]);
    assert!(!learned["matches"].as_array().unwrap().is_empty());
    assert_eq!(default["similarity"], "auto:learned");
    assert_eq!(boxes(&default, false), boxes(&learned, false));

    // Wide pairs: the first seeds where `learned` finds nothing must be answered by the second
    // attempt, and rightly: the AOR of each of its matches against the ground truth.
    let mut second_attempt_aors = Vec::new();
    for seed in 0..3 {
        let w = d.join(format!("wide{seed}"));
        let [v0, v1, m0, m1] = synthetic_pair_with(&w, seed, mesa_synth::Viewpoint::Wide);
        let learned = match_json(
            &w,
            "learned",
            (&v0, &v1),
            (&m0, &m1),
            &["--similarity", "learned"],
        );
        let default = match_json(&w, "default", (&v0, &v1), (&m0, &m1), &[]);
        if learned["matches"].as_array().unwrap().is_empty() {
            assert_eq!(default["similarity"], "auto:combined", "seed {seed}");
            let file: mesa::MatchFile = serde_json::from_value(default).unwrap();
            let gt = synth_gt::depth_pose(seed, mesa_synth::Viewpoint::Wide);
            for (m, r) in file
                .matches
                .iter()
                .zip(synth_gt::pair_metrics(&gt, &file).aors)
            {
                let chance = synth_gt::chance_aor(&gt, &m.box0, &m.box1);
                eprintln!("wide seed {seed}: AOR {:.2}, by chance {chance:.2}", r.aor);
                second_attempt_aors.push((r.aor, chance));
            }
        } else {
            assert_eq!(default["similarity"], "auto:learned", "seed {seed}");
            assert_eq!(
                boxes(&default, false),
                boxes(&learned, false),
                "seed {seed}"
            );
        }
    }
    // Measured (CPU): 7 matches on the 3 pairs, AOR 0.40–0.69, mean 0.55; the same boxes put
    // anywhere give 0.45 on average (these areas are large and the views 30–106° apart), so the
    // matches beat chance by 0.10 on average, and only 2 of 7 reach AOR 0.6. The bounds hold
    // that weak lead, not more.
    let n = second_attempt_aors.len() as f64;
    assert!(n > 0.0, "no wide pair answered by auto's second attempt");
    let mean_aor = second_attempt_aors.iter().map(|a| a.0).sum::<f64>() / n;
    let lead = second_attempt_aors.iter().map(|a| a.0 - a.1).sum::<f64>() / n;
    assert!(
        mean_aor >= 0.45 && lead >= 0.03,
        "mean AOR {mean_aor:.3}, {lead:.3} above chance: (AOR, chance) {second_attempt_aors:.2?}"
    );
}

/// `--points --matcher torchscript:PATH` runs a TorchScript module inside every area crop (here
/// a traced "brightest pixel" matcher) and maps its matches back into the area boxes; global
/// collection adds whole-image matches when the areas cover too little; a bad module path
/// exits 2 naming it.
#[test]
fn torchscript_matcher_plug_in_and_global_collection() {
    if !weights_present() {
        return;
    }
    let d = dir("torchscript");
    let [a, b, ma, mb] = synthetic_pair(&d);
    let module = d.join("brightest.pt");
    mesa_xfeat::torchscript::save_brightest_pixel_matcher(&module, 640, 640).unwrap();
    let arg = format!("torchscript:{}", module.display());
    let v = match_json(
        &d,
        "ts",
        (&a, &b),
        (&ma, &mb),
        &[
            "--similarity",
            "coverage",
            "--points",
            "--matcher",
            &arg,
            "--global-collect",
            "0",
        ],
    );
    let areas = v["matches"].as_array().unwrap();
    let corr = v["correspondences"].as_array().unwrap();
    assert!(!areas.is_empty(), "the synthetic pair has area matches");
    // One match per area crop, minus duplicates merged by grid NMS.
    assert!(
        !corr.is_empty() && corr.len() <= areas.len(),
        "{} vs {}",
        corr.len(),
        areas.len()
    );
    assert_eq!(v["points"]["global_matches"], 0);
    // Every correspondence lies inside the (spread) crop region of some area match.
    for c in corr {
        let c: Vec<f64> = c
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let inside = boxes(&v, false).iter().any(|b| {
            let (b0, b1) = (&b[..4], &b[4..]);
            let grow = |b: &[f64]| {
                let s = (b[2] - b[0]).max(b[3] - b[1]) * 0.6 + 1.0;
                let (cx, cy) = ((b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0);
                [cx - s, cy - s, cx + s, cy + s]
            };
            let (g0, g1) = (grow(b0), grow(b1));
            c[0] >= g0[0]
                && c[0] <= g0[2]
                && c[1] >= g0[1]
                && c[1] <= g0[3]
                && c[2] >= g1[0]
                && c[2] <= g1[2]
                && c[3] >= g1[1]
                && c[3] <= g1[3]
        });
        assert!(inside, "correspondence {c:?} outside every area crop");
    }
    // With global collection forced on (threshold 1.0), the whole-image crop adds its match.
    let g = match_json(
        &d,
        "ts_global",
        (&a, &b),
        (&ma, &mb),
        &[
            "--similarity",
            "coverage",
            "--points",
            "--matcher",
            &arg,
            "--global-collect",
            "1",
        ],
    );
    assert_eq!(g["points"]["global_matches"], 1);

    let o = mesa()
        .arg("match")
        .args([&a, &b])
        .args(["--masks0"])
        .arg(&ma)
        .arg("--masks1")
        .arg(&mb)
        .args([
            "--points",
            "--matcher",
            "torchscript:/nonexistent/m.pt",
            "--out",
        ])
        .arg(d.join("bad.json"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent/m.pt"));

    // An unknown matcher and a gate outside [0, 1] are usage errors naming the value.
    for (args, needle) in [
        (
            vec!["--points", "--matcher", "loftr"],
            "--matcher loftr: expected `xfeat-lighterglue`, `aliked-lightglue`, `xfeat` or \
             `torchscript:PATH`",
        ),
        (
            vec!["--similarity", "learned", "--gate-coverage", "1.5"],
            "--gate-coverage 1.5: must lie in [0, 1]",
        ),
    ] {
        let o = mesa()
            .arg("match")
            .args([&a, &b])
            .arg("--masks0")
            .arg(&ma)
            .arg("--masks1")
            .arg(&mb)
            .args(&args)
            .arg("--out")
            .arg(d.join("bad.json"))
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}

/// `mesa match --points --matcher aliked-lightglue` on a rendered pair: the correspondences
/// land where the exact depth and pose put them (most within 3 px).
#[test]
fn points_with_aliked_lightglue_agree_with_the_ground_truth() {
    if !common::weights_present() || !common::aliked_lightglue_weights_present() {
        return;
    }
    let d = common::dir("cli_match", "aliked_points");
    let [a, b, ma, mb] = common::synthetic_pair(&d);
    let v = match_json(
        &d,
        "aliked",
        (&a, &b),
        (&ma, &mb),
        &["--points", "--matcher", "aliked-lightglue"],
    );
    let pair = mesa_synth::generate_pair(
        3,
        &mesa_synth::PairParams::new(mesa_synth::Viewpoint::Small),
    )
    .unwrap();
    let views = pair.render(&mesa_synth::PhotoSet::default());
    let src = mesa_synth::gt::ViewGt {
        intrinsics: &pair.cameras[0].intrinsics,
        depth: &views[0].depth,
    };
    let dst = mesa_synth::gt::ViewGt {
        intrinsics: &pair.cameras[1].intrinsics,
        depth: &views[1].depth,
    };
    let t = pair.cam1_from_cam0();
    let corr = v["correspondences"].as_array().unwrap();
    let (mut checked, mut good) = (0usize, 0usize);
    for c in corr {
        let c: Vec<f64> = c
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let (px, py) = (c[0] as u32, c[1] as u32);
        let Some((w, _)) = mesa_synth::gt::warp_pixel_consistent(px, py, &src, &dst, &t, 0.05)
        else {
            continue;
        };
        // warp_pixel_consistent warps the pixel's centre; carry the sub-pixel offset along
        // (a small viewpoint change: the local warp is close to a translation).
        let (dx, dy) = (c[0] - (px as f64 + 0.5), c[1] - (py as f64 + 0.5));
        checked += 1;
        if ((w.x + dx - c[2]).powi(2) + (w.y + dy - c[3]).powi(2)).sqrt() <= 3.0 {
            good += 1;
        }
    }
    eprintln!(
        "aliked-lightglue A2PM: {} correspondences, {checked} with GT, {good} within 3 px",
        corr.len()
    );
    assert!(checked >= 50, "{checked}");
    assert!(good as f64 >= 0.8 * checked as f64, "{good} of {checked}");
}
