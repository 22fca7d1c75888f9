//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use mesa_aliked::{Aliked, AlikedConfig, AlikedFeatures, AlikedVariant};
use mesa_core::RgbImage;
use tch::{Device, Tensor};

/// Loads ALIKED (`aliked-n16`) from the default weights on the CPU (2 threads) with `config`,
/// or None after a loud skip when the weights have not been made yet (`cargo xtask setup`; a
/// failure under `MESA_REQUIRE_ASSETS=1`).
pub fn aliked_or_skip(config: AlikedConfig) -> Option<Aliked> {
    mesa_aliked::set_cpu_threads(2);
    mesa_testkit::require_weights(mesa_aliked::resolve_weights_path(None), "ALIKED weights")?;
    Some(Aliked::load_with(None, Device::Cpu, AlikedVariant::N16, config).expect("weights load"))
}

/// The committed fixture written by `tools/aliked_reference.py --fixture`.
pub fn fixture() -> HashMap<String, Tensor> {
    read_tensors(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/vectors/synthetic_pair.safetensors"),
    )
}

/// Every tensor of a safetensors file by name.
pub fn read_tensors(path: &Path) -> HashMap<String, Tensor> {
    Tensor::read_safetensors(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .into_iter()
        .collect()
}

/// An RGB image from an `(H, W, 3)` u8 tensor.
pub fn image_of(t: &Tensor) -> RgbImage {
    let s = t.size();
    let data = Vec::<u8>::try_from(t.reshape([-1])).unwrap();
    RgbImage::from_raw(s[1] as u32, s[0] as u32, data).unwrap()
}

/// An `(H, W, 3)` u8 tensor of an RGB image.
pub fn tensor_of(image: &RgbImage) -> Tensor {
    Tensor::from_slice(image.as_raw()).view([image.height() as i64, image.width() as i64, 3])
}

/// Largest absolute difference of two tensors of one shape.
pub fn max_abs_diff(a: &Tensor, b: &Tensor) -> f64 {
    assert_eq!(a.size(), b.size(), "shapes differ");
    if a.numel() == 0 {
        return 0.0;
    }
    (a - b).abs().max().double_value(&[])
}

/// Checks our features against the reference's (`kpts`, `scores`, `desc` tensors): the same
/// keypoints in the same order, keypoints, scores and descriptors within `tol`. Prints the
/// figures.
pub fn assert_features(
    what: &str,
    ours: &AlikedFeatures,
    kpts: &Tensor,
    scores: &Tensor,
    desc: &Tensor,
    tol: f64,
) {
    let n = kpts.size()[0] as usize;
    assert_eq!(
        ours.len(),
        n,
        "{what}: {} keypoints, the package finds {n}",
        ours.len()
    );
    let k = ours.keypoints_tensor(Device::Cpu).unwrap();
    let s = Tensor::from_slice(&ours.scores);
    let d = ours.descriptors.to_device(Device::Cpu);
    let (ek, es, ed) = (
        max_abs_diff(&k, kpts),
        max_abs_diff(&s, scores),
        max_abs_diff(&d, desc),
    );
    eprintln!("{what}: {n} keypoints; max |Δ| keypoints {ek:.2e} px, scores {es:.2e}, descriptors {ed:.2e}");
    assert!(ek <= tol && es <= tol && ed <= tol, "{what}: beyond {tol}");
}

/// `(W, H)` of a 2-element i64 tensor.
pub fn size_of(t: &Tensor) -> mesa_core::Size {
    let v = Vec::<i64>::try_from(t).unwrap();
    mesa_core::Size::new(v[0] as u32, v[1] as u32)
}
