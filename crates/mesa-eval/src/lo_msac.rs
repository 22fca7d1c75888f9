//! LO-MSAC essential matrix: 5-point minimal samples scored by the truncated quadratic (MSAC)
//! cost, every new best model polished by local optimisation (Chum, Matas & Kittler,
//! *Locally Optimized RANSAC*, 2003; Lebeda, Matas & Chum, *Fixing the Locally Optimized
//! RANSAC*, 2012): Levenberg–Marquardt refinements on the essential manifold over the weighted
//! inliers of a shrinking threshold.
//!
//! It is the second pose estimator of `cargo xtask eval` beside the LoFTR-protocol RANSAC of
//! [`crate::pose`]. Against OpenCV's
//! `USAC_MAGSAC` it is checked on the pose fixture (`tests/opencv_parity.rs`).

use mesa_geometry::Mat3;
use rand::SeedableRng;

use crate::five_point::{essential_five_point, NormalisedPair};
use crate::pose::{sampson_sq, update_num_iters, EssentialRansac, PoseConfig};

/// Least-squares refits per local optimisation.
const LO_STEPS: usize = 6;
/// Levenberg–Marquardt iterations per refinement.
const LM_ITERATIONS: usize = 4;
/// Threshold multiplier of the first refit; it shrinks linearly to 1 over [`LO_STEPS`].
const LO_FIRST_MULTIPLIER: f64 = 3.0;

/// MSAC cost of `e`: `Σ min(sampson², τ²)`.
fn msac_cost(e: &Mat3, points: &[NormalisedPair], thresh_sq: f64) -> f64 {
    points
        .iter()
        .map(|p| {
            let s = sampson_sq(e, p);
            if s < thresh_sq {
                s
            } else {
                thresh_sq
            }
        })
        .sum()
}

/// Projects `m` onto the essential manifold: singular values `(s, s, 0)`, `s` the mean of the
/// two largest. `None` when the SVD fails.
pub fn project_to_essential(m: &Mat3) -> Option<Mat3> {
    let a = faer::Mat::<f64>::from_fn(3, 3, |i, j| m.0[i][j]);
    let svd = a.svd().ok()?;
    let (u, v, s) = (svd.U(), svd.V(), svd.S().column_vector());
    let sigma = 0.5 * (s[0] + s[1]);
    let e = Mat3(std::array::from_fn(|i| {
        std::array::from_fn(|j| sigma * (u[(i, 0)] * v[(j, 0)] + u[(i, 1)] * v[(j, 1)]))
    }));
    let norm = e.frobenius();
    (norm > 0.0 && norm.is_finite()).then(|| e.scale(1.0 / norm))
}

/// Linear least-squares essential matrix of `points` (≥ 8; the 8-point system
/// `x1ᵀ E x0 = 0` solved by the smallest right singular vector), projected onto the
/// essential manifold.
pub fn essential_least_squares(points: &[&NormalisedPair]) -> Option<Mat3> {
    let weighted: Vec<(&NormalisedPair, f64)> = points.iter().map(|p| (*p, 1.0)).collect();
    essential_weighted_least_squares(&weighted)
}

/// [`essential_least_squares`] with a weight per point (rows scaled by `√w`).
pub fn essential_weighted_least_squares(points: &[(&NormalisedPair, f64)]) -> Option<Mat3> {
    if points.iter().filter(|(_, w)| *w > 0.0).count() < 8 {
        return None;
    }
    // Normal equations AᵀA (9×9): the smallest eigenvector is the smallest right singular
    // vector of A, at a fixed cost whatever the number of points.
    let mut ata = [[0.0f64; 9]; 9];
    for (p, w) in points {
        let (x0, y0, x1, y1) = (p[0], p[1], p[2], p[3]);
        let row = [x1 * x0, x1 * y0, x1, y1 * x0, y1 * y0, y1, x0, y0, 1.0];
        for (i, ata_row) in ata.iter_mut().enumerate() {
            for (j, a) in ata_row.iter_mut().enumerate().skip(i) {
                *a += w * row[i] * row[j];
            }
        }
    }
    // Upper triangle filled; faer reads the lower one from the mirrored index.
    let a = faer::Mat::<f64>::from_fn(9, 9, |i, j| ata[i.min(j)][i.max(j)]);
    let eig = a.self_adjoint_eigen(faer::Side::Lower).ok()?;
    // Eigenvalues ascending: the first column is the null vector.
    let v = eig.U();
    let e = Mat3(std::array::from_fn(|i| {
        std::array::from_fn(|j| v[(3 * i + j, 0)])
    }));
    project_to_essential(&e)
}

