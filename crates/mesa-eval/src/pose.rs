//! Two-view relative pose by the LoFTR protocol, and the pose error.
//!
//! 1. Points are normalised by K (`Intrinsics::normalise`).
//! 2. RANSAC over 5-point minimal samples ([`crate::five_point`]), Sampson error against the
//!    threshold `threshold_px / mean(fx0, fy1, fx0, fy1)` (LoFTR's `f_mean`), confidence
//!    0.99999, adaptive iteration count as OpenCV's `RANSACUpdateNumIters`, at most
//!    `max_iterations` (OpenCV's default 1000). Seeded ChaCha8 sampling.
//! 3. `recoverPose` on every returned E candidate: decompose into 4 (R, t), DLT-triangulate the
//!    RANSAC inliers, count points in front of both cameras and closer than the distance
//!    threshold; keep the best decomposition, and the best candidate by that count.
//!
//! The error of an estimate against the ground truth is `max(angle(R_estᵀ R_gt), angle(t))`,
//! where the translation angle is folded to ≤ 90° (`min(θ, 180° − θ)`) since E fixes t only up
//! to sign. A failed estimate counts as (180°, 180°).

use mesa_core::Correspondence;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::error::EvalError;
use crate::five_point::{essential_five_point, NormalisedPair};
use mesa_geometry::{Intrinsics, Mat3, RigidTransform, Vec3};

/// Settings of the pose estimation (defaults: LoFTR's evaluation protocol).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseConfig {
    /// RANSAC threshold in pixels (divided by the mean focal length). LoFTR: 0.5.
    pub threshold_px: f64,
    /// RANSAC confidence. LoFTR: 0.99999.
    pub confidence: f64,
    /// Upper bound on RANSAC iterations (OpenCV's `findEssentialMat` default: 1000).
    pub max_iterations: usize,
    /// recoverPose distance threshold (in units of the baseline): triangulated points farther
    /// than this count as outliers. OpenCV's `recoverPose` default is 50; LoFTR's script passes
    /// 1e9 (no limit).
    pub distance_threshold: f64,
    /// Seed of the RANSAC sampler.
    pub seed: u64,
    /// The robust estimator of E (default: OpenCV's RANSAC, the LoFTR protocol).
    #[serde(default)]
    pub estimator: EssentialEstimator,
}

/// The robust estimator of the essential matrix.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EssentialEstimator {
    /// OpenCV's `findEssentialMat(RANSAC)`: inlier counting (the LoFTR protocol).
    #[default]
    Ransac,
    /// LO-MSAC ([`crate::lo_msac`]): truncated-quadratic scoring and local optimisation.
    LoMsac,
}

impl Default for PoseConfig {
    fn default() -> Self {
        Self {
            threshold_px: 0.5,
            confidence: 0.99999,
            max_iterations: 1000,
            distance_threshold: 50.0,
            seed: 0,
            estimator: EssentialEstimator::Ransac,
        }
    }
}

/// A relative-pose estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseEstimate {
    /// Estimated T_1←0 (translation has unit norm).
    pub cam1_from_cam0: RigidTransform,
    /// The essential matrix the pose was recovered from.
    pub essential: Mat3,
    /// RANSAC inlier mask, one entry per input correspondence.
    pub inliers: Vec<bool>,
    /// Number of RANSAC inliers.
    pub num_inliers: usize,
    /// Number of inliers passing the cheirality vote of the chosen decomposition.
    pub num_cheiral: usize,
    /// RANSAC iterations run.
    pub iterations: usize,
}

/// Rotation and translation error of an estimate, in degrees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseError {
    /// Angle of `R_estᵀ · R_gt`, degrees.
    pub r_err_deg: f64,
    /// Angle between estimated and GT translation, folded to ≤ 90°, degrees.
    pub t_err_deg: f64,
}

impl PoseError {
    /// The error of a failed estimate: (180°, 180°) as the reference.
    pub const FAILED: PoseError = PoseError {
        r_err_deg: 180.0,
        t_err_deg: 180.0,
    };
    /// `max(r_err, t_err)`: the per-pair error the AUC is computed from.
    pub fn max_deg(&self) -> f64 {
        self.r_err_deg.max(self.t_err_deg)
    }
}

