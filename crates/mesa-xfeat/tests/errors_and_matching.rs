//! Weight-loading errors and the mutual-nearest-neighbour matcher against brute force.

mod common;

use std::path::PathBuf;

use mesa_xfeat::{match_mnn_indices, XFeat, XFeatError};
use proptest::prelude::*;
use tch::{Device, Kind, Tensor};

fn tmp(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("xfeat_errors");
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

#[test]
fn missing_weights_name_the_file_and_the_setup() {
    let p = tmp("does-not-exist.safetensors");
    let err = XFeat::load(Some(&p), Device::Cpu).unwrap_err();
    let msg = err.to_string();
    assert!(
        matches!(
            err,
            XFeatError::Weights(mesa_tch::WeightsError::Missing { .. })
        ),
        "{msg}"
    );
    assert!(
        msg.contains("does-not-exist.safetensors") && msg.contains("cargo xtask setup"),
        "{msg}"
    );
}

#[test]
fn corrupt_weights_name_the_file() {
    let p = tmp("corrupt.safetensors");
    std::fs::write(&p, b"\x10\x00\x00\x00\x00\x00\x00\x00{not json at all").unwrap();
    let err = XFeat::load(Some(&p), Device::Cpu).unwrap_err();
    let msg = err.to_string();
    assert!(
        matches!(
            err,
            XFeatError::Weights(mesa_tch::WeightsError::Corrupt { .. })
        ),
        "{msg}"
    );
    assert!(
        msg.contains("corrupt.safetensors") && msg.contains("cargo xtask setup"),
        "{msg}"
    );
}

#[test]
fn wrong_shape_and_missing_tensor_name_the_tensor() {
    let Some(src) = common::xfeat_weights_or_skip() else {
        return;
    };
    let mut tensors = common::read_tensors(&src);
    tensors.insert(
        "block3.1.layer.0.weight".into(),
        Tensor::zeros([64, 64, 1, 1], (Kind::Float, Device::Cpu)),
    );
    let list: Vec<(String, Tensor)> = tensors.into_iter().collect();
    let p = tmp("wrong-shape.safetensors");
    Tensor::write_safetensors(&list, &p).unwrap();
    let err = XFeat::load(Some(&p), Device::Cpu).unwrap_err();
    let msg = err.to_string();
    assert!(
        matches!(
            err,
            XFeatError::Weights(mesa_tch::WeightsError::TensorShape { .. })
        ),
        "{msg}"
    );
    assert!(
        msg.contains("block3.1.layer.0.weight") && msg.contains("[64, 64, 3, 3]"),
        "{msg}"
    );

    let list: Vec<(String, Tensor)> = common::read_tensors(&src)
        .into_iter()
        .filter(|(n, _)| n != "keypoint_head.3.bias")
        .collect();
    let p = tmp("missing-tensor.safetensors");
    Tensor::write_safetensors(&list, &p).unwrap();
    let msg = XFeat::load(Some(&p), Device::Cpu).unwrap_err().to_string();
    assert!(
        msg.contains("keypoint_head.3.bias") && msg.contains("missing"),
        "{msg}"
    );
}

#[test]
fn input_too_small_is_an_error() {
    let Some(xfeat) = common::xfeat_or_skip() else {
        return;
    };
    let img = mesa_core::RgbImage::black(20, 40);
    let msg = xfeat.detect_and_compute(&img, 10).unwrap_err().to_string();
    assert!(msg.contains("too small"), "{msg}");
    let flat = mesa_core::RgbImage::black(64, 64);
    let f = xfeat.detect_and_compute(&flat, 10).unwrap();
    assert!(f.is_empty(), "a constant image has no keypoints");
}

fn brute_force(a: &[Vec<f32>], b: &[Vec<f32>], min_cossim: f32) -> Vec<(usize, usize)> {
    let dot = |x: &[f32], y: &[f32]| x.iter().zip(y).map(|(p, q)| p * q).sum::<f32>();
    let argmax = |row: Vec<f32>| {
        let mut best = 0;
        for (k, v) in row.iter().enumerate() {
            if *v > row[best] {
                best = k;
            }
        }
        (best, row[best])
    };
    let mut out = Vec::new();
    for (i, x) in a.iter().enumerate() {
        let (j, s) = argmax(b.iter().map(|y| dot(x, y)).collect());
        let (i_back, _) = argmax(a.iter().map(|z| dot(&b[j], z)).collect());
        if i_back == i && (min_cossim <= 0.0 || s > min_cossim) {
            out.push((i, j));
        }
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    #[test]
    fn mnn_equals_brute_force(n0 in 1usize..12, n1 in 1usize..12, seed in 0u64..1000, thr in prop_oneof![Just(-1.0f32), 0.0f32..0.9]) {
        // Integer-valued small vectors keep dot products exact, so ties resolve the same way.
        let gen = |n: usize, salt: u64| -> Vec<Vec<f32>> {
            (0..n).map(|i| (0..8).map(|d| {
                let h = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(salt.wrapping_mul(1442695040888963407))
                    .wrapping_add(((i * 8 + d) as u64).wrapping_mul(2862933555777941757));
                let h = (h ^ (h >> 29)).wrapping_mul(0xBF58476D1CE4E5B9) >> 59;
                h as f32 - 16.0
            }).collect()).collect()
        };
        let (a, b) = (gen(n0, 1), gen(n1, 2));
        let norm = |v: &Vec<Vec<f32>>| -> Vec<Vec<f32>> { v.iter().map(|r| { let n = r.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-6); r.iter().map(|x| x / n).collect() }).collect() };
        let (a, b) = (norm(&a), norm(&b));
        let ta = Tensor::from_slice(&a.concat()).view([n0 as i64, 8]);
        let tb = Tensor::from_slice(&b.concat()).view([n1 as i64, 8]);
        let got: Vec<(usize, usize)> = match_mnn_indices(&ta, &tb, thr).unwrap().into_iter().map(|(i, j, _)| (i, j)).collect();
        // Ties between distinct vectors are rare with normalised random ints; only compare when
        // every row's maximum is unique.
        let unique = |x: &[Vec<f32>], y: &[Vec<f32>]| x.iter().all(|r| {
            let s: Vec<f32> = y.iter().map(|c| r.iter().zip(c).map(|(p, q)| p * q).sum()).collect();
            let m = s.iter().cloned().fold(f32::MIN, f32::max);
            s.iter().filter(|v| (**v - m).abs() < 1e-5).count() == 1
        });
        prop_assume!(unique(&a, &b) && unique(&b, &a));
        prop_assert_eq!(got, brute_force(&a, &b, thr));
    }
}

#[test]
fn empty_sets_give_no_matches() {
    let a = Tensor::zeros([0, 64], (Kind::Float, Device::Cpu));
    let b = Tensor::ones([3, 64], (Kind::Float, Device::Cpu));
    assert!(match_mnn_indices(&a, &b, -1.0).unwrap().is_empty());
    assert!(match_mnn_indices(&b, &a, -1.0).unwrap().is_empty());
    assert!(
        match_mnn_indices(&b, &Tensor::ones([3, 8], (Kind::Float, Device::Cpu)), -1.0).is_err()
    );
}
