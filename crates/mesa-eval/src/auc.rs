//! Pose AUC exactly as SuperGlue's `pose_auc`.
//!
//! Errors (degrees, per pair: `max(R_err, t_err)`) are sorted; recall_i = i/N; the point (0, 0)
//! is prepended; for each threshold t the recall curve is integrated by the trapezoid rule over
//! the errors below t (`searchsorted(errors, t)`, side left, so an error equal to t is excluded),
//! extended flat to t, and divided by t.

use serde::{Deserialize, Serialize};

/// AUC at 5°, 10° and 20°, as fractions in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseAuc {
    /// AUC@5°.
    pub auc5: f64,
    /// AUC@10°.
    pub auc10: f64,
    /// AUC@20°.
    pub auc20: f64,
}

impl PoseAuc {
    /// AUC@5/10/20 of the per-pair errors (degrees); NaN errors count as 180°.
    pub fn from_errors(errors_deg: &[f64]) -> PoseAuc {
        let a = pose_auc(errors_deg, &[5.0, 10.0, 20.0]);
        PoseAuc {
            auc5: a[0],
            auc10: a[1],
            auc20: a[2],
        }
    }
    /// The three values in percent.
    pub fn percent(&self) -> [f64; 3] {
        [self.auc5 * 100.0, self.auc10 * 100.0, self.auc20 * 100.0]
    }
}

/// SuperGlue's `pose_auc(errors, thresholds)`: one AUC in [0, 1] per threshold (degrees).
/// An empty error list gives 0 for every threshold; NaN errors count as 180°.
pub fn pose_auc(errors_deg: &[f64], thresholds_deg: &[f64]) -> Vec<f64> {
    let n = errors_deg.len();
    if n == 0 {
        return vec![0.0; thresholds_deg.len()];
    }
    let mut errors: Vec<f64> = errors_deg
        .iter()
        .map(|&e| if e.is_nan() { 180.0 } else { e })
        .collect();
    errors.sort_by(f64::total_cmp);
    let mut e = Vec::with_capacity(n + 1);
    let mut r = Vec::with_capacity(n + 1);
    e.push(0.0);
    r.push(0.0);
    for (i, &err) in errors.iter().enumerate() {
        e.push(err);
        r.push((i + 1) as f64 / n as f64);
    }
    thresholds_deg
        .iter()
        .map(|&t| {
            // searchsorted, side = left: first index with e[i] >= t
            let last = e.partition_point(|&v| v < t);
            let mut xs: Vec<f64> = e[..last].to_vec();
            let mut ys: Vec<f64> = r[..last].to_vec();
            xs.push(t);
            ys.push(if last == 0 { r[0] } else { r[last - 1] });
            let area: f64 = xs
                .windows(2)
                .zip(ys.windows(2))
                .map(|(x, y)| (x[1] - x[0]) * (y[0] + y[1]) / 2.0)
                .sum();
            area / t
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn hand_computed_cases() {
        // One pair, error 0: recall jumps to 1 at 0 → AUC 1 at every threshold.
        let a = PoseAuc::from_errors(&[0.0]);
        assert!(close(a.auc5, 1.0) && close(a.auc20, 1.0));
        // One pair, error 2.5°: points (0,0), (2.5, 1), then flat to t.
        // AUC@5 = (2.5·0.5 + 2.5·1)/5 = 0.75; AUC@10 = (1.25 + 7.5)/10 = 0.875; AUC@20 = (1.25+17.5)/20.
        let a = PoseAuc::from_errors(&[2.5]);
        assert!(close(a.auc5, 0.75) && close(a.auc10, 0.875) && close(a.auc20, 18.75 / 20.0));
        // Two pairs, errors 1 and 30: points (0,0), (1, 0.5), (30, 1).
        // AUC@5 = (1·0.25 + 4·0.5)/5 = 0.45; AUC@20 = (0.25 + 19·0.5)/20 = 0.4875.
        let a = PoseAuc::from_errors(&[30.0, 1.0]);
        assert!(close(a.auc5, 0.45) && close(a.auc20, 0.4875));
        // Errors all ≥ threshold: 0.
        assert!(close(PoseAuc::from_errors(&[5.0, 7.0]).auc5, 0.0));
        // Error exactly at the threshold is excluded (searchsorted left): [5.0] at t=10 includes it.
        let a = PoseAuc::from_errors(&[5.0]);
        assert!(close(a.auc10, (5.0 * 0.5 + 5.0 * 1.0) / 10.0));
        // Four pairs 1, 2, 3, 4: points (0,0),(1,.25),(2,.5),(3,.75),(4,1) → area to 4 is 2, then +1.
        let a = PoseAuc::from_errors(&[4.0, 2.0, 3.0, 1.0]);
        assert!(close(a.auc5, 3.0 / 5.0));
        // NaN counts as a failure.
        let a = PoseAuc::from_errors(&[f64::NAN, 0.0]);
        assert!(close(a.auc5, 0.5));
        assert_eq!(pose_auc(&[], &[5.0]), vec![0.0]);
    }

    #[test]
    fn matches_brute_force_integral_of_the_step_recall() {
        // With recall linearly interpolated between sorted errors, the AUC equals the mean over
        // a fine grid of the interpolated recall — a brute-force check on random data.
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..20 {
            let n = rng.random_range(1..30);
            let errs: Vec<f64> = (0..n).map(|_| rng.random_range(0.0..25.0)).collect();
            let mut s = errs.clone();
            s.sort_by(f64::total_cmp);
            let t = 10.0;
            let recall_at = |x: f64| -> f64 {
                // piecewise linear through (0,0), (s_i, (i+1)/n); flat after the last point below t
                let mut px = 0.0;
                let mut py = 0.0;
                for (i, &e) in s.iter().enumerate() {
                    if e >= t {
                        break;
                    }
                    let y = (i + 1) as f64 / n as f64;
                    if x <= e {
                        return if e > px {
                            py + (y - py) * (x - px) / (e - px)
                        } else {
                            y
                        };
                    }
                    px = e;
                    py = y;
                }
                py
            };
            let m = 200_000;
            let brute: f64 = (0..m)
                .map(|k| recall_at((k as f64 + 0.5) * t / m as f64))
                .sum::<f64>()
                / m as f64;
            let ours = pose_auc(&errs, &[t])[0];
            assert!((brute - ours).abs() < 1e-4, "{brute} vs {ours}");
        }
    }
}