/// Pose error of `estimate` against `ground_truth` (both T_1←0). NaN becomes 180°.
pub fn pose_error(estimate: &RigidTransform, ground_truth: &RigidTransform) -> PoseError {
    let t = estimate.translation;
    let t_gt = ground_truth.translation;
    let c = t.dot(t_gt) / (t.norm() * t_gt.norm());
    let mut t_err = c.clamp(-1.0, 1.0).acos().to_degrees();
    t_err = t_err.min(180.0 - t_err);
    let r_rel = estimate.rotation.transpose().mul(&ground_truth.rotation);
    let r_err = r_rel.rotation_angle_deg().abs();
    let fix = |v: f64| if v.is_nan() { 180.0 } else { v };
    PoseError {
        r_err_deg: fix(r_err),
        t_err_deg: fix(t_err),
    }
}

/// The algebraic residual `r = x1ᵀ E x0` and the Sampson denominator
/// `d = (E x0)₁² + (E x0)₂² + (Eᵀ x1)₁² + (Eᵀ x1)₂²` of a correspondence.
pub(crate) fn sampson_parts(e: &Mat3, p: &NormalisedPair) -> (f64, f64) {
    let m = &e.0;
    let (x0, y0, x1, y1) = (p[0], p[1], p[2], p[3]);
    let ex0 = [
        m[0][0] * x0 + m[0][1] * y0 + m[0][2],
        m[1][0] * x0 + m[1][1] * y0 + m[1][2],
        m[2][0] * x0 + m[2][1] * y0 + m[2][2],
    ];
    let etx1 = [
        m[0][0] * x1 + m[1][0] * y1 + m[2][0],
        m[0][1] * x1 + m[1][1] * y1 + m[2][1],
    ];
    let r = x1 * ex0[0] + y1 * ex0[1] + ex0[2];
    let d = ex0[0] * ex0[0] + ex0[1] * ex0[1] + etx1[0] * etx1[0] + etx1[1] * etx1[1];
    (r, d)
}

/// Sampson error (squared, normalised units) of `x1ᵀ E x0`, as OpenCV's `EMEstimatorCallback`.
pub fn sampson_sq(e: &Mat3, p: &NormalisedPair) -> f64 {
    let (r, d) = sampson_parts(e, p);
    r * r / d
}

/// OpenCV's `RANSACUpdateNumIters`.
pub(crate) fn update_num_iters(
    confidence: f64,
    outlier_ratio: f64,
    model_points: i32,
    max_iters: usize,
) -> usize {
    let p = confidence.clamp(0.0, 1.0);
    let ep = outlier_ratio.clamp(0.0, 1.0);
    let num = (1.0 - p).max(f64::MIN_POSITIVE);
    let denom = 1.0 - (1.0 - ep).powi(model_points);
    if denom < f64::MIN_POSITIVE {
        return 0;
    }
    let (num, denom) = (num.ln(), denom.ln());
    if denom >= 0.0 || -num >= max_iters as f64 * -denom {
        max_iters
    } else {
        (num / denom).round() as usize
    }
}

/// Five distinct correspondences of `points` (≥ 5) drawn uniformly: the minimal sample of both
/// essential-matrix estimators.
pub(crate) fn draw_five(rng: &mut impl Rng, points: &[NormalisedPair]) -> [NormalisedPair; 5] {
    let n = points.len();
    let mut idx = [0usize; 5];
    let mut k = 0;
    while k < 5 {
        let c = rng.random_range(0..n);
        if !idx[..k].contains(&c) {
            idx[k] = c;
            k += 1;
        }
    }
    std::array::from_fn(|i| points[idx[i]])
}

/// Result of the RANSAC stage: the candidate essential matrices and the inlier mask.
#[derive(Debug, Clone)]
pub struct EssentialRansac {
    /// Candidates: one (the best model) normally, all solutions when exactly 5 points were given.
    pub candidates: Vec<Mat3>,
    /// Inlier mask of the best model.
    pub inliers: Vec<bool>,
    /// Iterations run.
    pub iterations: usize,
}

