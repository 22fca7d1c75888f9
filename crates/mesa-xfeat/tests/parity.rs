//! Parity with the Python package on committed test vectors (no Python needed).
//!
//! The vectors were written by (repository root):
//! `.venv/bin/python tools/xfeat_reference.py --out crates/mesa-xfeat/tests/vectors/synthetic_160x128.safetensors --top-k 512 --desc-limit 128 --slim --min-cossim -1 --image synthetic:160x128 --image synthetic:160x128+7+5`

mod common;

use std::collections::HashSet;
use std::path::PathBuf;

use mesa_xfeat::{match_mnn_indices, synthetic, Features};
use tch::Tensor;

const TOP_K: usize = 512;

fn vectors() -> std::collections::HashMap<String, Tensor> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/vectors/synthetic_160x128.safetensors");
    common::read_tensors(&p)
}

fn check_image(v: &std::collections::HashMap<String, Tensor>, n: usize, img: &mesa_core::RgbImage) {
    let want = v[&format!("i{n}.image_fnv")].int64_value(&[0]) as u64;
    assert_eq!(
        synthetic::fnv1a(img.as_raw()),
        want,
        "synthetic image {n} differs from the one the reference script drew"
    );
}

fn compare(v: &std::collections::HashMap<String, Tensor>, n: usize, f: &Features) {
    let desc = common::rows(&f.descriptors);
    common::assert_same_features(
        &format!("image {n}"),
        &f.keypoints,
        &f.scores,
        &desc,
        &v[&format!("i{n}.keypoints")],
        &v[&format!("i{n}.scores")],
        &v[&format!("i{n}.descriptors")],
        f.len() == TOP_K,
        1e-4,
    );
}

#[test]
fn synthetic_vectors_match_the_python_package() {
    let Some(xfeat) = common::xfeat_or_skip() else {
        return;
    };
    let v = vectors();
    let img0 = synthetic::draw(160, 128, 0, 0);
    let img1 = synthetic::draw(160, 128, 7, 5);
    check_image(&v, 0, &img0);
    check_image(&v, 1, &img1);

    // Dense maps of image 0.
    let x = xfeat.images_tensor(&[&img0]).unwrap();
    let pre = xfeat.preprocess(&x).unwrap();
    let out = xfeat.forward(&pre.tensor).unwrap();
    let dense = xfeat.dense_features(&[&img0]).unwrap();
    common::assert_close("dense", &dense.get(0), &v["i0.dense"], 1e-4);
    common::assert_close(
        "heatmap",
        &out.heatmap().unwrap().get(0),
        &v["i0.heatmap"],
        1e-4,
    );
    common::assert_close(
        "reliability",
        &out.reliability.get(0),
        &v["i0.reliability"],
        1e-4,
    );

    // Sparse features of both images.
    let f0 = xfeat.detect_and_compute(&img0, TOP_K).unwrap();
    let f1 = xfeat.detect_and_compute(&img1, TOP_K).unwrap();
    compare(&v, 0, &f0);
    compare(&v, 1, &f1);

    // Mutual nearest neighbours, compared as keypoint-coordinate pairs (index-order free).
    let ours: HashSet<_> = match_mnn_indices(&f0.descriptors, &f1.descriptors, -1.0)
        .unwrap()
        .into_iter()
        .map(|(i, j, _)| (key(f0.keypoints[i]), key(f1.keypoints[j])))
        .collect();
    let k0 = common::rows(&v["i0.keypoints"]);
    let k1 = common::rows(&v["i1.keypoints"]);
    let idx0 = Vec::<i64>::try_from(&v["match.idx0"]).unwrap();
    let idx1 = Vec::<i64>::try_from(&v["match.idx1"]).unwrap();
    let theirs: HashSet<_> = idx0
        .iter()
        .zip(&idx1)
        .map(|(&i, &j)| {
            let (a, b) = (&k0[i as usize], &k1[j as usize]);
            (key([a[0], a[1]]), key([b[0], b[1]]))
        })
        .collect();
    assert_eq!(ours.len(), theirs.len(), "number of mutual matches");
    assert_eq!(ours, theirs, "mutual matches");
    eprintln!("{} mutual matches identical", ours.len());
}

fn key(p: [f32; 2]) -> (i64, i64) {
    ((p[0] * 16.0).round() as i64, (p[1] * 16.0).round() as i64)
}

#[test]
fn batched_forward_equals_single_images() {
    let Some(xfeat) = common::xfeat_or_skip() else {
        return;
    };
    let a = synthetic::draw(96, 64, 0, 0);
    let b = synthetic::draw(96, 64, 3, 2);
    let batch = xfeat.dense_features(&[&a, &b]).unwrap();
    assert_eq!(batch.size(), [2, 64, 8, 12]);
    let single = xfeat.dense_features(&[&b]).unwrap();
    common::assert_close("batched dense", &batch.get(1), &single.get(0), 1e-5);
    let x = xfeat.images_tensor(&[&a, &b]).unwrap();
    let feats = xfeat.detect_and_compute_batch(&x, 100).unwrap();
    let fb = xfeat.detect_and_compute(&b, 100).unwrap();
    assert_eq!(feats.len(), 2);
    assert_eq!(feats[1].keypoints.len(), fb.keypoints.len());
    let kb: HashSet<_> = fb.keypoints.iter().map(|&p| key(p)).collect();
    let k1: HashSet<_> = feats[1].keypoints.iter().map(|&p| key(p)).collect();
    let common_n = kb.intersection(&k1).count();
    // Equal up to ties at the top-k cut.
    assert!(
        common_n + 2 >= kb.len(),
        "{common_n} of {} keypoints shared",
        kb.len()
    );
}
