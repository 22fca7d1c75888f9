//! Area-matching metrics (docs/evaluation.md): AOR, `aor_ref`, AMP (both variants), AreaNum, ACR.
//!
//! Boxes are in the image frame of their own image (`box0` in image 0, `box1` in image 1).

use mesa_core::{BoxF, Size};
use serde::{Deserialize, Serialize};

use crate::gt::GtGeometry;

/// Spacing of the sample grid inside a box, pixels.
pub const SAMPLE_STEP_PX: f64 = 2.0;
/// Fewer surviving warped samples than this → the warp (and the AOR) fails.
pub const MIN_SURVIVORS: usize = 10;
/// AMP thresholds τ.
pub const AMP_THRESHOLDS: [f64; 3] = [0.6, 0.7, 0.8];

/// Which way a box is warped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Image 0 → image 1.
    ZeroToOne,
    /// Image 1 → image 0.
    OneToZero,
}

fn sample_coords(lo: f64, hi: f64) -> Vec<f64> {
    let mut v = Vec::new();
    let mut x = lo;
    while x < hi {
        v.push(x);
        x += SAMPLE_STEP_PX;
    }
    if v.last().is_none_or(|&last| hi > last) {
        v.push(hi);
    }
    v
}

/// Warps a box: samples the box on a 2-px grid (both edges included), warps every sample with
/// the GT, keeps the valid ones and returns their bounding box in the other image's frame.
/// `None` when fewer than [`MIN_SURVIVORS`] samples survive or the box is invalid.
pub fn warp_box(gt: &dyn GtGeometry, box_in_source: &BoxF, direction: Direction) -> Option<BoxF> {
    if !box_in_source.is_valid() {
        return None;
    }
    let xs = sample_coords(box_in_source.x0 as f64, box_in_source.x1 as f64);
    let ys = sample_coords(box_in_source.y0 as f64, box_in_source.y1 as f64);
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    let mut survivors = 0;
    for &y in &ys {
        for &x in &xs {
            let w = match direction {
                Direction::ZeroToOne => gt.warp_0to1(x, y),
                Direction::OneToZero => gt.warp_1to0(x, y),
            };
            if let Some((u, v)) = w {
                survivors += 1;
                x0 = x0.min(u);
                y0 = y0.min(v);
                x1 = x1.max(u);
                y1 = y1.max(v);
            }
        }
    }
    (survivors >= MIN_SURVIVORS).then(|| BoxF::new(x0 as f32, y0 as f32, x1 as f32, y1 as f32))
}

/// AOR of one area match, with both directional ratios and the authors' variant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AorResult {
    /// r₀₁ = |warp(box0) ∩ box1| / |warp(box0)|.
    pub r01: f64,
    /// r₁₀ = |warp(box1) ∩ box0| / |warp(box1)|.
    pub r10: f64,
    /// AOR = (r₀₁ + r₁₀) / 2 ∈ [0, 1] (the paper's definition); 0 when a warp failed.
    pub aor: f64,
    /// Authors' r₀₁: |warp(box0) ∩ box1| / |box0| (can exceed 1 when the view zooms in).
    pub r01_ref: f64,
    /// Authors' r₁₀: |warp(box1) ∩ box0| / |box1|.
    pub r10_ref: f64,
    /// Authors' AOR: (r01_ref + r10_ref) / 2; 0 when a warp failed.
    pub aor_ref: f64,
    /// Whether a warp failed (fewer than [`MIN_SURVIVORS`] valid samples, or a degenerate box).
    pub failed: bool,
}

impl AorResult {
    const FAILED: AorResult = AorResult {
        r01: 0.0,
        r10: 0.0,
        aor: 0.0,
        r01_ref: 0.0,
        r10_ref: 0.0,
        aor_ref: 0.0,
        failed: true,
    };
}

