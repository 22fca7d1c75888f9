//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use mesa_core::RgbImage;
use mesa_sam::{resolve_weights_path, MobileSam, PointLabel, Prompt};
use tch::{Device, Kind, Tensor};

/// The default MobileSAM weights file, or None after a loud skip when it has not been made yet
/// (`cargo xtask setup`; a failure under `MESA_REQUIRE_ASSETS=1`).
pub fn sam_weights_or_skip() -> Option<PathBuf> {
    mesa_testkit::require_weights(resolve_weights_path(None), "MobileSAM weights")
}

/// Loads MobileSAM from the default weights, or None after a loud skip when the weights have
/// not been made yet ([`sam_weights_or_skip`]).
pub fn sam_or_skip() -> Option<MobileSam> {
    mesa_sam::set_cpu_threads(2);
    sam_weights_or_skip()?;
    Some(MobileSam::load(None, Device::Cpu).expect("weights load"))
}

/// Every tensor of a safetensors file by name.
pub fn read_tensors(path: &Path) -> HashMap<String, Tensor> {
    Tensor::read_safetensors(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .into_iter()
        .collect()
}

/// The `image` tensor `(H, W, 3)` u8 of a reference file.
pub fn image_of(v: &HashMap<String, Tensor>) -> RgbImage {
    let t = &v["image"];
    let s = t.size();
    let bytes = Vec::<u8>::try_from(t.reshape([-1])).unwrap();
    RgbImage::from_raw(s[1] as u32, s[0] as u32, bytes).unwrap()
}

/// Prompt `i` of a reference file.
pub fn prompt_of(v: &HashMap<String, Tensor>, i: usize) -> Option<Prompt> {
    let pts = v.get(&format!("p{i}.points"));
    let bx = v.get(&format!("p{i}.box"));
    if pts.is_none() && bx.is_none() {
        return None;
    }
    let mut p = Prompt::default();
    if let Some(pts) = pts {
        let c = Vec::<f64>::try_from(pts.reshape([-1])).unwrap();
        let l = Vec::<i64>::try_from(&v[&format!("p{i}.labels")]).unwrap();
        for (k, lab) in l.iter().enumerate() {
            let label = if *lab == 1 {
                PointLabel::Foreground
            } else {
                PointLabel::Background
            };
            p.points.push(([c[2 * k], c[2 * k + 1]], label));
        }
    }
    if let Some(b) = bx {
        let b = Vec::<f64>::try_from(b).unwrap();
        p.bbox = Some([b[0], b[1], b[2], b[3]]);
    }
    Some(p)
}

/// IoU of two boolean tensors of one shape.
pub fn mask_iou(a: &Tensor, b: &Tensor) -> f64 {
    let inter = a.logical_and(b).sum(Kind::Int64).int64_value(&[]) as f64;
    let union = a.logical_or(b).sum(Kind::Int64).int64_value(&[]) as f64;
    if union == 0.0 {
        1.0
    } else {
        inter / union
    }
}

/// Max abs difference of two tensors of one shape.
pub fn max_abs(a: &Tensor, b: &Tensor) -> f64 {
    assert_eq!(a.size(), b.size(), "shapes");
    (a - b).abs().max().double_value(&[])
}

/// Compares our predictions with the reference's for every prompt of `v`: predicted IoUs
/// within `iou_tol`, masks (logits > 0) at IoU ≥ `min_iou`. Returns the smallest mask IoU.
pub fn compare_prompts(
    sam: &MobileSam,
    emb: &mesa_sam::ImageEmbedding,
    v: &HashMap<String, Tensor>,
    min_iou: f64,
    iou_tol: f64,
) -> f64 {
    let mut worst = 1.0f64;
    for i in 0.. {
        let Some(p) = prompt_of(v, i) else { break };
        for (mode, multi) in [("multi", true), ("single", false)] {
            let pred = sam.predict(emb, &p, multi).unwrap();
            let want = &v[&format!("p{i}.{mode}.logits")];
            let got = pred.logits.get(0);
            let wi = &v[&format!("p{i}.{mode}.iou")];
            let gi = pred.iou.get(0);
            let di = max_abs(&gi, wi);
            let dl = max_abs(&got, want);
            let m = want.size()[0];
            let mut ious = Vec::new();
            for k in 0..m {
                let iou = mask_iou(&got.get(k).gt(0.0), &want.get(k).gt(0.0));
                ious.push(iou);
                worst = worst.min(iou);
            }
            eprintln!(
                "prompt {i} {mode}: mask IoU {ious:.4?}, predicted-IoU diff {di:.2e}, logits max diff {dl:.3e}"
            );
            assert!(
                di <= iou_tol,
                "prompt {i} {mode}: predicted IoU differs by {di}"
            );
            for (k, iou) in ious.iter().enumerate() {
                assert!(
                    *iou >= min_iou,
                    "prompt {i} {mode} mask {k}: IoU {iou} < {min_iou}"
                );
            }
        }
    }
    worst
}

/// The reference's AMG masks `(K, H, W)` as boolean tensors.
pub fn reference_amg(v: &HashMap<String, Tensor>) -> Vec<Tensor> {
    let m = &v["amg.masks"];
    (0..m.size()[0]).map(|k| m.get(k).gt(0)).collect()
}

/// Our AMG masks as boolean tensors `(H, W)`.
pub fn our_amg(masks: &[mesa_sam::SamMask]) -> Vec<Tensor> {
    masks
        .iter()
        .map(|m| {
            let f = m.mask.frame();
            let bits: Vec<u8> = m.mask.to_full().into_iter().map(u8::from).collect();
            Tensor::from_slice(&bits)
                .view([f.height as i64, f.width as i64])
                .gt(0)
        })
        .collect()
}

/// One-to-one matching of two mask sets (greedy on IoU, best pairs first). Returns the IoU of
/// the match of each mask of `want` (0 when unmatched).
pub fn match_masks(got: &[Tensor], want: &[Tensor]) -> Vec<f64> {
    let mut pairs = Vec::new();
    for (i, w) in want.iter().enumerate() {
        for (j, g) in got.iter().enumerate() {
            let iou = mask_iou(g, w);
            if iou > 0.0 {
                pairs.push((iou, i, j));
            }
        }
    }
    pairs.sort_by(|a, b| b.0.partial_cmp(&a.0).unwrap());
    let mut best = vec![0.0; want.len()];
    let (mut used_w, mut used_g) = (vec![false; want.len()], vec![false; got.len()]);
    for (iou, i, j) in pairs {
        if !used_w[i] && !used_g[j] {
            used_w[i] = true;
            used_g[j] = true;
            best[i] = iou;
        }
    }
    best
}

/// Compares our AMG result with the reference's: every reference mask matched one-to-one at
/// IoU ≥ 0.95 for at least `min_share` of them, and as many masks within `count_tol`.
pub fn compare_amg(got: &[mesa_sam::SamMask], v: &HashMap<String, Tensor>, min_share: f64) {
    let want = reference_amg(v);
    let ious = match_masks(&our_amg(got), &want);
    let matched = ious.iter().filter(|&&i| i >= 0.95).count();
    let share = if want.is_empty() {
        1.0
    } else {
        matched as f64 / want.len() as f64
    };
    eprintln!(
        "AMG: ours {} masks, reference {}; matched at IoU >= 0.95: {matched} ({:.1}%); IoUs {:.4?}",
        got.len(),
        want.len(),
        100.0 * share,
        ious
    );
    assert!(
        share >= min_share,
        "only {matched} of {} reference masks matched",
        want.len()
    );
    let extra = got.len().saturating_sub(matched);
    assert!(
        extra as f64 <= (1.0 - min_share) * want.len().max(1) as f64 + 1.0,
        "{extra} of our masks have no reference match"
    );
}
