//! Mean matching accuracy (MMA) of point matches against ground-truth geometry.

use mesa_core::Correspondence;
use serde::{Deserialize, Serialize};

use crate::gt::GtGeometry;

/// MMA at 1, 3 and 5 px, and the counts behind it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Mma {
    /// Thresholds in pixels (image-1 frame).
    pub thresholds_px: Vec<f64>,
    /// Fraction of valid matches within each threshold (0 when no match is valid).
    pub accuracy: Vec<f64>,
    /// Matches whose image-0 point has a valid GT warp.
    pub valid: usize,
    /// All matches.
    pub total: usize,
}

/// Default MMA thresholds: 1, 3, 5 px.
pub const MMA_THRESHOLDS_PX: [f64; 3] = [1.0, 3.0, 5.0];

/// MMA: a match is correct when the GT warp of its image-0 point lies within the threshold
/// (Euclidean distance, image-1 pixels) of its image-1 point. Matches whose image-0 point has no
/// valid warp (outside image 1, no depth, depth-inconsistent = occluded) are left out of the
/// ratio (`valid` counts the rest).
pub fn mma(matches: &[Correspondence], gt: &dyn GtGeometry, thresholds_px: &[f64]) -> Mma {
    let mut correct = vec![0usize; thresholds_px.len()];
    let mut valid = 0;
    for c in matches {
        let Some((x, y)) = gt.warp_0to1(c.x0 as f64, c.y0 as f64) else {
            continue;
        };
        valid += 1;
        let d = ((x - c.x1 as f64).powi(2) + (y - c.y1 as f64).powi(2)).sqrt();
        for (k, &t) in thresholds_px.iter().enumerate() {
            if d <= t {
                correct[k] += 1;
            }
        }
    }
    Mma {
        thresholds_px: thresholds_px.to_vec(),
        accuracy: correct
            .iter()
            .map(|&c| {
                if valid == 0 {
                    0.0
                } else {
                    c as f64 / valid as f64
                }
            })
            .collect(),
        valid,
        total: matches.len(),
    }
}