/// AOR of an area match `box0_in_image0 ↔ box1_in_image1` under the GT.
pub fn aor(gt: &dyn GtGeometry, box0_in_image0: &BoxF, box1_in_image1: &BoxF) -> AorResult {
    let Some(warped0_in_image1) = warp_box(gt, box0_in_image0, Direction::ZeroToOne) else {
        return AorResult::FAILED;
    };
    let Some(warped1_in_image0) = warp_box(gt, box1_in_image1, Direction::OneToZero) else {
        return AorResult::FAILED;
    };
    let (wa0, wa1) = (
        warped0_in_image1.area() as f64,
        warped1_in_image0.area() as f64,
    );
    let (a0, a1) = (box0_in_image0.area() as f64, box1_in_image1.area() as f64);
    if wa0 <= 0.0 || wa1 <= 0.0 || a0 <= 0.0 || a1 <= 0.0 {
        return AorResult::FAILED;
    }
    let i01 = warped0_in_image1.overlap(box1_in_image1) as f64;
    let i10 = warped1_in_image0.overlap(box0_in_image0) as f64;
    let (r01, r10) = (i01 / wa0, i10 / wa1);
    let (r01_ref, r10_ref) = (i01 / a0, i10 / a1);
    AorResult {
        r01,
        r10,
        aor: (r01 + r10) / 2.0,
        r01_ref,
        r10_ref,
        aor_ref: (r01_ref + r10_ref) / 2.0,
        failed: false,
    }
}

/// Exact area of the union of boxes clipped to `[0, w) × [0, h)` (coordinate compression).
pub fn union_area(boxes: &[BoxF], frame: Size) -> f64 {
    let clipped: Vec<BoxF> = boxes
        .iter()
        .filter(|b| b.is_valid())
        .map(|b| b.clamp_to(frame))
        .filter(|b| b.area() > 0.0)
        .collect();
    let mut xs: Vec<f32> = clipped.iter().flat_map(|b| [b.x0, b.x1]).collect();
    xs.sort_by(f32::total_cmp);
    xs.dedup();
    let mut total = 0.0f64;
    let mut spans: Vec<(f32, f32)> = Vec::new();
    for w in xs.windows(2) {
        let (xa, xb) = (w[0], w[1]);
        spans.clear();
        spans.extend(
            clipped
                .iter()
                .filter(|b| b.x0 <= xa && b.x1 >= xb)
                .map(|b| (b.y0, b.y1)),
        );
        spans.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut covered = 0.0f64;
        let mut cur: Option<(f32, f32)> = None;
        for &(a, b) in &spans {
            cur = match cur {
                Some((c0, c1)) if a <= c1 => Some((c0, c1.max(b))),
                Some((c0, c1)) => {
                    covered += (c1 - c0) as f64;
                    Some((a, b))
                }
                None => Some((a, b)),
            };
        }
        if let Some((c0, c1)) = cur {
            covered += (c1 - c0) as f64;
        }
        total += covered * (xb - xa) as f64;
    }
    total
}

/// ACR (area cover ratio) of a pair: the fraction of each image covered by the union of its
/// matched boxes, averaged over both images.
pub fn acr(matches: &[(BoxF, BoxF)], size0: Size, size1: Size) -> f64 {
    let b0: Vec<BoxF> = matches.iter().map(|m| m.0).collect();
    let b1: Vec<BoxF> = matches.iter().map(|m| m.1).collect();
    let c0 = union_area(&b0, size0) / size0.area().max(1) as f64;
    let c1 = union_area(&b1, size1) / size1.area().max(1) as f64;
    (c0 + c1) / 2.0
}

/// All area metrics of one image pair.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AreaPairMetrics {
    /// AOR of every area match, in input order.
    pub aors: Vec<AorResult>,
    /// Number of area matches of the pair.
    pub num_matches: usize,
    /// AreaNum = area matches per pair / 2 (the paper's definition).
    pub area_num: f64,
    /// Mean AOR over the pair's matches (0 when there are none).
    pub mean_aor: f64,
    /// Mean `aor_ref` over the pair's matches (the number the authors' code stores per pair).
    pub mean_aor_ref: f64,
    /// ACR of the pair.
    pub acr: f64,
}

/// Evaluates the area matches of one pair (`(box0 in image 0, box1 in image 1)` each).
pub fn evaluate_area_pair(gt: &dyn GtGeometry, matches: &[(BoxF, BoxF)]) -> AreaPairMetrics {
    let _span = tracing::info_span!("evaluate_area_pair", n = matches.len()).entered();
    let aors: Vec<AorResult> = matches.iter().map(|(b0, b1)| aor(gt, b0, b1)).collect();
    let n = aors.len();
    let mean = |f: fn(&AorResult) -> f64| {
        if n == 0 {
            0.0
        } else {
            aors.iter().map(f).sum::<f64>() / n as f64
        }
    };
    AreaPairMetrics {
        mean_aor: mean(|a| a.aor),
        mean_aor_ref: mean(|a| a.aor_ref),
        num_matches: n,
        area_num: n as f64 / 2.0,
        acr: acr(matches, gt.size0(), gt.size1()),
        aors,
    }
}