/// RANSAC essential matrix on normalised correspondences (OpenCV `findEssentialMat(RANSAC)`
/// semantics); `threshold` in normalised units. `None` with fewer than 5 points or no model.
pub fn find_essential_ransac(
    points: &[NormalisedPair],
    threshold: f64,
    cfg: &PoseConfig,
) -> Option<EssentialRansac> {
    let n = points.len();
    if n < 5 {
        return None;
    }
    let thresh_sq = threshold * threshold;
    let count_inliers = |e: &Mat3, mask: &mut Vec<bool>| -> usize {
        mask.clear();
        mask.extend(points.iter().map(|p| sampson_sq(e, p) <= thresh_sq));
        mask.iter().filter(|&&b| b).count()
    };
    if n == 5 {
        let sample: [NormalisedPair; 5] = std::array::from_fn(|i| points[i]);
        let candidates = essential_five_point(&sample);
        if candidates.is_empty() {
            return None;
        }
        return Some(EssentialRansac {
            candidates,
            inliers: vec![true; 5],
            iterations: 1,
        });
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut best: Option<Mat3> = None;
    let mut best_mask = Vec::new();
    let mut mask = Vec::with_capacity(n);
    let mut best_count = 0usize;
    let mut niters = cfg.max_iterations;
    let mut iter = 0;
    while iter < niters {
        iter += 1;
        let sample = draw_five(&mut rng, points);
        for e in essential_five_point(&sample) {
            let good = count_inliers(&e, &mut mask);
            if good > best_count.max(4) {
                best_count = good;
                best = Some(e);
                std::mem::swap(&mut best_mask, &mut mask);
                niters = update_num_iters(cfg.confidence, (n - good) as f64 / n as f64, 5, niters);
            }
        }
    }
    best.map(|e| EssentialRansac {
        candidates: vec![e],
        inliers: best_mask,
        iterations: iter,
    })
}

/// The essential matrix of `points` by `cfg.estimator` ([`find_essential_ransac`] or
/// [`crate::lo_msac::find_essential_lo_msac`]); `threshold` in normalised units.
pub fn find_essential(
    points: &[NormalisedPair],
    threshold: f64,
    cfg: &PoseConfig,
) -> Option<EssentialRansac> {
    match cfg.estimator {
        EssentialEstimator::Ransac => find_essential_ransac(points, threshold, cfg),
        EssentialEstimator::LoMsac => {
            crate::lo_msac::find_essential_lo_msac(points, threshold, cfg)
        }
    }
}

/// The four (R, t) decompositions of E, in OpenCV's order: (R1, t), (R2, t), (R1, −t), (R2, −t).
pub fn decompose_essential(e: &Mat3) -> Option<[(Mat3, Vec3); 4]> {
    let m = faer::Mat::<f64>::from_fn(3, 3, |i, j| e.0[i][j]);
    let svd = m.svd().ok()?;
    let (u, v) = (svd.U(), svd.V());
    let mut um = Mat3(std::array::from_fn(|i| std::array::from_fn(|j| u[(i, j)])));
    // faer gives V; OpenCV works with Vt.
    let mut vt = Mat3(std::array::from_fn(|i| std::array::from_fn(|j| v[(j, i)])));
    if um.det() < 0.0 {
        um = um.scale(-1.0);
    }
    if vt.det() < 0.0 {
        vt = vt.scale(-1.0);
    }
    let w = Mat3([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]);
    let r1 = um.mul(&w).mul(&vt);
    let r2 = um.mul(&w.transpose()).mul(&vt);
    let t = um.column(2);
    let tn = -t;
    Some([(r1, t), (r2, t), (r1, tn), (r2, tn)])
}

/// Smallest-eigenvalue eigenvector of a symmetric 4×4 matrix (cyclic Jacobi).
#[allow(clippy::needless_range_loop)]
fn smallest_eigenvector_sym4(mut a: [[f64; 4]; 4]) -> [f64; 4] {
    let mut v = [[0.0f64; 4]; 4];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _sweep in 0..30 {
        let off: f64 = (0..4)
            .flat_map(|i| (0..4).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i][j] * a[i][j])
            .sum();
        let diag: f64 = (0..4).map(|i| a[i][i] * a[i][i]).sum();
        if off <= 1e-30 * diag.max(1e-300) {
            break;
        }
        for p in 0..3 {
            for q in p + 1..4 {
                if a[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..4 {
                    let (akp, akq) = (a[k][p], a[k][q]);
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for k in 0..4 {
                    let (apk, aqk) = (a[p][k], a[q][k]);
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for row in v.iter_mut() {
                    let (vkp, vkq) = (row[p], row[q]);
                    row[p] = c * vkp - s * vkq;
                    row[q] = s * vkp + c * vkq;
                }
            }
        }
    }
    let k = (0..4)
        .min_by(|&i, &j| a[i][i].total_cmp(&a[j][j]))
        .unwrap_or(3);
    [v[0][k], v[1][k], v[2][k], v[3][k]]
}

/// DLT triangulation (OpenCV `triangulatePoints`) with P0 = [I | 0], P1 = [R | t]; homogeneous.
pub fn triangulate_dlt(r: &Mat3, t: &Vec3, p: &NormalisedPair) -> [f64; 4] {
    let p1 = [
        [r.0[0][0], r.0[0][1], r.0[0][2], t[0]],
        [r.0[1][0], r.0[1][1], r.0[1][2], t[1]],
        [r.0[2][0], r.0[2][1], r.0[2][2], t[2]],
    ];
    let p0 = [
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
    ];
    let rows: [[f64; 4]; 4] = [
        std::array::from_fn(|k| p[0] * p0[2][k] - p0[0][k]),
        std::array::from_fn(|k| p[1] * p0[2][k] - p0[1][k]),
        std::array::from_fn(|k| p[2] * p1[2][k] - p1[0][k]),
        std::array::from_fn(|k| p[3] * p1[2][k] - p1[1][k]),
    ];
    // Smallest right singular vector of A itself (as OpenCV), not of AᵀA: far points (w ≈ 0)
    // keep the sign of w.
    let a = faer::Mat::<f64>::from_fn(4, 4, |i, j| rows[i][j]);
    if let Ok(svd) = a.svd() {
        let v = svd.V();
        return [v[(0, 3)], v[(1, 3)], v[(2, 3)], v[(3, 3)]];
    }
    let ata: [[f64; 4]; 4] = std::array::from_fn(|i| {
        std::array::from_fn(|j| (0..4).map(|k| rows[k][i] * rows[k][j]).sum())
    });
    smallest_eigenvector_sym4(ata)
}

/// OpenCV's `recoverPose`: the decomposition of `e` with most points (among `mask`) in front of
/// both cameras and closer than `distance_threshold`. Returns (count, R, t, cheirality mask).
pub fn recover_pose(
    e: &Mat3,
    points: &[NormalisedPair],
    mask: &[bool],
    distance_threshold: f64,
) -> Option<(usize, Mat3, Vec3, Vec<bool>)> {
    let decs = decompose_essential(e)?;
    let mut results: Vec<(usize, Vec<bool>)> = Vec::with_capacity(4);
    for (r, t) in &decs {
        let good: Vec<bool> = points
            .iter()
            .zip(mask)
            .map(|(p, &m)| {
                if !m {
                    return false;
                }
                let q = triangulate_dlt(r, t, p);
                if !(q[2] * q[3] > 0.0) {
                    return false;
                }
                let x = [q[0] / q[3], q[1] / q[3], q[2] / q[3]];
                if !(x[2] < distance_threshold) {
                    return false;
                }
                let z1 = r.0[2][0] * x[0] + r.0[2][1] * x[1] + r.0[2][2] * x[2] + t[2];
                z1 > 0.0 && z1 < distance_threshold
            })
            .collect();
        let count = good.iter().filter(|&&b| b).count();
        results.push((count, good));
    }
    let g: Vec<usize> = results.iter().map(|r| r.0).collect();
    let pick = if g[0] >= g[1] && g[0] >= g[2] && g[0] >= g[3] {
        0
    } else if g[1] >= g[0] && g[1] >= g[2] && g[1] >= g[3] {
        1
    } else if g[2] >= g[0] && g[2] >= g[1] && g[2] >= g[3] {
        2
    } else {
        3
    };
    let (r, t) = decs[pick];
    let (count, good) = results.swap_remove(pick);
    Some((count, r, t, good))
}

/// Normalises image-frame correspondences by K0 / K1 (LoFTR's `estimate_pose` input).
pub fn normalise_correspondences(
    matches: &[Correspondence],
    k0: &Intrinsics,
    k1: &Intrinsics,
) -> Vec<NormalisedPair> {
    matches
        .iter()
        .map(|c| {
            let (x0, y0) = k0.normalise(c.x0 as f64, c.y0 as f64);
            let (x1, y1) = k1.normalise(c.x1 as f64, c.y1 as f64);
            [x0, y0, x1, y1]
        })
        .collect()
}

/// LoFTR's `f_mean`: `mean(fx0, fy1, fx0, fy1)`.
pub fn mean_focal(k0: &Intrinsics, k1: &Intrinsics) -> f64 {
    (k0.fx + k1.fy + k0.fx + k1.fy) / 4.0
}

/// Estimates T_1←0 from image-frame correspondences (LoFTR protocol, see the module docs).
///
/// `Ok(None)` when there are fewer than 5 correspondences or no pose could be found (count the
/// pair as [`PoseError::FAILED`]); `Err` for invalid intrinsics or non-finite coordinates.
pub fn estimate_relative_pose(
    matches: &[Correspondence],
    k0: &Intrinsics,
    k1: &Intrinsics,
    cfg: &PoseConfig,
) -> Result<Option<PoseEstimate>, EvalError> {
    let _span = tracing::info_span!("estimate_relative_pose", n = matches.len()).entered();
    if !k0.is_valid() || !k1.is_valid() {
        return Err(EvalError::Invalid(
            "intrinsics must be finite with non-zero focal lengths".into(),
        ));
    }
    if matches
        .iter()
        .any(|c| !(c.x0.is_finite() && c.y0.is_finite() && c.x1.is_finite() && c.y1.is_finite()))
    {
        return Err(EvalError::Invalid(
            "non-finite correspondence coordinate".into(),
        ));
    }
    if !(cfg.threshold_px > 0.0) || !(0.0..=1.0).contains(&cfg.confidence) {
        return Err(EvalError::Invalid(format!(
            "pose config: threshold {} must be > 0 and confidence {} in [0, 1]",
            cfg.threshold_px, cfg.confidence
        )));
    }
    let points = normalise_correspondences(matches, k0, k1);
    let threshold = cfg.threshold_px / mean_focal(k0, k1);
    Ok(estimate_from_normalised(&points, threshold, cfg))
}

/// [`estimate_relative_pose`] on already normalised points with a normalised threshold.
pub fn estimate_from_normalised(
    points: &[NormalisedPair],
    threshold: f64,
    cfg: &PoseConfig,
) -> Option<PoseEstimate> {
    let ransac = find_essential(points, threshold, cfg)?;
    let num_inliers = ransac.inliers.iter().filter(|&&b| b).count();
    let mut best: Option<PoseEstimate> = None;
    for e in &ransac.candidates {
        let Some((count, r, t, _)) =
            recover_pose(e, points, &ransac.inliers, cfg.distance_threshold)
        else {
            continue;
        };
        if count > best.as_ref().map_or(0, |b| b.num_cheiral) {
            best = Some(PoseEstimate {
                cam1_from_cam0: RigidTransform::new(r, t),
                essential: *e,
                inliers: ransac.inliers.clone(),
                num_inliers,
                num_cheiral: count,
                iterations: ransac.iterations,
            });
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn update_num_iters_matches_opencv_formula() {
        // 50% outliers, 5 points, p = 0.99999: log(1e-5)/log(1 - 0.5^5) = 362.6 → 363
        assert_eq!(update_num_iters(0.99999, 0.5, 5, 1000), 363);
        assert_eq!(update_num_iters(0.99999, 0.0, 5, 1000), 0);
        assert_eq!(update_num_iters(0.99999, 0.9, 5, 1000), 1000);
    }

    #[test]
    fn jacobi_finds_the_null_vector() {
        // A = B Bᵀ with a known null vector n.
        let n = [0.5, -0.5, 0.5, 0.5];
        let basis = [
            [0.5, 0.5, 0.5, -0.5],
            [0.5, 0.5, -0.5, 0.5],
            [0.5, -0.5, -0.5, -0.5],
        ];
        let w = [3.0, 1.5, 0.2];
        let a: [[f64; 4]; 4] = std::array::from_fn(|i| {
            std::array::from_fn(|j| (0..3).map(|k| w[k] * basis[k][i] * basis[k][j]).sum())
        });
        let v = smallest_eigenvector_sym4(a);
        let d: f64 = (0..4).map(|i| v[i] * n[i]).sum();
        assert!((d.abs() - 1.0).abs() < 1e-10, "{v:?}");
    }

    #[test]
    fn pose_error_folds_translation_and_handles_nan() {
        let gt = RigidTransform::new(Mat3::IDENTITY, [1.0, 0.0, 0.0]);
        let flipped = RigidTransform::new(Mat3::IDENTITY, [-1.0, 0.0, 0.0]);
        let e = pose_error(&flipped, &gt);
        assert!(e.t_err_deg.abs() < 1e-9 && e.r_err_deg.abs() < 1e-9);
        let rot = RigidTransform::new(
            Mat3::rotation_axis_angle([0.0, 1.0, 0.0], 10f64.to_radians()),
            [0.0, 1.0, 0.0],
        );
        let e = pose_error(&rot, &gt);
        assert!((e.r_err_deg - 10.0).abs() < 1e-9 && (e.t_err_deg - 90.0).abs() < 1e-9);
        assert!((e.max_deg() - 90.0).abs() < 1e-9);
        let zero = RigidTransform::new(Mat3::IDENTITY, [0.0; 3]);
        assert_eq!(pose_error(&zero, &gt).t_err_deg, 180.0);
    }
}
