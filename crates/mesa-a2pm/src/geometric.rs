//! Epipolar geometry in image pixels for EGAM ([`crate::egam`]): the normalised 8-point
//! fundamental matrix, the Sampson distance and a RANSAC fit refined on its inliers.

use mesa_core::Correspondence;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A 3×3 matrix, row-major rows.
pub type Mat3 = [[f64; 3]; 3];

/// Normalised 8-point fundamental matrix (Hartley) of ≥ 8 correspondences, rank 2 enforced:
/// `[x1, y1, 1] · F · [x0, y0, 1]ᵀ = 0`. `None` for fewer than 8 points or a degenerate set.
pub fn fundamental_8pt(matches: &[Correspondence]) -> Option<Mat3> {
    if matches.len() < 8 {
        return None;
    }
    let (t0, t1) = (hartley(matches, 0)?, hartley(matches, 1)?);
    let n = matches.len().max(9);
    let a = faer::Mat::<f64>::from_fn(n, 9, |r, c| {
        let Some(m) = matches.get(r) else {
            return 0.0;
        };
        let p0 = apply(&t0, m.x0 as f64, m.y0 as f64);
        let p1 = apply(&t1, m.x1 as f64, m.y1 as f64);
        p1[c / 3] * p0[c % 3]
    });
    let svd = a.svd().ok()?;
    let v = svd.V();
    let f: Mat3 = std::array::from_fn(|r| std::array::from_fn(|c| v[(r * 3 + c, 8)]));
    if f.iter().flatten().any(|x| !x.is_finite()) {
        return None;
    }
    // Rank 2: zero the smallest singular value.
    let fm = faer::Mat::<f64>::from_fn(3, 3, |r, c| f[r][c]);
    let s = fm.svd().ok()?;
    let (u, sv, vv) = (s.U(), s.S().column_vector(), s.V());
    let f2: Mat3 = std::array::from_fn(|r| {
        std::array::from_fn(|c| (0..2).map(|k| u[(r, k)] * sv[k] * vv[(c, k)]).sum())
    });
    // Undo the normalisation: F = T1ᵀ F' T0.
    let f = mul(&mul(&transpose(&t1), &f2), &t0);
    let norm = f.iter().flatten().map(|x| x * x).sum::<f64>().sqrt();
    (norm > 0.0 && norm.is_finite()).then(|| f.map(|row| row.map(|x| x / norm)))
}

/// Sampson distance (pixels) of a correspondence to `f`.
pub fn sampson_px(f: &Mat3, m: &Correspondence) -> f64 {
    let p0 = [m.x0 as f64, m.y0 as f64, 1.0];
    let p1 = [m.x1 as f64, m.y1 as f64, 1.0];
    let fp0: [f64; 3] = std::array::from_fn(|r| (0..3).map(|c| f[r][c] * p0[c]).sum());
    let ftp1: [f64; 3] = std::array::from_fn(|c| (0..3).map(|r| f[r][c] * p1[r]).sum());
    let e: f64 = (0..3).map(|k| p1[k] * fp0[k]).sum();
    let d = fp0[0] * fp0[0] + fp0[1] * fp0[1] + ftp1[0] * ftp1[0] + ftp1[1] * ftp1[1];
    if d > 0.0 {
        (e * e / d).sqrt()
    } else {
        f64::INFINITY
    }
}

/// Confidence of [`ransac_fundamental`]'s adaptive stop.
const RANSAC_CONFIDENCE: f64 = 0.999;
/// [`ransac_fundamental`] draws at least this many samples.
const MIN_RANSAC_ITERATIONS: usize = 50;