/// Signed Sampson residual `x1ᵀ E x0 / √d` ([`crate::pose::sampson_parts`]).
fn sampson_residual(e: &Mat3, p: &NormalisedPair) -> f64 {
    let (r, d) = crate::pose::sampson_parts(e, p);
    if d > 0.0 {
        r / d.sqrt()
    } else {
        0.0
    }
}

/// Solves `m x = b` (6×6) by Gaussian elimination with partial pivoting; `None` when singular.
fn solve6(mut m: [[f64; 6]; 6], mut b: [f64; 6]) -> Option<[f64; 6]> {
    for col in 0..6 {
        let pivot = (col..6).max_by(|&i, &j| m[i][col].abs().total_cmp(&m[j][col].abs()))?;
        if !(m[pivot][col].abs() > 1e-300) {
            return None;
        }
        m.swap(col, pivot);
        b.swap(col, pivot);
        let pivot_row = m[col];
        for row in col + 1..6 {
            let f = m[row][col] / pivot_row[col];
            for (x, p) in m[row].iter_mut().zip(&pivot_row).skip(col) {
                *x -= f * p;
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0f64; 6];
    for row in (0..6).rev() {
        let s: f64 = (row + 1..6).map(|k| m[row][k] * x[k]).sum();
        x[row] = (b[row] - s) / m[row][row];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// `E = U diag(1, 1, 0) Vᵀ` with `U, V` rotations: the essential manifold's parametrisation
/// (Hartley & Zisserman, Sec. 9.6) that [`refine_essential`] perturbs.
struct EssentialFrame {
    u: Mat3,
    v: Mat3,
}

impl EssentialFrame {
    fn of(e: &Mat3) -> Option<Self> {
        let a = faer::Mat::<f64>::from_fn(3, 3, |i, j| e.0[i][j]);
        let svd = a.svd().ok()?;
        let (u, v) = (svd.U(), svd.V());
        let mut u = Mat3(std::array::from_fn(|i| std::array::from_fn(|j| u[(i, j)])));
        let mut v = Mat3(std::array::from_fn(|i| std::array::from_fn(|j| v[(i, j)])));
        // The third columns meet the zero singular value: flipping them keeps E.
        for m in [&mut u, &mut v] {
            if m.det() < 0.0 {
                for row in m.0.iter_mut() {
                    row[2] = -row[2];
                }
            }
        }
        Some(Self { u, v })
    }

    /// E of the frame perturbed by rotations `exp([a]ₓ)`, `exp([b]ₓ)` on the right of U, V.
    fn essential(&self, delta: &[f64; 6]) -> Mat3 {
        let rot = |w: [f64; 3]| {
            let n = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
            if n == 0.0 {
                Mat3::IDENTITY
            } else {
                Mat3::rotation_axis_angle(w, n)
            }
        };
        let u = self.u.mul(&rot([delta[0], delta[1], delta[2]]));
        let v = self.v.mul(&rot([delta[3], delta[4], delta[5]]));
        let d = Mat3([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]]);
        u.mul(&d).mul(&v.transpose())
    }
}

/// Levenberg–Marquardt refinement of `e` on the essential manifold minimising the weighted
/// squared Sampson residuals of `points` (`(point, weight)`); stays in the basin of `e`, unlike
/// a linear refit, which planar or near-degenerate inlier sets lead astray.
pub fn refine_essential(
    e: &Mat3,
    points: &[(&NormalisedPair, f64)],
    iterations: usize,
) -> Option<Mat3> {
    if points.len() < 6 {
        return None;
    }
    let mut frame = EssentialFrame::of(e)?;
    let cost_of = |e: &Mat3| -> f64 {
        points
            .iter()
            .map(|(p, w)| w * sampson_residual(e, p).powi(2))
            .sum()
    };
    let zero = [0.0f64; 6];
    let mut current = frame.essential(&zero);
    let mut cost = cost_of(&current);
    let mut lambda = 1e-3;
    const H: f64 = 1e-7;
    for _ in 0..iterations {
        // Numerical Jacobian of the weighted residuals (central differences).
        let mut jtj = [[0.0f64; 6]; 6];
        let mut jtr = [0.0f64; 6];
        let plus: Vec<Mat3> = (0..6)
            .map(|k| {
                let mut d = zero;
                d[k] = H;
                frame.essential(&d)
            })
            .collect();
        let minus: Vec<Mat3> = (0..6)
            .map(|k| {
                let mut d = zero;
                d[k] = -H;
                frame.essential(&d)
            })
            .collect();
        for (p, w) in points {
            let sw = w.sqrt();
            let r = sw * sampson_residual(&current, p);
            let j: [f64; 6] = std::array::from_fn(|k| {
                sw * (sampson_residual(&plus[k], p) - sampson_residual(&minus[k], p)) / (2.0 * H)
            });
            for a in 0..6 {
                jtr[a] += j[a] * r;
                for b in 0..6 {
                    jtj[a][b] += j[a] * j[b];
                }
            }
        }
        let mut improved = false;
        for _ in 0..6 {
            let mut m = jtj;
            for (a, row) in m.iter_mut().enumerate() {
                row[a] += lambda * (jtj[a][a] + 1e-12);
            }
            let Some(delta) = solve6(m, jtr.map(|x| -x)) else {
                lambda *= 10.0;
                continue;
            };
            let candidate = frame.essential(&delta);
            let c = cost_of(&candidate);
            if c < cost {
                frame = EssentialFrame::of(&candidate)?;
                current = frame.essential(&zero);
                cost = c;
                lambda = (lambda * 0.1).max(1e-12);
                improved = true;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    let norm = current.frobenius();
    (norm > 0.0 && norm.is_finite()).then(|| current.scale(1.0 / norm))
}

/// Local optimisation of `e`: Levenberg–Marquardt refinements ([`refine_essential`]) on the
/// Tukey-weighted inliers of thresholds `m·τ`, `m` from [`LO_FIRST_MULTIPLIER`] down to 1;
/// returns the best model and its cost (`e` itself when no refinement is better).
fn local_optimise(e: Mat3, cost: f64, points: &[NormalisedPair], thresh_sq: f64) -> (Mat3, f64) {
    let (mut best, mut best_cost) = (e, cost);
    let mut current = e;
    for step in 0..LO_STEPS {
        let m = LO_FIRST_MULTIPLIER
            - (LO_FIRST_MULTIPLIER - 1.0) * step as f64 / (LO_STEPS - 1).max(1) as f64;
        let t_sq = thresh_sq * m * m;
        // Tukey-style weights (1 − s/t²)² on the inliers of threshold t: the refit leans on the
        // points the current model explains best, as MAGSAC++'s σ-consensus does.
        let inliers: Vec<(&NormalisedPair, f64)> = points
            .iter()
            .filter_map(|p| {
                let s = sampson_sq(&current, p);
                (s <= t_sq).then(|| (p, (1.0 - s / t_sq).powi(2)))
            })
            .collect();
        let Some(refit) = refine_essential(&current, &inliers, LM_ITERATIONS) else {
            break;
        };
        let c = msac_cost(&refit, points, thresh_sq);
        if c < best_cost {
            best = refit;
            best_cost = c;
        }
        current = refit;
    }
    (best, best_cost)
}

/// LO-MSAC essential matrix on normalised correspondences; `threshold` in normalised units (the
/// inlier threshold τ and the MSAC truncation). Sampling and the adaptive iteration count are
/// as [`crate::pose::find_essential_ransac`] (seeded, `cfg.confidence`, `cfg.max_iterations`).
/// `None` with fewer than 5 points or no model.
pub fn find_essential_lo_msac(
    points: &[NormalisedPair],
    threshold: f64,
    cfg: &PoseConfig,
) -> Option<EssentialRansac> {
    let n = points.len();
    if n < 5 {
        return None;
    }
    if n == 5 {
        return crate::pose::find_essential_ransac(points, threshold, cfg);
    }
    let thresh_sq = threshold * threshold;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut best: Option<(Mat3, f64)> = None;
    let mut niters = cfg.max_iterations;
    let mut iter = 0;
    while iter < niters {
        iter += 1;
        let sample = crate::pose::draw_five(&mut rng, points);
        for e in essential_five_point(&sample) {
            let cost = msac_cost(&e, points, thresh_sq);
            if best.as_ref().is_some_and(|(_, c)| cost >= *c) {
                continue;
            }
            let (e, cost) = local_optimise(e, cost, points, thresh_sq);
            if best.as_ref().is_some_and(|(_, c)| cost >= *c) {
                continue;
            }
            let good = points
                .iter()
                .filter(|p| sampson_sq(&e, p) <= thresh_sq)
                .count();
            best = Some((e, cost));
            niters = update_num_iters(cfg.confidence, (n - good) as f64 / n as f64, 5, niters);
        }
    }
    let (e, _) = best?;
    let inliers: Vec<bool> = points
        .iter()
        .map(|p| sampson_sq(&e, p) <= thresh_sq)
        .collect();
    Some(EssentialRansac {
        candidates: vec![e],
        inliers,
        iterations: iter,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use mesa_geometry::{RigidTransform, Vec3};
    use rand::Rng;

    /// Noise-free correspondences of random points seen by two cameras, and the true E.
    fn scene(n: usize, seed: u64) -> (Vec<NormalisedPair>, Mat3) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let pose = RigidTransform::new(
            Mat3::rotation_axis_angle([0.2, 1.0, 0.1], 0.3),
            Vec3::new(1.0, 0.1, 0.2),
        );
        let mut pts = Vec::new();
        while pts.len() < n {
            let x = Vec3::new(
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
                rng.random_range(4.0..8.0),
            );
            let y = pose.apply(x);
            if y[2] > 0.1 {
                pts.push([x[0] / x[2], x[1] / x[2], y[0] / y[2], y[1] / y[2]]);
            }
        }
        (pts, pose.essential())
    }

    fn sign_free_distance(a: &Mat3, b: &Mat3) -> f64 {
        let (a, b) = (a.scale(1.0 / a.frobenius()), b.scale(1.0 / b.frobenius()));
        a.add(&b.scale(-1.0)).frobenius().min(a.add(&b).frobenius())
    }

    #[test]
    fn least_squares_recovers_e_from_exact_points() {
        let (pts, e_true) = scene(30, 1);
        let refs: Vec<&NormalisedPair> = pts.iter().collect();
        let e = essential_least_squares(&refs).unwrap();
        assert!(sign_free_distance(&e, &e_true) < 1e-8);
        // The projection gives two equal singular values and a zero one: det 0, 2EEᵀE = tr(EEᵀ)E.
        assert!(e.det().abs() < 1e-12);
        let eet = e.mul(&e.transpose());
        let lhs = eet.mul(&e).scale(2.0);
        let rhs = e.scale(eet.trace());
        assert!(lhs.add(&rhs.scale(-1.0)).frobenius() < 1e-10);
        assert!(essential_least_squares(&refs[..7]).is_none());
    }

    #[test]
    fn lo_msac_finds_the_inliers_among_half_outliers() {
        let (mut pts, e_true) = scene(200, 2);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        // Half the points: random pairs.
        for p in pts.iter_mut().skip(100) {
            *p = std::array::from_fn(|_| rng.random_range(-0.4..0.4));
        }
        // Small noise on the inliers.
        for p in pts.iter_mut().take(100) {
            for v in p.iter_mut() {
                *v += rng.random_range(-5e-4..5e-4);
            }
        }
        let r = find_essential_lo_msac(&pts, 2e-3, &PoseConfig::default()).unwrap();
        let e = r.candidates[0];
        assert!(sign_free_distance(&e, &e_true) < 0.05, "{e:?}");
        let inl_true = r.inliers[..100].iter().filter(|&&b| b).count();
        let inl_false = r.inliers[100..].iter().filter(|&&b| b).count();
        assert!(inl_true >= 95, "{inl_true}");
        assert!(inl_false <= 10, "{inl_false}");
    }

    #[test]
    fn too_few_points_give_none() {
        let (pts, _) = scene(4, 3);
        assert!(find_essential_lo_msac(&pts, 1e-3, &PoseConfig::default()).is_none());
    }
}
