//! Parity with the reference Python code on committed test vectors (no Python needed).
//!
//! The vectors were written by (repository root):
//! `.venv/bin/python tools/sam_reference.py --image synthetic:96x64 --out crates/mesa-sam/tests/vectors/synthetic_96x64.safetensors --embed-channels 8 --no-low-res --points-per-side 8`

mod common;

use std::path::PathBuf;

use mesa_sam::{AmgOptions, AutomaticMaskGenerator};
use tch::Kind;

fn vectors() -> std::collections::HashMap<String, tch::Tensor> {
    let p =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/vectors/synthetic_96x64.safetensors");
    common::read_tensors(&p)
}

#[test]
fn embedding_and_prompts_match_the_reference() {
    let Some(sam) = common::sam_or_skip() else {
        return;
    };
    let v = vectors();
    let img = common::image_of(&v);
    let emb = sam.encode(&img).unwrap();
    let want = &v["embedding.slice"];
    let n = want.size()[1];
    let got = emb.embedding.narrow(1, 0, n);
    let err = common::max_abs(&got, want);
    let scale = want.abs().max().double_value(&[]);
    eprintln!("embedding channels [0, {n}): max abs diff {err:.3e} (max |ref| {scale:.3})");
    assert!(err <= 1e-4, "embedding differs by {err}");
    let e = emb.embedding.get(0);
    let mean = e.mean_dim([1i64, 2].as_slice(), false, Kind::Float);
    let dm = common::max_abs(&mean, &v["embedding.mean"]);
    eprintln!("embedding per-channel mean: max abs diff {dm:.3e}");
    assert!(dm <= 1e-5);
    let worst = common::compare_prompts(&sam, &emb, &v, 0.99, 1e-3);
    eprintln!("worst mask IoU over prompts: {worst:.4}");
}

#[test]
fn automatic_masks_match_the_reference() {
    let Some(sam) = common::sam_or_skip() else {
        return;
    };
    let v = vectors();
    let img = common::image_of(&v);
    let opts = AmgOptions {
        points_per_side: 8,
        ..AmgOptions::exact()
    };
    let got = AutomaticMaskGenerator::new(&sam, opts)
        .generate(&img)
        .unwrap();
    common::compare_amg(&got, &v, 0.95);
    // Record fields as the reference's, in its order (best predicted IoU first).
    let wi = Vec::<f32>::try_from(&v["amg.predicted_iou"]).unwrap();
    let ws = Vec::<f32>::try_from(&v["amg.stability_score"]).unwrap();
    let wb = Vec::<f32>::try_from(v["amg.bbox"].reshape([-1])).unwrap();
    if got.len() == wi.len() {
        for (k, m) in got.iter().enumerate() {
            assert!(
                (m.predicted_iou - wi[k]).abs() < 1e-3,
                "mask {k} predicted IoU"
            );
            assert!(
                (m.stability_score - ws[k]).abs() < 1e-2,
                "mask {k} stability"
            );
            let b = &wb[4 * k..4 * k + 4];
            for i in 0..4 {
                assert!(
                    (m.bbox[i] as f32 - b[i]).abs() <= 1.0,
                    "mask {k} bbox {:?} vs {b:?}",
                    m.bbox
                );
            }
        }
    }
    let masks = mesa_sam::to_masks(&got, img.size());
    assert_eq!(masks.len(), got.len());
    assert!(masks.entries.iter().all(|e| e.mask.frame() == img.size()));
}
