//! Runs `tools/opencv_pose_oracle.py` live when the project venv has cv2 (skips loudly
//! otherwise): the committed fixture must be what the oracle produces now, and on noiseless
//! sets OpenCV and we both recover the pose to < 0.1°.

#![allow(clippy::neg_cmp_op_on_partial_ord)]
use std::path::PathBuf;
use std::process::Command;

use mesa_eval::synthetic::{oracle_json, parity_fixture_sets, two_view_set, TwoViewParams};
use mesa_eval::{estimate_relative_pose, pose_error, PoseConfig};

fn run_oracle(py: &PathBuf, json: &str, tag: &str, runs: u32) -> Vec<(String, f64, f64)> {
    let dir = std::env::temp_dir().join(format!("mesa-eval-oracle-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let input = dir.join("pairs.json");
    std::fs::write(&input, json).unwrap();
    let out = Command::new(py)
        .arg(mesa_testkit::project_root().join("tools/opencv_pose_oracle.py"))
        .arg("--input")
        .arg(&input)
        .args(["--runs", &runs.to_string(), "--seed", "0"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "oracle failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let t: Vec<&str> = l.split_whitespace().collect();
            (
                t[0].to_string(),
                t[1].parse().unwrap(),
                t[2].parse().unwrap(),
            )
        })
        .collect()
}

#[test]
fn oracle_reproduces_the_fixture_and_agrees_on_noiseless_sets() {
    let Some(py) = mesa_testkit::require_python_modules(&["cv2", "numpy"]) else {
        return;
    };
    // 1. the committed fixture is current (first 12 pairs, all runs)
    let sets: Vec<_> = parity_fixture_sets().into_iter().take(12).collect();
    let live = run_oracle(&py, &oracle_json(&sets), "fixture", 5);
    let committed: Vec<(String, f64, f64)> = include_str!("fixtures/opencv_pose_errors.txt")
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .take(live.len())
        .map(|l| {
            let t: Vec<&str> = l.split_whitespace().collect();
            (
                t[0].to_string(),
                t[1].parse().unwrap(),
                t[2].parse().unwrap(),
            )
        })
        .collect();
    for (a, b) in live.iter().zip(&committed) {
        assert_eq!(a.0, b.0);
        assert!(
            (a.1 - b.1).abs() < 1e-4 && (a.2 - b.2).abs() < 1e-4,
            "fixture stale at {}: live {a:?} committed {b:?}",
            a.0
        );
    }
    // 2. noiseless sets: both < 0.1°
    let clean: Vec<(String, _)> = (0..8)
        .map(|i| {
            (
                format!("clean{i}"),
                two_view_set(
                    500 + i,
                    &TwoViewParams {
                        rotation_deg: 12.0,
                        ..TwoViewParams::default()
                    },
                ),
            )
        })
        .collect();
    let cv = run_oracle(&py, &oracle_json(&clean), "clean", 1);
    for ((name, set), (_, r, t)) in clean.iter().zip(&cv) {
        let est = estimate_relative_pose(&set.matches, &set.k0, &set.k1, &PoseConfig::default())
            .unwrap()
            .unwrap();
        let e = pose_error(&est.cam1_from_cam0, &set.cam1_from_cam0);
        assert!(e.max_deg() < 0.1, "{name}: ours {e:?}");
        assert!(r.max(*t) < 0.1, "{name}: OpenCV {r} {t}");
    }
}
