//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::collections::HashMap;
use std::path::PathBuf;

use mesa_xfeat::{resolve_weights_path, XFeat};
use tch::{Device, Tensor};

/// The default XFeat weights file, or None after a loud skip when it has not been made yet
/// (`cargo xtask setup`; a failure under `MESA_REQUIRE_ASSETS=1`).
pub fn xfeat_weights_or_skip() -> Option<PathBuf> {
    mesa_testkit::require_weights(resolve_weights_path(None), "XFeat weights")
}

/// Loads XFeat from the default weights, or None after a loud skip when the weights have not
/// been made yet ([`xfeat_weights_or_skip`]).
pub fn xfeat_or_skip() -> Option<XFeat> {
    mesa_xfeat::set_cpu_threads(2);
    xfeat_weights_or_skip()?;
    Some(XFeat::load(None, Device::Cpu).expect("weights load"))
}

/// Every tensor of a safetensors file by name.
pub fn read_tensors(path: &std::path::Path) -> HashMap<String, Tensor> {
    Tensor::read_safetensors(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .into_iter()
        .collect()
}

/// Rows of an (N, D) f32 tensor.
pub fn rows(t: &Tensor) -> Vec<Vec<f32>> {
    let size = t.size();
    let d = *size.last().unwrap() as usize;
    let flat = Vec::<f32>::try_from(t.reshape([-1])).unwrap();
    if d == 0 {
        return Vec::new();
    }
    flat.chunks_exact(d).map(|c| c.to_vec()).collect()
}

/// Asserts |a − b| ≤ rel·max|b| + 1e-7 elementwise, with shapes equal; prints the worst error.
pub fn assert_close(what: &str, a: &Tensor, b: &Tensor, rel: f64) {
    assert_eq!(a.size(), b.size(), "{what}: shapes");
    let scale = b.abs().max().double_value(&[]);
    let err = (a - b).abs().max().double_value(&[]);
    eprintln!("{what}: max abs error {err:.3e} (max |ref| {scale:.3e})");
    assert!(
        err <= rel * scale + 1e-7,
        "{what}: max abs error {err:e} exceeds {rel:e} × {scale:e}"
    );
}

/// Compares our sparse features with the reference's: identical keypoint sets (ties at the
/// top-k boundary allowed), scores and descriptors within `rel` relative.
#[allow(clippy::too_many_arguments)]
pub fn assert_same_features(
    what: &str,
    ours_kp: &[[f32; 2]],
    ours_scores: &[f32],
    ours_desc: &[Vec<f32>],
    ref_kp: &Tensor,
    ref_scores: &Tensor,
    ref_desc: &Tensor,
    top_k_reached: bool,
    rel: f32,
) {
    let rk = rows(ref_kp);
    let rs = Vec::<f32>::try_from(ref_scores).unwrap();
    let rd = rows(ref_desc);
    assert_eq!(ours_kp.len(), rk.len(), "{what}: number of keypoints");
    let key = |p: &[f32]| ((p[0] * 16.0).round() as i64, (p[1] * 16.0).round() as i64);
    let ours: HashMap<_, usize> = ours_kp
        .iter()
        .enumerate()
        .map(|(i, p)| (key(p), i))
        .collect();
    let min_ref = rs.iter().cloned().fold(f32::INFINITY, f32::min);
    let mut missing = 0;
    for (r, p) in rk.iter().enumerate() {
        match ours.get(&key(p)) {
            Some(&i) => {
                assert!(
                    (ours_scores[i] - rs[r]).abs() <= rel * rs[r].abs() + 1e-7,
                    "{what}: score of keypoint {p:?}: {} vs {}",
                    ours_scores[i],
                    rs[r]
                );
                if r < rd.len() {
                    let err = ours_desc[i]
                        .iter()
                        .zip(&rd[r])
                        .map(|(a, b)| (a - b).abs())
                        .fold(0f32, f32::max);
                    assert!(
                        err <= rel,
                        "{what}: descriptor of keypoint {p:?} differs by {err}"
                    );
                }
            }
            None => {
                // Only a keypoint tied with the last kept score may be swapped for another.
                assert!(
                    top_k_reached && (rs[r] - min_ref).abs() <= 1e-6,
                    "{what}: reference keypoint {p:?} (score {}) not found",
                    rs[r]
                );
                missing += 1;
            }
        }
    }
    // Scores are sorted best first on both sides and equal as sequences.
    for (k, (a, b)) in ours_scores.iter().zip(&rs).enumerate() {
        assert!(
            (a - b).abs() <= rel * b.abs() + 1e-7,
            "{what}: score #{k}: {a} vs {b}"
        );
    }
    eprintln!(
        "{what}: {} keypoints identical ({missing} swapped at a top-k tie), {} descriptors compared",
        rk.len() - missing,
        rd.len().min(rk.len())
    );
}