/// How many of the given areas could be matched at all: the size of a one-to-one set of
/// `(box0[i], box1[j])` pairs with AOR ≥ `min_aor`, chosen greedily by AOR (highest first).
/// A yardstick for a matcher that picks among these areas (its matches per pair at AMP = 1
/// cannot exceed the maximum, which the greedy choice reaches on most inputs).
pub fn matchable_areas(
    gt: &dyn GtGeometry,
    boxes0: &[BoxF],
    boxes1: &[BoxF],
    min_aor: f64,
) -> usize {
    let mut candidates = Vec::new();
    for (i, b0) in boxes0.iter().enumerate() {
        for (j, b1) in boxes1.iter().enumerate() {
            let r = aor(gt, b0, b1);
            if !r.failed && r.aor >= min_aor {
                candidates.push((r.aor, i, j));
            }
        }
    }
    candidates.sort_by(|a, b| b.0.total_cmp(&a.0));
    let (mut used0, mut used1) = (vec![false; boxes0.len()], vec![false; boxes1.len()]);
    let mut n = 0;
    for (_, i, j) in candidates {
        if !used0[i] && !used1[j] {
            used0[i] = true;
            used1[j] = true;
            n += 1;
        }
    }
    n
}

/// Area metrics over a set of pairs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AreaSummary {
    /// Pairs evaluated.
    pub pairs: usize,
    /// Pairs with at least one area match (the per-pair variants average over these).
    pub pairs_with_matches: usize,
    /// Area matches over all pairs.
    pub matches: usize,
    /// Mean AOR over all matches (pooled).
    pub mean_aor_per_match: f64,
    /// Mean over pairs of the per-pair mean AOR (the reference's aggregation).
    pub mean_aor_per_pair: f64,
    /// Mean over pairs of the per-pair mean `aor_ref` (the authors' numbers).
    pub mean_aor_ref_per_pair: f64,
    /// The AMP thresholds τ.
    pub amp_thresholds: Vec<f64>,
    /// **AMP per match** (the paper's precision): fraction of all area matches with AOR > τ.
    pub amp_per_match: Vec<f64>,
    /// **AMP per pair** (the reference's variant): fraction of pairs whose mean AOR > τ.
    pub amp_per_pair: Vec<f64>,
    /// The reference's exact number: fraction of pairs whose mean `aor_ref` > τ.
    pub amp_per_pair_ref: Vec<f64>,
    /// Mean AreaNum (area matches per pair / 2).
    pub area_num: f64,
    /// Mean number of area matches per pair.
    pub matches_per_pair: f64,
    /// Mean ACR over pairs.
    pub acr: f64,
}

