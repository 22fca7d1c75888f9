//! Bad inputs and bad weights files give typed errors naming the problem, never a panic.

mod common;

use std::path::PathBuf;

use mesa_aliked::{Aliked, AlikedConfig, AlikedError, AlikedVariant, WeightsError};
use mesa_core::RgbImage;
use tch::{Device, Kind, Tensor};

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mesa-aliked-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn load(path: &std::path::Path) -> Result<Aliked, AlikedError> {
    Aliked::load_with(
        Some(path),
        Device::Cpu,
        AlikedVariant::N16,
        AlikedConfig::default(),
    )
}

#[test]
fn missing_corrupt_and_incomplete_weights_are_named() {
    let d = temp_dir("weights");
    let missing = d.join("none.safetensors");
    let e = load(&missing).unwrap_err();
    assert!(
        matches!(e, AlikedError::Weights(WeightsError::Missing { .. })),
        "{e}"
    );
    assert!(
        e.to_string().contains("none.safetensors") && e.to_string().contains("ALIKED"),
        "{e}"
    );

    let corrupt = d.join("corrupt.safetensors");
    std::fs::write(&corrupt, b"\x10\x00\x00\x00\x00\x00\x00\x00{not json").unwrap();
    let e = load(&corrupt).unwrap_err();
    assert!(
        matches!(e, AlikedError::Weights(WeightsError::Corrupt { .. })),
        "{e}"
    );

    // A file with one right tensor and one of the wrong shape, the rest missing.
    let partial = d.join("partial.safetensors");
    let w = Tensor::zeros([16, 3, 3, 3], (Kind::Float, Device::Cpu));
    let bad = Tensor::zeros([3], (Kind::Float, Device::Cpu));
    Tensor::write_safetensors(
        &[("block1.conv1.weight", &w), ("block1.bn1.weight", &bad)],
        &partial,
    )
    .unwrap();
    let e = load(&partial).unwrap_err();
    assert!(
        matches!(e, AlikedError::Weights(WeightsError::TensorShape { .. })),
        "{e}"
    );
    assert!(e.to_string().contains("block1.bn1.weight"), "{e}");
    Tensor::write_safetensors(&[("block1.conv1.weight", &w)], &partial).unwrap();
    let e = load(&partial).unwrap_err();
    assert!(
        matches!(e, AlikedError::Weights(WeightsError::MissingTensor { .. })),
        "{e}"
    );
}

#[test]
fn bad_configurations_are_rejected() {
    for (config, needle) in [
        (
            AlikedConfig {
                max_side: Some(8),
                ..AlikedConfig::default()
            },
            "max_side",
        ),
        (
            AlikedConfig {
                detection_threshold: f32::NAN,
                ..AlikedConfig::default()
            },
            "detection_threshold",
        ),
        (
            AlikedConfig {
                max_keypoints: Some(0),
                ..AlikedConfig::default()
            },
            "max_keypoints",
        ),
        (
            AlikedConfig {
                max_keypoints: Some(usize::MAX),
                ..AlikedConfig::default()
            },
            "max_keypoints",
        ),
        (
            AlikedConfig {
                nms_radius: 0,
                ..AlikedConfig::default()
            },
            "nms_radius",
        ),
    ] {
        let e = config.validate().unwrap_err();
        assert!(
            matches!(e, AlikedError::Config(_)) && e.to_string().contains(needle),
            "{e}"
        );
    }
}

#[test]
fn bad_images_are_errors_and_a_flat_image_is_no_fault() {
    let Some(aliked) = common::aliked_or_skip(AlikedConfig::default()) else {
        return;
    };
    // A strip whose short side would be under 8 network pixels (1024 x 6).
    let strip = RgbImage::black(640, 4);
    let e = aliked.extract(&strip).unwrap_err();
    assert!(
        matches!(e, AlikedError::Input(_)) && e.to_string().contains("too small"),
        "{e}"
    );
    // At its own size, an image too small to detect anything in.
    let mut native = common::aliked_or_skip(AlikedConfig::default()).unwrap();
    native
        .set_config(AlikedConfig {
            max_side: None,
            ..AlikedConfig::default()
        })
        .unwrap();
    let e = native.extract(&RgbImage::black(20, 6)).unwrap_err();
    assert!(e.to_string().contains("too small"), "{e}");

    let nan = Tensor::full([1, 3, 64, 64], f64::NAN, (Kind::Float, Device::Cpu));
    let e = aliked.extract_tensor(&nan).unwrap_err();
    assert!(e.to_string().contains("NaN"), "{e}");
    let wrong = Tensor::zeros([3, 64, 64], (Kind::Float, Device::Cpu));
    let e = aliked.extract_tensor(&wrong).unwrap_err();
    assert!(e.to_string().contains("(1, 3, H, W)"), "{e}");
    let ints = Tensor::zeros([1, 3, 64, 64], (Kind::Int64, Device::Cpu));
    let e = aliked.extract_tensor(&ints).unwrap_err();
    assert!(e.to_string().contains("floating point"), "{e}");

    // A flat image: the score map is flat inside, so NMS keeps plateaus (as the package does);
    // whatever is found, keypoints, scores and descriptors agree in number.
    let grey = RgbImage::from_raw(96, 64, vec![128; 96 * 64 * 3]).unwrap();
    let f = aliked.extract(&grey).unwrap();
    eprintln!("flat image: {} keypoints", f.len());
    assert_eq!(f.scores.len(), f.len());
    assert_eq!(f.descriptors.size()[1], 128);
    assert_eq!(f.descriptors.size()[0] as usize, f.len());
}

#[test]
fn one_keypoint_budget_gives_the_best_keypoint() {
    let Some(all) = common::aliked_or_skip(AlikedConfig::default()) else {
        return;
    };
    let v = common::fixture();
    let image = common::image_of(&v["image0"]);
    let every = all.extract(&image).unwrap();
    let one = common::aliked_or_skip(AlikedConfig {
        max_keypoints: Some(1),
        ..AlikedConfig::default()
    })
    .unwrap()
    .extract(&image)
    .unwrap();
    // The budget ranks by the score at the keypoint's pixel (before the sub-pixel refinement),
    // so the one kept is one of the full set's, with a score near the best refined score.
    assert_eq!(one.len(), 1);
    let k = one.keypoints[0];
    let same = every
        .keypoints
        .iter()
        .position(|e| (e[0] - k[0]).abs() < 1e-4 && (e[1] - k[1]).abs() < 1e-4);
    let i = same.expect("the kept keypoint is one of the full set's");
    assert!((every.scores[i] - one.scores[0]).abs() < 1e-6);
    let best = every.scores.iter().cloned().fold(f32::MIN, f32::max);
    assert!(one.scores[0] > 0.95 * best, "{} vs {best}", one.scores[0]);
}