/// RANSAC fundamental matrix: the 8-point sample with the most inliers (Sampson distance below
/// `threshold_px`), refitted by local optimisation on its inliers; at most `iterations` samples, fewer once the best
/// inlier share makes an all-inlier sample certain at 99.9 %. Returns F and the inlier flags; `None` when no
/// sample gives an F.
pub fn ransac_fundamental(
    matches: &[Correspondence],
    threshold_px: f64,
    iterations: usize,
    seed: u64,
) -> Option<(Mat3, Vec<bool>)> {
    if matches.len() < 8 {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let inliers_of = |f: &Mat3| -> Vec<bool> {
        matches
            .iter()
            .map(|m| sampson_px(f, m) < threshold_px)
            .collect()
    };
    let mut best: Option<(usize, Mat3)> = None;
    let mut sample = Vec::with_capacity(8);
    // Adaptive stop (confidence 0.999): enough samples to draw one all-inlier 8-set.
    let mut needed = iterations.max(1);
    let mut done = 0;
    while done < needed {
        done += 1;
        sample.clear();
        let mut picked = [usize::MAX; 8];
        let mut k = 0;
        while k < 8 {
            let i = rng.random_range(0..matches.len());
            if !picked[..k].contains(&i) {
                picked[k] = i;
                sample.push(matches[i]);
                k += 1;
            }
        }
        let Some(f) = fundamental_8pt(&sample) else {
            continue;
        };
        let count = inliers_of(&f).iter().filter(|&&b| b).count();
        if best.as_ref().is_none_or(|(c, _)| count > *c) {
            best = Some((count, f));
            let w = count as f64 / matches.len() as f64;
            let p_good = w.powi(8);
            if p_good >= 1.0 {
                needed = done;
            } else if p_good > 0.0 {
                let k = ((1.0 - RANSAC_CONFIDENCE).ln() / (1.0 - p_good).ln()).ceil();
                needed = needed.min((k.max(1.0) as usize).max(MIN_RANSAC_ITERATIONS));
            }
        }
    }
    let (_, f) = best?;
    // Local optimisation (LO-RANSAC's inner least squares): refits on the inliers of a threshold
    // shrinking from 2× to 1×; a refit is kept while it does not lose support at the threshold.
    let count = |inl: &[bool]| inl.iter().filter(|&&b| b).count();
    let mut best_f = f;
    let mut best_inl = inliers_of(&f);
    for m in [2.0, 1.5, 1.0] {
        let wide: Vec<Correspondence> = matches
            .iter()
            .filter(|c| sampson_px(&best_f, c) < m * threshold_px)
            .copied()
            .collect();
        let Some(refit) = fundamental_8pt(&wide) else {
            break;
        };
        let inl = inliers_of(&refit);
        if count(&inl) >= count(&best_inl) {
            best_f = refit;
            best_inl = inl;
        }
    }
    Some((best_f, best_inl))
}

/// Hartley normalisation of side `s`: centroid to the origin, mean distance √2.
fn hartley(matches: &[Correspondence], s: usize) -> Option<Mat3> {
    let pt = |m: &Correspondence| {
        if s == 0 {
            (m.x0 as f64, m.y0 as f64)
        } else {
            (m.x1 as f64, m.y1 as f64)
        }
    };
    let n = matches.len() as f64;
    let (mx, my) = matches
        .iter()
        .map(pt)
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + x / n, b + y / n));
    let d = matches
        .iter()
        .map(pt)
        .map(|(x, y)| ((x - mx).powi(2) + (y - my).powi(2)).sqrt())
        .sum::<f64>()
        / n;
    if !d.is_finite() || d <= 1e-12 {
        return None;
    }
    let k = std::f64::consts::SQRT_2 / d;
    Some([[k, 0.0, -k * mx], [0.0, k, -k * my], [0.0, 0.0, 1.0]])
}

fn apply(t: &Mat3, x: f64, y: f64) -> [f64; 3] {
    std::array::from_fn(|r| t[r][0] * x + t[r][1] * y + t[r][2])
}

fn mul(a: &Mat3, b: &Mat3) -> Mat3 {
    std::array::from_fn(|r| std::array::from_fn(|c| (0..3).map(|k| a[r][k] * b[k][c]).sum()))
}