/// Aggregates per-pair area metrics. Pairs without matches count for AreaNum, matches per pair
/// and ACR, but not for the per-pair AOR/AMP (their mean AOR is undefined).
pub fn summarise_areas(pairs: &[AreaPairMetrics], amp_thresholds: &[f64]) -> AreaSummary {
    let all: Vec<&AorResult> = pairs.iter().flat_map(|p| p.aors.iter()).collect();
    let with: Vec<&AreaPairMetrics> = pairs.iter().filter(|p| p.num_matches > 0).collect();
    let frac = |num: usize, den: usize| {
        if den == 0 {
            0.0
        } else {
            num as f64 / den as f64
        }
    };
    let mean = |s: f64, den: usize| if den == 0 { 0.0 } else { s / den as f64 };
    AreaSummary {
        pairs: pairs.len(),
        pairs_with_matches: with.len(),
        matches: all.len(),
        mean_aor_per_match: mean(all.iter().map(|a| a.aor).sum(), all.len()),
        mean_aor_per_pair: mean(with.iter().map(|p| p.mean_aor).sum(), with.len()),
        mean_aor_ref_per_pair: mean(with.iter().map(|p| p.mean_aor_ref).sum(), with.len()),
        amp_thresholds: amp_thresholds.to_vec(),
        amp_per_match: amp_thresholds
            .iter()
            .map(|&t| frac(all.iter().filter(|a| a.aor > t).count(), all.len()))
            .collect(),
        amp_per_pair: amp_thresholds
            .iter()
            .map(|&t| frac(with.iter().filter(|p| p.mean_aor > t).count(), with.len()))
            .collect(),
        amp_per_pair_ref: amp_thresholds
            .iter()
            .map(|&t| {
                frac(
                    with.iter().filter(|p| p.mean_aor_ref > t).count(),
                    with.len(),
                )
            })
            .collect(),
        area_num: mean(pairs.iter().map(|p| p.area_num).sum(), pairs.len()),
        matches_per_pair: mean(
            pairs.iter().map(|p| p.num_matches as f64).sum(),
            pairs.len(),
        ),
        acr: mean(pairs.iter().map(|p| p.acr).sum(), pairs.len()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gt::Homography;
    use mesa_geometry::Mat3;
    use proptest::prelude::*;

    fn hom(h: Mat3) -> Homography {
        Homography::new(h, Size::new(400, 300), Size::new(400, 300)).unwrap()
    }

    /// The homography `x' = s·x + tx`, `y' = s·y` (400×300 images).
    fn scale_shift(s: f64, tx: f64) -> Homography {
        hom(Mat3([[s, 0.0, tx], [0.0, s, 0.0], [0.0, 0.0, 1.0]]))
    }

    /// [`aor`] of the boxes `[x0, y0, x1, y1]` under `g`.
    fn aor_of(g: &Homography, b0: [f32; 4], b1: [f32; 4]) -> AorResult {
        let b = |[x0, y0, x1, y1]: [f32; 4]| BoxF::new(x0, y0, x1, y1);
        aor(g, &b(b0), &b(b1))
    }

    #[test]
    fn identity_gives_one() {
        let g = hom(Mat3::IDENTITY);
        let b = BoxF::new(10.0, 20.0, 50.0, 60.0);
        let r = aor(&g, &b, &b);
        assert!(
            (r.aor - 1.0).abs() < 1e-6 && (r.aor_ref - 1.0).abs() < 1e-6,
            "{r:?}"
        );
        // A disjoint box: 0.
        let r = aor(&g, &b, &BoxF::new(200.0, 200.0, 240.0, 240.0));
        assert_eq!(r.aor, 0.0);
        assert!(!r.failed);
    }

    #[test]
    fn matchable_areas_is_one_to_one_and_thresholded() {
        let g = hom(Mat3::IDENTITY);
        let a = BoxF::new(10.0, 10.0, 50.0, 50.0);
        let b = BoxF::new(100.0, 100.0, 180.0, 160.0);
        let far = BoxF::new(300.0, 200.0, 340.0, 240.0);
        // Two exact counterparts, one area without any: 2.
        assert_eq!(matchable_areas(&g, &[a, b, far], &[b, a], 0.6), 2);
        // One area in image 1 cannot serve two areas of image 0.
        assert_eq!(matchable_areas(&g, &[a, a], &[a], 0.6), 1);
        // A half-overlapping counterpart (AOR 0.5) counts at 0.4, not at 0.6.
        let half = BoxF::new(30.0, 10.0, 70.0, 50.0);
        assert_eq!(matchable_areas(&g, &[a], &[half], 0.6), 0);
        assert_eq!(matchable_areas(&g, &[a], &[half], 0.4), 1);
        // Overlapping boxes: each still matches itself best.
        let boxes: Vec<BoxF> = (0..5)
            .map(|k| {
                let x = (k * 37 % 200) as f32;
                BoxF::new(x, x / 2.0, x + 60.0, x / 2.0 + 50.0)
            })
            .collect();
        let n = matchable_areas(&g, &boxes, &boxes, 0.6);
        assert_eq!(n, 5, "every box matches itself");
    }

    /// Hand-computed cases under `x' = s·x + tx`: `(s, tx, box0, box1, [r01, r10, aor,
    /// aor_ref])`.
    #[test]
    fn hand_computed_cases() {
        let cases = [
            // Shift by +10 px in x. box0 [0,40)x[0,40) → warped [10,50)x[0,40); box1 =
            // [20,60)x[0,40): |warped0 ∩ box1| = 30·40 → r01 = 0.75; warp(box1) =
            // [10,50)x[0,40), ∩ box0 = [10,40) → 30·40/1600 = 0.75.
            (
                1.0,
                10.0,
                [0.0, 0.0, 40.0, 40.0],
                [20.0, 0.0, 60.0, 40.0],
                [0.75; 4],
            ),
            // Zoom by 2: box0 [10,30)² → warped [20,60)² = box1: r01 = 1 (ours), r01_ref =
            // 1600/400 = 4; warp(box1) = [10,30)² = box0 → r10 = 1, r10_ref = 400/1600 = 0.25.
            // AOR = 1, aor_ref exceeds one: 2.125.
            (
                2.0,
                0.0,
                [10.0, 10.0, 30.0, 30.0],
                [20.0, 20.0, 60.0, 60.0],
                [1.0, 1.0, 1.0, 2.125],
            ),
        ];
        for (s, tx, b0, b1, want) in cases {
            let r = aor_of(&scale_shift(s, tx), b0, b1);
            let got = [r.r01, r.r10, r.aor, r.aor_ref];
            assert!(
                got.iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-6),
                "s {s}, tx {tx}: {r:?}"
            );
        }
    }

    #[test]
    fn box_leaving_the_image_fails_or_shrinks() {
        // box0 near the right edge shifted out of image 1 by +390 px: all samples invalid → failed.
        let r = aor_of(
            &scale_shift(1.0, 390.0),
            [100.0, 0.0, 140.0, 40.0],
            [0.0, 0.0, 40.0, 40.0],
        );
        assert!(r.failed && r.aor == 0.0);
    }

    #[test]
    fn union_area_and_acr() {
        let f = Size::new(100, 100);
        let a = BoxF::new(0.0, 0.0, 50.0, 50.0);
        let b = BoxF::new(25.0, 25.0, 75.0, 75.0);
        assert!((union_area(&[a, b], f) - (2500.0 + 2500.0 - 625.0)).abs() < 1e-6);
        // clipped to the frame
        assert!((union_area(&[BoxF::new(-50.0, 0.0, 50.0, 10.0)], f) - 500.0).abs() < 1e-6);
        let c = acr(&[(a, BoxF::new(0.0, 0.0, 100.0, 100.0))], f, f);
        assert!((c - (0.25 + 1.0) / 2.0).abs() < 1e-9);
    }

    #[test]
    fn summary_variants_differ_as_defined() {
        let mk = |aors: &[f64]| AreaPairMetrics {
            aors: aors
                .iter()
                .map(|&a| AorResult {
                    r01: a,
                    r10: a,
                    aor: a,
                    r01_ref: a,
                    r10_ref: a,
                    aor_ref: a,
                    failed: false,
                })
                .collect(),
            num_matches: aors.len(),
            area_num: aors.len() as f64 / 2.0,
            mean_aor: aors.iter().sum::<f64>() / aors.len().max(1) as f64,
            mean_aor_ref: aors.iter().sum::<f64>() / aors.len().max(1) as f64,
            acr: 0.5,
        };
        // pair A: 0.9, 0.9, 0.9, 0.1 (mean 0.7); pair B: 0.65 (mean 0.65); pair C: none.
        let s = summarise_areas(
            &[mk(&[0.9, 0.9, 0.9, 0.1]), mk(&[0.65]), mk(&[])],
            &AMP_THRESHOLDS,
        );
        assert_eq!(s.matches, 5);
        assert_eq!(s.pairs_with_matches, 2);
        // per match: > 0.6: 4/5; > 0.7: 3/5; > 0.8: 3/5
        assert_eq!(s.amp_per_match, vec![0.8, 0.6, 0.6]);
        // per pair: means 0.7, 0.65: > 0.6: 2/2; > 0.7: 0 (0.7 is not > 0.7 ... up to rounding); > 0.8: 0
        assert_eq!(s.amp_per_pair[0], 1.0);
        assert_eq!(s.amp_per_pair[2], 0.0);
        assert!((s.area_num - (2.0 + 0.5 + 0.0) / 3.0).abs() < 1e-12);
        assert!((s.matches_per_pair - 5.0 / 3.0).abs() < 1e-12);
    }

    proptest! {
        #[test]
        fn aor_is_in_unit_interval_and_symmetric(
            x0 in 0f32..300.0, y0 in 0f32..200.0, w0 in 10f32..90.0, h0 in 10f32..90.0,
            x1 in 0f32..300.0, y1 in 0f32..200.0, w1 in 10f32..90.0, h1 in 10f32..90.0,
            tx in -30f64..30.0, s in 0.8f64..1.25,
        ) {
            let g = scale_shift(s, tx);
            let b0 = [x0, y0, x0 + w0, y0 + h0];
            let b1 = [x1, y1, x1 + w1, y1 + h1];
            let r = aor_of(&g, b0, b1);
            prop_assert!((0.0..=1.0 + 1e-6).contains(&r.aor));
            // swapping the images (inverse homography) swaps r01 and r10
            let gi = hom(g.image0_from_image1);
            let q = aor_of(&gi, b1, b0);
            prop_assert!(r.failed == q.failed);
            if !r.failed {
                prop_assert!((r.r01 - q.r10).abs() < 1e-4 && (r.r10 - q.r01).abs() < 1e-4);
            }
        }
    }
}
