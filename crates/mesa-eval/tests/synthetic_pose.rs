//! Known-number tests of the pose pipeline on synthetic two-view sets.

#![allow(clippy::neg_cmp_op_on_partial_ord)]
use mesa_eval::synthetic::{two_view_set, TwoViewParams};
use mesa_eval::{estimate_relative_pose, pose_error, Correspondence, PoseConfig};

#[test]
fn noiseless_sets_recover_the_pose_to_a_tenth_of_a_degree() {
    for seed in 0..20 {
        let p = TwoViewParams {
            rotation_deg: 3.0 + seed as f64 * 1.5,
            ..TwoViewParams::default()
        };
        let set = two_view_set(seed, &p);
        let est = estimate_relative_pose(&set.matches, &set.k0, &set.k1, &PoseConfig::default())
            .unwrap()
            .unwrap();
        let e = pose_error(&est.cam1_from_cam0, &set.cam1_from_cam0);
        assert!(e.r_err_deg < 0.1 && e.t_err_deg < 0.1, "seed {seed}: {e:?}");
        assert_eq!(
            est.num_inliers,
            set.matches.len(),
            "seed {seed}: every noiseless match is an inlier"
        );
        // the translation is recovered with its sign (cheirality), not only up to sign
        let t = est.cam1_from_cam0.translation;
        let g = set.cam1_from_cam0.translation;
        let n = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
        assert!(
            t[0] * g[0] / n + t[1] * g[1] / n + t[2] * g[2] / n > 0.999,
            "seed {seed}"
        );
    }
}

#[test]
fn noise_and_outliers_are_handled() {
    let mut worst: f64 = 0.0;
    for seed in 0..10 {
        let p = TwoViewParams {
            noise_px: 0.5,
            outlier_ratio: 0.3,
            num_matches: 300,
            ..TwoViewParams::default()
        };
        let set = two_view_set(100 + seed, &p);
        let est = estimate_relative_pose(&set.matches, &set.k0, &set.k1, &PoseConfig::default())
            .unwrap()
            .unwrap();
        let e = pose_error(&est.cam1_from_cam0, &set.cam1_from_cam0);
        worst = worst.max(e.max_deg());
        // outliers are (mostly) rejected
        let wrong = est
            .inliers
            .iter()
            .zip(&set.is_inlier)
            .filter(|(a, b)| **a && !**b)
            .count();
        assert!(wrong < 10, "seed {seed}: {wrong} outliers accepted");
    }
    assert!(worst < 5.0, "worst error {worst}°");
}

#[test]
fn too_few_matches_and_bad_input() {
    let set = two_view_set(1, &TwoViewParams::default());
    let four = &set.matches[..4];
    assert!(
        estimate_relative_pose(four, &set.k0, &set.k1, &PoseConfig::default())
            .unwrap()
            .is_none()
    );
    // exactly five: every 5-point solution is a candidate; the true pose is among them.
    let five = &set.matches[..5];
    let est = estimate_relative_pose(five, &set.k0, &set.k1, &PoseConfig::default()).unwrap();
    assert!(est.is_some());
    let mut bad = set.matches.clone();
    bad[3] = Correspondence {
        x0: f32::NAN,
        ..bad[3]
    };
    assert!(estimate_relative_pose(&bad, &set.k0, &set.k1, &PoseConfig::default()).is_err());
    let mut k = set.k0;
    k.fx = 0.0;
    assert!(estimate_relative_pose(&set.matches, &k, &set.k1, &PoseConfig::default()).is_err());
}

#[test]
fn deterministic_for_a_seed() {
    let p = TwoViewParams {
        noise_px: 1.0,
        outlier_ratio: 0.2,
        ..TwoViewParams::default()
    };
    let set = two_view_set(7, &p);
    let cfg = PoseConfig {
        seed: 42,
        ..PoseConfig::default()
    };
    let a = estimate_relative_pose(&set.matches, &set.k0, &set.k1, &cfg)
        .unwrap()
        .unwrap();
    let b = estimate_relative_pose(&set.matches, &set.k0, &set.k1, &cfg)
        .unwrap()
        .unwrap();
    assert_eq!(a, b);
}