fn transpose(a: &Mat3) -> Mat3 {
    std::array::from_fn(|r| std::array::from_fn(|c| a[c][r]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use mesa_eval::synthetic::{two_view_set, TwoViewParams};

    fn analytic_f(set: &mesa_eval::synthetic::TwoViewSet) -> Mat3 {
        // F = K1⁻ᵀ [t]× R K0⁻¹.
        let e = set.cam1_from_cam0.essential();
        let k0i = set.k0.matrix().inverse().unwrap();
        let k1i = set.k1.matrix().inverse().unwrap();
        let f = k1i.transpose().mul(&e).mul(&k0i);
        let n = f.frobenius();
        f.0.map(|r| r.map(|x| x / n))
    }

    #[test]
    fn eight_point_recovers_the_analytic_fundamental_matrix() {
        let set = two_view_set(3, &TwoViewParams::default());
        let f = fundamental_8pt(&set.matches).unwrap();
        let g = analytic_f(&set);
        // Equal up to sign.
        let sign = if (0..9)
            .map(|i| f[i / 3][i % 3] * g[i / 3][i % 3])
            .sum::<f64>()
            < 0.0
        {
            -1.0
        } else {
            1.0
        };
        let diff: f64 = (0..9)
            .map(|i| (f[i / 3][i % 3] - sign * g[i / 3][i % 3]).abs())
            .fold(0.0, f64::max);
        assert!(diff < 1e-4, "max |F − F_gt| = {diff}");
        // Exact points have (near) zero Sampson distance.
        let worst = set
            .matches
            .iter()
            .map(|m| sampson_px(&f, m))
            .fold(0.0, f64::max);
        assert!(worst < 1e-2, "worst Sampson {worst}");
        assert!(fundamental_8pt(&set.matches[..7]).is_none());
    }

    #[test]
    fn ransac_separates_outliers() {
        let p = TwoViewParams {
            num_matches: 300,
            outlier_ratio: 0.4,
            noise_px: 0.5,
            ..TwoViewParams::default()
        };
        let set = two_view_set(8, &p);
        let (_, inl) = ransac_fundamental(&set.matches, 2.0, 1000, 1).unwrap();
        let agree = inl
            .iter()
            .zip(&set.is_inlier)
            .filter(|(a, b)| a == b)
            .count();
        assert!(
            agree as f64 > 0.95 * set.matches.len() as f64,
            "{agree}/{}",
            set.matches.len()
        );
        // Deterministic for a seed.
        let again = ransac_fundamental(&set.matches, 2.0, 1000, 1).unwrap().1;
        assert_eq!(inl, again);
    }

    #[test]
    fn egam_rejects_a_wrong_area_on_a_two_view_scene() {
        use crate::egam::{egam, AreaVerdict, EgamConfig};
        let p = TwoViewParams {
            num_matches: 240,
            noise_px: 0.5,
            ..TwoViewParams::default()
        };
        let set = two_view_set(5, &p);
        // Three true areas of 80 matches each, one wrong area: image-1 points of another area
        // shifted by 150 px (a consistent 2-D motion, but the wrong place).
        let good: Vec<&[Correspondence]> = set.matches.chunks(80).collect();
        let wrong: Vec<Correspondence> = set.matches[..60]
            .iter()
            .map(|m| Correspondence {
                x1: m.x1 + 150.0,
                y1: m.y1 - 40.0,
                ..*m
            })
            .collect();
        let mut areas = good.clone();
        areas.insert(1, &wrong);
        let r = egam(&areas, &[], 1.0, true, &EgamConfig::default());
        use AreaVerdict::*;
        assert_eq!(r.verdicts, vec![Kept, Rejected, Kept, Kept]);
        // Too few matches and no other area: nothing to judge by.
        let r = egam(
            &[&set.matches[..10]],
            &[],
            1.0,
            true,
            &EgamConfig::default(),
        );
        assert_eq!(r.verdicts, vec![Unjudged]);
        assert_eq!(r.matches.len(), 10);
    }
}
