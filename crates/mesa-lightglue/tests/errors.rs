//! Bad weights and bad inputs give typed errors or empty match lists, never a panic.

mod common;

use std::collections::HashMap;
use std::path::PathBuf;

use mesa_core::Size;
use mesa_lightglue::{LightGlueConfig, LightGlueError, LighterGlue, WEIGHTS_FILE};
use tch::{Device, Kind, Tensor};

fn fixture() -> HashMap<String, Tensor> {
    let p =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/vectors/synthetic_pair.safetensors");
    common::read_tensors(&p)
}

fn tmp(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("lightglue_errors");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn sizes(v: &HashMap<String, Tensor>) -> (Size, Size) {
    (common::size_of(&v["size0"]), common::size_of(&v["size1"]))
}

#[test]
fn missing_weights_name_the_file_and_the_fix() {
    let p = tmp("does-not-exist").join(WEIGHTS_FILE);
    let err = LighterGlue::load(Some(&p), Device::Cpu).unwrap_err();
    assert!(
        matches!(
            err,
            LightGlueError::Weights(mesa_tch::WeightsError::Missing { .. })
        ),
        "{err:?}"
    );
    let msg = err.to_string();
    assert!(msg.contains(&p.display().to_string()), "{msg}");
    assert!(msg.contains("cargo xtask setup"), "{msg}");
}

#[test]
fn corrupt_weights_name_the_file_and_the_fix() {
    let p = tmp("corrupt.safetensors");
    std::fs::write(&p, b"\x10\x00\x00\x00\x00\x00\x00\x00{not json at all").unwrap();
    let err = LighterGlue::load(Some(&p), Device::Cpu).unwrap_err();
    assert!(
        matches!(
            err,
            LightGlueError::Weights(mesa_tch::WeightsError::Corrupt { .. })
        ),
        "{err:?}"
    );
    let msg = err.to_string();
    assert!(
        msg.contains("corrupt.safetensors") && msg.contains("cargo xtask setup"),
        "{msg}"
    );
}

#[test]
fn wrong_shape_and_missing_tensor_name_file_and_tensor() {
    let Some(path) = common::lighterglue_weights_or_skip() else {
        return;
    };
    let tensors = Tensor::read_safetensors(&path).unwrap();
    // One tensor of the wrong shape.
    let bad: Vec<(String, Tensor)> = tensors
        .iter()
        .map(|(n, t)| {
            let t = if n == "transformers.3.cross_attn.to_v.weight" {
                Tensor::zeros([96, 95], (Kind::Float, Device::Cpu))
            } else {
                t.shallow_clone()
            };
            (n.clone(), t)
        })
        .collect();
    let p = tmp("bad-shape.safetensors");
    Tensor::write_safetensors(&bad, &p).unwrap();
    let err = LighterGlue::load(Some(&p), Device::Cpu).unwrap_err();
    assert!(
        matches!(
            err,
            LightGlueError::Weights(mesa_tch::WeightsError::TensorShape { .. })
        ),
        "{err:?}"
    );
    let msg = err.to_string();
    assert!(
        msg.contains("bad-shape.safetensors")
            && msg.contains("transformers.3.cross_attn.to_v.weight"),
        "{msg}"
    );
    // One tensor missing.
    let fewer: Vec<(String, Tensor)> = tensors
        .iter()
        .filter(|(n, _)| n != "log_assignment.5.final_proj.bias")
        .map(|(n, t)| (n.clone(), t.shallow_clone()))
        .collect();
    let p = tmp("missing-tensor.safetensors");
    Tensor::write_safetensors(&fewer, &p).unwrap();
    let err = LighterGlue::load(Some(&p), Device::Cpu).unwrap_err();
    assert!(
        matches!(
            err,
            LightGlueError::Weights(mesa_tch::WeightsError::MissingTensor { .. })
        ),
        "{err:?}"
    );
    assert!(err.to_string().contains("log_assignment.5.final_proj.bias"));
}

#[test]
fn invalid_config_is_rejected() {
    for cfg in [
        LightGlueConfig {
            width_confidence: Some(0.0),
            ..Default::default()
        },
        LightGlueConfig {
            width_confidence: Some(1.5),
            ..Default::default()
        },
        LightGlueConfig {
            depth_confidence: Some(-1.0),
            ..Default::default()
        },
        LightGlueConfig {
            filter_threshold: f64::NAN,
            ..Default::default()
        },
    ] {
        assert!(
            matches!(cfg.validate(), Err(LightGlueError::Config(_))),
            "{cfg:?}"
        );
        // The config is checked before the weights are read.
        let err =
            LighterGlue::load_with(Some(&tmp("none.safetensors")), Device::Cpu, cfg).unwrap_err();
        assert!(matches!(err, LightGlueError::Config(_)), "{err:?}");
    }
    assert!(LightGlueConfig::default().validate().is_ok());
    assert_eq!(
        LightGlueConfig::default().pruning_threshold(Device::Cpu),
        -1
    );
    assert_eq!(
        LightGlueConfig::default().pruning_threshold(Device::Cuda(0)),
        1536
    );
    let no_flash = LightGlueConfig {
        flash: false,
        ..Default::default()
    };
    assert_eq!(no_flash.pruning_threshold(Device::Cuda(0)), 1024);
}

#[test]
fn zero_keypoints_give_no_matches() {
    let Some(lg) = common::lighterglue_or_skip(LightGlueConfig::default()) else {
        return;
    };
    let v = fixture();
    let (s0, s1) = sizes(&v);
    let k = Tensor::zeros([0, 2], (Kind::Float, Device::Cpu));
    let d = Tensor::zeros([0, 64], (Kind::Float, Device::Cpu));
    let r = lg
        .match_pair(&k, &d, s0, &v["kpts1"], &v["desc1"], s1)
        .unwrap();
    assert!(r.is_empty());
    assert_eq!(r.matches_tensor.size(), [0, 2]);
    let r = lg
        .match_pair(&v["kpts0"], &v["desc0"], s0, &k, &d, s1)
        .unwrap();
    assert!(r.is_empty());
    let r = lg.match_pair(&k, &d, s0, &k, &d, s1).unwrap();
    assert!(r.is_empty());
}

#[test]
fn one_keypoint_per_image_works() {
    for cfg in [
        LightGlueConfig::default(),
        LightGlueConfig::without_pruning(),
    ] {
        let Some(lg) = common::lighterglue_or_skip(cfg) else {
            return;
        };
        let v = fixture();
        let (s0, s1) = sizes(&v);
        let one = |t: &Tensor| t.narrow(0, 0, 1);
        let r = lg
            .match_pair(
                &one(&v["kpts0"]),
                &one(&v["desc0"]),
                s0,
                &one(&v["kpts1"]),
                &one(&v["desc1"]),
                s1,
            )
            .unwrap();
        assert!(r.len() <= 1);
        assert!(r.matches.iter().all(|&(i, j)| i == 0 && j == 0));
        // One against many.
        let r = lg
            .match_pair(
                &one(&v["kpts0"]),
                &one(&v["desc0"]),
                s0,
                &v["kpts1"],
                &v["desc1"],
                s1,
            )
            .unwrap();
        assert!(r.len() <= 1);
    }
}

#[test]
fn non_finite_inputs_are_rejected() {
    let Some(lg) = common::lighterglue_or_skip(LightGlueConfig::default()) else {
        return;
    };
    let v = fixture();
    let (s0, s1) = sizes(&v);
    let desc = v["desc0"].copy();
    let _ = desc.get(3).get(7).fill_(f64::NAN);
    let err = lg
        .match_pair(&v["kpts0"], &desc, s0, &v["kpts1"], &v["desc1"], s1)
        .unwrap_err();
    assert!(matches!(err, LightGlueError::Input(_)), "{err:?}");
    assert!(err.to_string().contains("NaN"), "{err}");
    let kpts = v["kpts1"].copy();
    let _ = kpts.get(0).get(1).fill_(f64::INFINITY);
    let err = lg
        .match_pair(&v["kpts0"], &v["desc0"], s0, &kpts, &v["desc1"], s1)
        .unwrap_err();
    assert!(matches!(err, LightGlueError::Input(_)), "{err:?}");
}

#[test]
fn wrong_shapes_are_rejected() {
    let Some(lg) = common::lighterglue_or_skip(LightGlueConfig::default()) else {
        return;
    };
    let v = fixture();
    let (s0, s1) = sizes(&v);
    let n = v["kpts0"].size()[0];
    let f = (Kind::Float, Device::Cpu);
    // Descriptor dimension other than 64.
    let err = lg
        .match_pair(
            &v["kpts0"],
            &Tensor::zeros([n, 128], f),
            s0,
            &v["kpts1"],
            &v["desc1"],
            s1,
        )
        .unwrap_err();
    assert!(
        matches!(err, LightGlueError::Input(_)) && err.to_string().contains("64"),
        "{err}"
    );
    // Keypoints not (N, 2).
    let err = lg
        .match_pair(
            &Tensor::zeros([n, 3], f),
            &v["desc0"],
            s0,
            &v["kpts1"],
            &v["desc1"],
            s1,
        )
        .unwrap_err();
    assert!(matches!(err, LightGlueError::Input(_)), "{err:?}");
    let err = lg
        .match_pair(
            &v["kpts0"].unsqueeze(0),
            &v["desc0"],
            s0,
            &v["kpts1"],
            &v["desc1"],
            s1,
        )
        .unwrap_err();
    assert!(matches!(err, LightGlueError::Input(_)), "{err:?}");
    // Counts differ.
    let err = lg
        .match_pair(
            &v["kpts0"].narrow(0, 0, 10),
            &v["desc0"],
            s0,
            &v["kpts1"],
            &v["desc1"],
            s1,
        )
        .unwrap_err();
    assert!(err.to_string().contains("10 keypoints"), "{err}");
    // Integer keypoints.
    let err = lg
        .match_pair(
            &v["kpts0"].to_kind(Kind::Int64),
            &v["desc0"],
            s0,
            &v["kpts1"],
            &v["desc1"],
            s1,
        )
        .unwrap_err();
    assert!(matches!(err, LightGlueError::Input(_)), "{err:?}");
    // Empty image size.
    let err = lg
        .match_pair(
            &v["kpts0"],
            &v["desc0"],
            Size::new(0, 240),
            &v["kpts1"],
            &v["desc1"],
            s1,
        )
        .unwrap_err();
    assert!(matches!(err, LightGlueError::Input(_)), "{err:?}");
}

#[test]
fn keypoints_outside_the_image_are_rejected() {
    let Some(lg) = common::lighterglue_or_skip(LightGlueConfig::default()) else {
        return;
    };
    let v = fixture();
    let (_, s1) = sizes(&v);
    // The fixture's image 0 is 320x240: its keypoints are outside a 100x100 image.
    let err = lg
        .match_pair(
            &v["kpts0"],
            &v["desc0"],
            Size::new(100, 100),
            &v["kpts1"],
            &v["desc1"],
            s1,
        )
        .unwrap_err();
    assert!(matches!(err, LightGlueError::Input(_)), "{err:?}");
    assert!(err.to_string().contains("outside"), "{err}");
}

#[test]
fn very_different_image_sizes_work() {
    let Some(lg) = common::lighterglue_or_skip(LightGlueConfig::default()) else {
        return;
    };
    let v = fixture();
    let (s0, _) = sizes(&v);
    // Image 1's keypoints scaled into a 32x24 thumbnail; image 0 declared 20000x15000.
    let k1 = v["kpts1"].shallow_clone() * 0.1;
    let r = lg
        .match_pair(
            &v["kpts0"],
            &v["desc0"],
            Size::new(20000, 15000),
            &k1,
            &v["desc1"],
            Size::new(32, 26),
        )
        .unwrap();
    eprintln!("very different sizes: {} matches", r.len());
    let r2 = lg
        .match_pair(
            &v["kpts0"],
            &v["desc0"],
            s0,
            &k1,
            &v["desc1"],
            Size::new(32, 26),
        )
        .unwrap();
    assert!(r2
        .scores
        .iter()
        .all(|s| s.is_finite() && *s > 0.1 && *s <= 1.0));
}

#[test]
fn pruning_every_point_gives_no_matches() {
    // 1 − 1e-9 rounds to 1 in f32: no matchability is above it, so layer 0 prunes every point.
    let cfg = LightGlueConfig {
        width_confidence: Some(1e-9),
        ..Default::default()
    };
    let Some(lg) = common::lighterglue_or_skip(cfg) else {
        return;
    };
    let v = fixture();
    let (s0, s1) = sizes(&v);
    let r = lg
        .match_pair(&v["kpts0"], &v["desc0"], s0, &v["kpts1"], &v["desc1"], s1)
        .unwrap();
    assert!(r.is_empty());
    assert_eq!((r.kept0, r.kept1, r.layers), (0, 0, 1));
}

#[test]
fn early_stopping_and_thresholds_run() {
    let cfg = LightGlueConfig {
        depth_confidence: Some(0.95),
        ..Default::default()
    };
    let Some(mut lg) = common::lighterglue_or_skip(cfg) else {
        return;
    };
    let v = fixture();
    let (s0, s1) = sizes(&v);
    let r = lg
        .match_pair(&v["kpts0"], &v["desc0"], s0, &v["kpts1"], &v["desc1"], s1)
        .unwrap();
    assert!((1..=6).contains(&r.layers));
    eprintln!("early stopping: {} layers, {} matches", r.layers, r.len());
    // A stricter filter keeps a subset.
    lg.set_config(LightGlueConfig::default()).unwrap();
    let loose = lg
        .match_pair(&v["kpts0"], &v["desc0"], s0, &v["kpts1"], &v["desc1"], s1)
        .unwrap();
    lg.set_config(LightGlueConfig {
        filter_threshold: 0.9,
        ..Default::default()
    })
    .unwrap();
    let strict = lg
        .match_pair(&v["kpts0"], &v["desc0"], s0, &v["kpts1"], &v["desc1"], s1)
        .unwrap();
    assert!(strict.len() < loose.len());
    assert!(strict.matches.iter().all(|m| loose.matches.contains(m)));
    assert!(strict.scores.iter().all(|&s| s > 0.9));
}
