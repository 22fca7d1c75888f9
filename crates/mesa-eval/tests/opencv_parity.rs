//! Parity of our pose estimation with OpenCV's findEssentialMat(RANSAC) + recoverPose on the
//! committed fixture: AUC@5/10/20 over the fixture's pair×run set (target |Δ| < 0.5 percent;
//! asserted: within max(0.5, 3 standard errors) — see the test body).
//!
//! The fixture `tests/fixtures/opencv_pose_errors.txt` holds OpenCV's per-run errors; the
//! correspondence sets are regenerated here from their seeds (`mesa_eval::synthetic`). Regenerate:
//! ```text
//! cargo run -p mesa-eval --example write_pose_fixture -- /tmp/pose_pairs.json
//! .venv/bin/python tools/opencv_pose_oracle.py --input /tmp/pose_pairs.json --runs 5 --seed 0 \
//!     --output crates/mesa-eval/tests/fixtures/opencv_pose_errors.txt
//! ```

#![allow(clippy::neg_cmp_op_on_partial_ord)]
use mesa_eval::synthetic::parity_fixture_sets;
use mesa_eval::{
    estimate_relative_pose, pose_error, EssentialEstimator, PoseAuc, PoseConfig, PoseError,
};

const RUNS: u64 = 5;

fn fixture() -> Vec<(String, f64, f64)> {
    parse_fixture(include_str!("fixtures/opencv_pose_errors.txt"))
}

fn parse_fixture(text: &str) -> Vec<(String, f64, f64)> {
    text.lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
        .map(|l| {
            let t: Vec<&str> = l.split_whitespace().collect();
            assert_eq!(t.len(), 3, "fixture line {l:?}");
            (
                t[0].to_string(),
                t[1].parse().unwrap(),
                t[2].parse().unwrap(),
            )
        })
        .collect()
}

/// Standard error (percent) of the AUC@`t` difference of two estimators run on the same sets, from
/// the paired per-run differences of the AUC integrand max(0, 1 − e/t) (AUC ≈ its mean).
fn paired_auc_standard_error(ours: &[f64], theirs: &[f64], t: f64) -> f64 {
    let d: Vec<f64> = ours
        .iter()
        .zip(theirs)
        .map(|(a, b)| (1.0 - a / t).max(0.0) - (1.0 - b / t).max(0.0))
        .collect();
    let m = d.iter().sum::<f64>() / d.len() as f64;
    let sd = (d.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (d.len() - 1) as f64).sqrt();
    100.0 * sd / (d.len() as f64).sqrt()
}

#[test]
fn auc_matches_opencv_statistically() {
    let cv = fixture();
    let sets = parity_fixture_sets();
    assert_eq!(
        cv.len(),
        sets.len() * RUNS as usize,
        "fixture is stale: regenerate it"
    );
    let cv_errors: Vec<f64> = cv.iter().map(|(_, r, t)| r.max(*t)).collect();
    let mut ours = Vec::new();
    let mut per_pair_diff = 0.0;
    for (i, (name, set)) in sets.iter().enumerate() {
        for run in 0..RUNS {
            let cfg = PoseConfig {
                seed: run,
                ..PoseConfig::default()
            };
            let err = match estimate_relative_pose(&set.matches, &set.k0, &set.k1, &cfg).unwrap() {
                Some(est) => pose_error(&est.cam1_from_cam0, &set.cam1_from_cam0),
                None => PoseError::FAILED,
            };
            let k = i * RUNS as usize + run as usize;
            assert_eq!(cv[k].0, format!("{name}#{run}"), "fixture order");
            per_pair_diff += (err.max_deg() - cv_errors[k]).abs();
            ours.push(err.max_deg());
        }
    }
    let a = PoseAuc::from_errors(&ours).percent();
    let b = PoseAuc::from_errors(&cv_errors).percent();
    eprintln!(
        "pose AUC@5/10/20 over {} runs: ours {:.2} {:.2} {:.2} | OpenCV {:.2} {:.2} {:.2} | mean |Δerr| {:.3}°",
        ours.len(), a[0], a[1], a[2], b[0], b[1], b[2], per_pair_diff / ours.len() as f64
    );
    // RANSAC without refinement returns a minimal-sample E, so single runs differ by degrees
    // (both ways); the AUC difference is judged against its standard error from the paired
    // per-run differences of the AUC integrand max(0, 1 − e/t) (AUC ≈ its mean).
    for (k, t) in [5.0, 10.0, 20.0].iter().enumerate() {
        let se_percent = paired_auc_standard_error(&ours, &cv_errors, *t);
        let diff = a[k] - b[k];
        eprintln!("AUC@{t}: ours − OpenCV = {diff:+.2} (standard error {se_percent:.2}; target |Δ| < 0.5)");
        assert!(
            diff.abs() < 0.5_f64.max(3.0 * se_percent),
            "AUC@{t} ours {:.2} vs OpenCV {:.2}: more than 3 standard errors ({se_percent:.2}) apart",
            a[k],
            b[k]
        );
    }
}

