//! Done check of the plain-XFeat baseline on the Oxford boat pair (needs `$MESA_DATA_DIR`;
//! skipped loudly otherwise): ≥ 2000 mutual matches, ≥ 65 % within 3 px of the GT homography.

mod common;

use std::path::Path;

use mesa_core::RgbImage;
use mesa_xfeat::{match_mnn, DEFAULT_MIN_COSSIM, DEFAULT_TOP_K};

fn load_rgb(path: &Path) -> RgbImage {
    mesa_image::load_rgb(path).unwrap_or_else(|e| panic!("{e}"))
}

/// Reads a row-major 3×3 homography (whitespace-separated).
pub fn read_homography(path: &Path) -> [f64; 9] {
    let text = std::fs::read_to_string(path).unwrap();
    let v: Vec<f64> = text
        .split_whitespace()
        .map(|s| s.parse().unwrap())
        .collect();
    assert_eq!(v.len(), 9, "{}: expected 9 numbers", path.display());
    let mut h = [0.0; 9];
    h.copy_from_slice(&v);
    h
}

#[test]
fn boat_pair_matches_the_ground_truth() {
    let Some(dir) = mesa_testkit::require_data("oxford-boat") else {
        return;
    };
    let Some(xfeat) = common::xfeat_or_skip() else {
        return;
    };
    let img1 = load_rgb(&dir.join("img1.png"));
    let img2 = load_rgb(&dir.join("img2.png"));
    let h = read_homography(&dir.join("H1to2.txt"));
    let f1 = xfeat.detect_and_compute(&img1, DEFAULT_TOP_K).unwrap();
    let f2 = xfeat.detect_and_compute(&img2, DEFAULT_TOP_K).unwrap();
    let matches = match_mnn(&f1, &f2, DEFAULT_MIN_COSSIM).unwrap();
    let good = matches
        .iter()
        .filter(|m| {
            let (x, y) = (m.x0 as f64, m.y0 as f64);
            let w = h[6] * x + h[7] * y + h[8];
            let (u, v) = (
                (h[0] * x + h[1] * y + h[2]) / w,
                (h[3] * x + h[4] * y + h[5]) / w,
            );
            ((u - m.x1 as f64).powi(2) + (v - m.y1 as f64).powi(2)).sqrt() <= 3.0
        })
        .count();
    let ratio = good as f64 / matches.len().max(1) as f64;
    eprintln!(
        "boat: {} + {} keypoints, {} matches, {good} within 3 px ({:.1} %)",
        f1.len(),
        f2.len(),
        matches.len(),
        100.0 * ratio
    );
    assert!(matches.len() >= 2000, "only {} matches", matches.len());
    assert!(ratio >= 0.65, "only {:.1} % within 3 px", 100.0 * ratio);
}
