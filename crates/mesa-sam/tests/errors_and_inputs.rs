//! Bad weights and awkward inputs: clear errors, no panics.

mod common;

use std::path::PathBuf;

use mesa_core::RgbImage;
use mesa_sam::{AmgOptions, AutomaticMaskGenerator, MobileSam, Prompt, SamError};
use tch::{Device, Tensor};

fn tmp(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("sam_errors");
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

#[test]
fn missing_weights_name_the_file_and_the_fix() {
    let p = tmp("does_not_exist.safetensors");
    let err = MobileSam::load(Some(&p), Device::Cpu).unwrap_err();
    let msg = err.to_string();
    assert!(
        matches!(
            err,
            SamError::Weights(mesa_tch::WeightsError::Missing { .. })
        ),
        "{msg}"
    );
    assert!(
        msg.contains("does_not_exist.safetensors") && msg.contains("cargo xtask setup"),
        "{msg}"
    );
}

#[test]
fn corrupt_weights_are_reported() {
    let p = tmp("corrupt.safetensors");
    std::fs::write(&p, b"\x10\x00\x00\x00\x00\x00\x00\x00not json at all!").unwrap();
    let err = MobileSam::load(Some(&p), Device::Cpu).unwrap_err();
    let msg = err.to_string();
    assert!(
        matches!(
            err,
            SamError::Weights(mesa_tch::WeightsError::Corrupt { .. })
        ),
        "{msg}"
    );
    assert!(
        msg.contains("corrupt.safetensors") && msg.contains("cargo xtask setup"),
        "{msg}"
    );
}

#[test]
fn wrong_shapes_and_missing_tensors_name_the_tensor() {
    let Some(real) = common::sam_weights_or_skip() else {
        return;
    };
    let tensors = Tensor::read_safetensors(&real).unwrap();
    let bad_name = "mask_decoder.iou_token.weight";
    let bad: Vec<(String, Tensor)> = tensors
        .iter()
        .map(|(n, t)| {
            if n == bad_name {
                (
                    n.clone(),
                    Tensor::zeros([1, 255], (tch::Kind::Float, Device::Cpu)),
                )
            } else {
                (n.clone(), t.shallow_clone())
            }
        })
        .collect();
    let p = tmp("wrong_shape.safetensors");
    Tensor::write_safetensors(&bad, &p).unwrap();
    let err = MobileSam::load(Some(&p), Device::Cpu).unwrap_err();
    let msg = err.to_string();
    assert!(
        matches!(
            err,
            SamError::Weights(mesa_tch::WeightsError::TensorShape { .. })
        ),
        "{msg}"
    );
    assert!(msg.contains(bad_name) && msg.contains("[1, 255]"), "{msg}");

    let missing_name = "image_encoder.neck.2.weight";
    let fewer: Vec<(String, Tensor)> = tensors
        .iter()
        .filter(|(n, _)| n != missing_name)
        .map(|(n, t)| (n.clone(), t.shallow_clone()))
        .collect();
    let p = tmp("missing_tensor.safetensors");
    Tensor::write_safetensors(&fewer, &p).unwrap();
    let err = MobileSam::load(Some(&p), Device::Cpu).unwrap_err();
    assert!(
        matches!(
            err,
            SamError::Weights(mesa_tch::WeightsError::MissingTensor { .. })
        ),
        "{err}"
    );
    assert!(err.to_string().contains(missing_name), "{err}");
}

fn striped(w: u32, h: u32) -> RgbImage {
    let mut img = RgbImage::black(w, h);
    for (i, px) in img.as_raw_mut().chunks_exact_mut(3).enumerate() {
        let (x, y) = (i as u32 % w, i as u32 / w);
        let v = if (x / 7 + y / 5) % 2 == 0 { 200 } else { 30 };
        px.copy_from_slice(&[v, (x * 255 / w.max(1)) as u8, 90]);
    }
    img
}

#[test]
fn tiny_elongated_and_grey_images_work() {
    let Some(sam) = common::sam_or_skip() else {
        return;
    };
    let opts = AmgOptions {
        points_per_side: 2,
        ..Default::default()
    };
    let gen = AutomaticMaskGenerator::new(&sam, opts);
    for (w, h) in [(1, 1), (3, 500), (500, 3), (2, 1), (5000, 2), (1400, 90)] {
        let img = striped(w, h);
        let emb = sam.encode(&img).unwrap();
        assert_eq!(emb.embedding.size(), [1, 256, 64, 64]);
        let pred = sam
            .predict(&emb, &Prompt::point(w as f64 / 2.0, h as f64 / 2.0), true)
            .unwrap();
        assert_eq!(pred.logits.size(), [1, 3, h as i64, w as i64]);
        let bx = sam
            .predict(&emb, &Prompt::boxed([0.0, 0.0, w as f64, h as f64]), false)
            .unwrap();
        assert_eq!(bx.logits.size(), [1, 1, h as i64, w as i64]);
        let masks = gen.generate(&img).unwrap();
        for m in &masks {
            assert_eq!(m.mask.frame(), img.size());
        }
        eprintln!("{w}x{h}: {} masks", masks.len());
    }
    // Grey: the caller gives R = G = B.
    let mut grey = striped(120, 80);
    for px in grey.as_raw_mut().chunks_exact_mut(3) {
        let g = px[0];
        px.copy_from_slice(&[g, g, g]);
    }
    assert!(gen.generate(&grey).is_ok());
}

#[test]
fn flat_images_give_at_most_one_mask() {
    let Some(sam) = common::sam_or_skip() else {
        return;
    };
    let opts = AmgOptions {
        points_per_side: 8,
        ..Default::default()
    };
    let gen = AutomaticMaskGenerator::new(&sam, opts);
    for v in [0u8, 128, 255] {
        let mut img = RgbImage::black(64, 48);
        img.as_raw_mut().fill(v);
        let masks = gen.generate(&img).unwrap();
        eprintln!("flat {v}: {} masks", masks.len());
        assert!(masks.len() <= 1, "flat image gave {} masks", masks.len());
    }
}

#[test]
fn bad_prompts_and_options_are_errors() {
    let Some(sam) = common::sam_or_skip() else {
        return;
    };
    let emb = sam.encode(&striped(40, 30)).unwrap();
    assert!(matches!(
        sam.predict(&emb, &Prompt::default(), true),
        Err(SamError::Input(_))
    ));
    assert!(matches!(
        sam.predict(&emb, &Prompt::point(f64::NAN, 3.0), true),
        Err(SamError::Input(_))
    ));
    assert!(matches!(
        sam.encode_raw(&[1, 2, 3], 2, 2),
        Err(SamError::Input(_))
    ));
    assert!(matches!(sam.encode_raw(&[], 0, 0), Err(SamError::Input(_))));
    let opts = AmgOptions {
        points_per_side: 0,
        ..Default::default()
    };
    assert!(matches!(
        AutomaticMaskGenerator::new(&sam, opts).generate(&striped(8, 8)),
        Err(SamError::Input(_))
    ));
    // Points far outside the image are the caller's choice, not an error.
    assert!(sam.predict(&emb, &Prompt::point(-500.0, 1e6), true).is_ok());
}

#[test]
fn crop_layers_and_small_region_removal_run() {
    let Some(sam) = common::sam_or_skip() else {
        return;
    };
    let img = striped(96, 64);
    let opts = AmgOptions {
        points_per_side: 4,
        crop_n_layers: 1,
        min_mask_region_area: 20,
        ..Default::default()
    };
    let masks = AutomaticMaskGenerator::new(&sam, opts)
        .generate(&img)
        .unwrap();
    for m in &masks {
        assert_eq!(m.mask.frame(), img.size());
        assert_eq!(m.area, m.mask.pixel_count());
    }
    eprintln!("crop layers: {} masks", masks.len());
}