/// Our LO-MSAC against OpenCV's MAGSAC++ (`USAC_MAGSAC`, same threshold and confidence) on the
/// same sets: not worse in AUC@5/10/20 by more than max(0.5, 3 standard errors). The fixture
/// `tests/fixtures/opencv_magsac_pose_errors.txt` is written as above with `--method magsac`.
#[test]
fn lo_msac_is_as_good_as_opencv_magsac() {
    let cv = parse_fixture(include_str!("fixtures/opencv_magsac_pose_errors.txt"));
    let sets = parity_fixture_sets();
    assert_eq!(cv.len(), sets.len() * RUNS as usize, "fixture is stale");
    let cv_errors: Vec<f64> = cv.iter().map(|(_, r, t)| r.max(*t)).collect();
    let mut ours = Vec::new();
    let mut ransac = Vec::new();
    for (i, (name, set)) in sets.iter().enumerate() {
        for run in 0..RUNS {
            let k = i * RUNS as usize + run as usize;
            assert_eq!(cv[k].0, format!("{name}#{run}"), "fixture order");
            for (estimator, out) in [
                (EssentialEstimator::LoMsac, &mut ours),
                (EssentialEstimator::Ransac, &mut ransac),
            ] {
                let cfg = PoseConfig {
                    seed: run,
                    estimator,
                    ..PoseConfig::default()
                };
                let err =
                    match estimate_relative_pose(&set.matches, &set.k0, &set.k1, &cfg).unwrap() {
                        Some(est) => pose_error(&est.cam1_from_cam0, &set.cam1_from_cam0),
                        None => PoseError::FAILED,
                    };
                out.push(err.max_deg());
            }
        }
    }
    let a = PoseAuc::from_errors(&ours).percent();
    let b = PoseAuc::from_errors(&cv_errors).percent();
    let c = PoseAuc::from_errors(&ransac).percent();
    eprintln!(
        "pose AUC@5/10/20: LO-MSAC {:.2} {:.2} {:.2} | OpenCV MAGSAC++ {:.2} {:.2} {:.2} | our RANSAC {:.2} {:.2} {:.2}",
        a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2]
    );
    for (k, t) in [5.0, 10.0, 20.0].iter().enumerate() {
        let se_percent = paired_auc_standard_error(&ours, &cv_errors, *t);
        let diff = a[k] - b[k];
        eprintln!("AUC@{t}: LO-MSAC − MAGSAC++ = {diff:+.2} (standard error {se_percent:.2})");
        assert!(
            diff > -(0.5_f64.max(3.0 * se_percent)),
            "AUC@{t}: LO-MSAC {:.2} is below OpenCV MAGSAC++ {:.2} by more than 3 standard errors",
            a[k],
            b[k]
        );
        // And local optimisation helps over plain RANSAC.
        assert!(
            a[k] >= c[k] - 0.5,
            "AUC@{t}: LO-MSAC {:.2} < RANSAC {:.2}",
            a[k],
            c[k]
        );
    }
}
