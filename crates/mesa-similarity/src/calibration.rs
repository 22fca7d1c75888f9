//! Calibration: raw backend scores → [0, 1] with a true match near 1 and a non-match near 0.
//!
//! The default is a fixed monotone map fitted once on validation pairs and stored with the model
//! card ([`Calibration::Logistic`], Platt scaling `σ(a·s + b)`). The reference's min-max
//! normalisation of the whole similarity matrix is available as [`Calibration::MinMax`]: it is
//! applied over the pairs of one `score` call, so pass the whole matrix in one call to get the
//! reference behaviour.

use serde::{Deserialize, Serialize};

/// How raw scores are mapped to calibrated scores.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Calibration {
    /// Raw scores, clamped to [0, 1].
    Identity,
    /// `σ(a·s + b)`: a fixed, monotone (for `a > 0`) map fitted on validation pairs.
    Logistic {
        /// Slope.
        a: f32,
        /// Offset.
        b: f32,
    },
    /// `(σ(a·s + b) − σ(b)) / (1 − σ(b))`, clamped to [0, 1]: the logistic map shifted so that a
    /// raw score of 0 (no evidence at all) maps to exactly 0, which lets ABN prune it (T_as).
    AnchoredLogistic {
        /// Slope.
        a: f32,
        /// Offset.
        b: f32,
    },
    /// The reference's `(s − min) / (max − min)` over the scores of one call (0 when constant).
    MinMax,
}

impl Calibration {
    /// Applies the map to a batch of raw scores (the batch matters only for [`Calibration::MinMax`]).
    pub fn apply(&self, raw: &[f32]) -> Vec<f32> {
        match *self {
            Calibration::Identity => raw.iter().map(|s| s.clamp(0.0, 1.0)).collect(),
            Calibration::Logistic { a, b } => raw.iter().map(|&s| sigmoid(a * s + b)).collect(),
            Calibration::AnchoredLogistic { a, b } => {
                let p0 = sigmoid(b);
                let span = (1.0 - p0).max(f32::MIN_POSITIVE);
                raw.iter()
                    .map(|&s| ((sigmoid(a * s + b) - p0) / span).clamp(0.0, 1.0))
                    .collect()
            }
            Calibration::MinMax => {
                let lo = raw.iter().copied().fold(f32::INFINITY, f32::min);
                let hi = raw.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                if !(hi > lo) {
                    // The reference divides by zero here (NaN); we return zeros instead.
                    return vec![0.0; raw.len()];
                }
                raw.iter().map(|s| (s - lo) / (hi - lo)).collect()
            }
        }
    }
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

impl Calibration {
    /// The raw score that maps to `value` (in (0, 1)), for the fixed monotone maps; `None` for
    /// [`Calibration::MinMax`] (it depends on the batch) and for values the map cannot reach.
    pub fn inverse(&self, value: f32) -> Option<f32> {
        if !value.is_finite() {
            return None;
        }
        match *self {
            Calibration::Identity => Some(value.clamp(0.0, 1.0)),
            Calibration::Logistic { a, b } if a != 0.0 && value > 0.0 && value < 1.0 => {
                Some(((value / (1.0 - value)).ln() - b) / a)
            }
            Calibration::AnchoredLogistic { a, b } if a != 0.0 => {
                if value <= 0.0 {
                    return Some(0.0);
                }
                let p0 = sigmoid(b);
                let p = value * (1.0 - p0) + p0;
                (p < 1.0).then(|| ((p / (1.0 - p)).ln() - b) / a)
            }
            _ => None,
        }
    }
}

/// [`fit_logistic`], returned as [`Calibration::AnchoredLogistic`] (raw 0 → 0).
pub fn fit_anchored_logistic(raw: &[f32], labels: &[bool]) -> Option<Calibration> {
    anchored(fit_logistic(raw, labels)?)
}

/// Overlap below which a pair is a clear non-match in [`fit_anchored_overlap`].
pub const OVERLAP_NON_MATCH: f32 = 0.05;
/// Overlap above which a pair is a clear match in [`fit_anchored_overlap`].
pub const OVERLAP_MATCH: f32 = 0.3;

/// Soft target of a pair with ground-truth `overlap`: 0 up to [`OVERLAP_NON_MATCH`], 1 from
/// [`OVERLAP_MATCH`], linear in between.
pub fn overlap_target(overlap: f32) -> f32 {
    ((overlap - OVERLAP_NON_MATCH) / (OVERLAP_MATCH - OVERLAP_NON_MATCH)).clamp(0.0, 1.0)
}

/// Fits an [`Calibration::AnchoredLogistic`] to **all** pairs with soft targets
/// [`overlap_target`] (class-balanced cross-entropy): partial overlaps pull the slope down, so
/// the calibrated score grades partial matches instead of snapping every weak-but-nonzero raw
/// score to 1, which a fit to the clear cases alone does when they separate perfectly. The
/// matcher's MRF unary `|x − S|` and its energy thresholds need that grading.
pub fn fit_anchored_overlap(raw: &[f32], overlap: &[f32]) -> Option<Calibration> {
    if raw.len() != overlap.len() {
        return None;
    }
    let y: Vec<f64> = overlap.iter().map(|&o| overlap_target(o) as f64).collect();
    anchored(fit_logistic_soft(raw, &y)?)
}

fn anchored(c: Calibration) -> Option<Calibration> {
    match c {
        Calibration::Logistic { a, b } => Some(Calibration::AnchoredLogistic { a, b }),
        other => Some(other),
    }
}

/// Fits `σ(a·s + b)` to binary labels by class-balanced, lightly ridge-regularised logistic
/// regression (Newton's method). Returns `None` when a class is missing.
///
/// The ridge term (`1e-4·a²`) keeps `a` finite when the classes are perfectly separable.
pub fn fit_logistic(raw: &[f32], labels: &[bool]) -> Option<Calibration> {
    if raw.len() != labels.len() {
        return None;
    }
    let y: Vec<f64> = labels.iter().map(|&l| if l { 1.0 } else { 0.0 }).collect();
    fit_logistic_soft(raw, &y)
}

/// [`fit_logistic`] with soft targets `y ∈ [0, 1]` (cross-entropy). Class balance: pairs with
/// `y ≥ 0.5` and pairs with `y < 0.5` weigh half each. `None` when either group is empty or a
/// value is not finite.
pub fn fit_logistic_soft(raw: &[f32], y: &[f64]) -> Option<Calibration> {
    if raw.len() != y.len()
        || raw.iter().any(|s| !s.is_finite())
        || y.iter().any(|v| !v.is_finite())
    {
        return None;
    }
    let n_pos = y.iter().filter(|&&v| v >= 0.5).count();
    let n_neg = y.len() - n_pos;
    if n_pos == 0 || n_neg == 0 {
        return None;
    }
    // Standardise s for conditioning, fit in the standardised space, then map back.
    let n = raw.len() as f64;
    let mean = raw.iter().map(|&s| s as f64).sum::<f64>() / n;
    let var = raw.iter().map(|&s| (s as f64 - mean).powi(2)).sum::<f64>() / n;
    let sd = var.sqrt().max(1e-9);
    let w_pos = 0.5 / n_pos as f64;
    let w_neg = 0.5 / n_neg as f64;
    let lambda = 1e-4;
    let (mut a, mut b) = (1.0f64, 0.0f64);
    for _ in 0..100 {
        let (mut ga, mut gb, mut haa, mut hab, mut hbb) = (lambda * a, 0.0, lambda, 0.0, 0.0);
        for (&s, &t) in raw.iter().zip(y) {
            let z = (s as f64 - mean) / sd;
            let p = 1.0 / (1.0 + (-(a * z + b)).exp());
            let w = if t >= 0.5 { w_pos } else { w_neg };
            ga += w * (p - t) * z;
            gb += w * (p - t);
            let h = w * p * (1.0 - p);
            haa += h * z * z;
            hab += h * z;
            hbb += h;
        }
        let det = haa * hbb - hab * hab;
        if det.abs() < 1e-300 {
            break;
        }
        let da = (hbb * ga - hab * gb) / det;
        let db = (haa * gb - hab * ga) / det;
        a -= da;
        b -= db;
        if da.abs() + db.abs() < 1e-10 {
            break;
        }
    }
    let a_raw = a / sd;
    let b_raw = b - a * mean / sd;
    Some(Calibration::Logistic {
        a: a_raw as f32,
        b: b_raw as f32,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minmax_spans_unit_interval_and_constant_gives_zeros() {
        let c = Calibration::MinMax.apply(&[0.2, 0.4, 0.3]);
        assert!(
            (c[0] - 0.0).abs() < 1e-6 && (c[1] - 1.0).abs() < 1e-6 && (c[2] - 0.5).abs() < 1e-6
        );
        assert_eq!(Calibration::MinMax.apply(&[0.3, 0.3]), vec![0.0, 0.0]);
    }

    #[test]
    fn logistic_fit_separates_small_raw_scores() {
        // Coverage-like raw scores: true ≈ 0.22, false ≈ 0.01.
        let mut raw = vec![];
        let mut lab = vec![];
        for i in 0..50 {
            raw.push(0.15 + 0.002 * i as f32);
            lab.push(true);
            raw.push(0.002 * (i % 10) as f32);
            lab.push(false);
        }
        let cal = fit_logistic(&raw, &lab).unwrap();
        let Calibration::Logistic { a, .. } = cal else {
            panic!("not logistic")
        };
        assert!(a > 0.0 && a.is_finite());
        let out = cal.apply(&raw);
        let pos: Vec<f32> = out
            .iter()
            .zip(&lab)
            .filter(|(_, &l)| l)
            .map(|(s, _)| *s)
            .collect();
        let neg: Vec<f32> = out
            .iter()
            .zip(&lab)
            .filter(|(_, &l)| !l)
            .map(|(s, _)| *s)
            .collect();
        let mp = pos.iter().sum::<f32>() / pos.len() as f32;
        let mn = neg.iter().sum::<f32>() / neg.len() as f32;
        assert!(mp > 0.9 && mn < 0.1, "{mp} {mn}");
        // Monotone.
        let o = cal.apply(&[0.0, 0.05, 0.1, 0.2]);
        assert!(o.windows(2).all(|w| w[0] <= w[1]));
    }

    #[test]
    fn logistic_fit_recovers_overlapping_classes() {
        // Labels drawn as y = [s > 0.5] with overlap noise; slope must be positive, centre near 0.5.
        let raw: Vec<f32> = (0..200).map(|i| i as f32 / 200.0).collect();
        let lab: Vec<bool> = raw
            .iter()
            .enumerate()
            .map(|(i, &s)| if i % 7 == 0 { s < 0.5 } else { s > 0.5 })
            .collect();
        let Some(Calibration::Logistic { a, b }) = fit_logistic(&raw, &lab) else {
            panic!()
        };
        let centre = -b / a;
        assert!(
            a > 0.0 && (centre - 0.5).abs() < 0.05,
            "a {a} centre {centre}"
        );
        assert!(fit_logistic(&raw, &[true; 200]).is_none());
    }

    #[test]
    fn anchored_logistic_maps_zero_to_zero_and_stays_monotone() {
        let cal = Calibration::AnchoredLogistic { a: 50.0, b: -2.0 };
        let out = cal.apply(&[0.0, 0.01, 0.05, 0.1, 0.5, 1.0]);
        assert_eq!(out[0], 0.0);
        assert!(out.windows(2).all(|w| w[0] <= w[1]), "{out:?}");
        assert!(out[5] > 0.99 && out[5] <= 1.0);
        // Equals the shifted and rescaled logistic.
        let p = |s: f32| 1.0 / (1.0 + (-(50.0 * s - 2.0)).exp());
        let want = (p(0.05) - p(0.0)) / (1.0 - p(0.0));
        assert!((out[2] - want).abs() < 1e-6);
        let fitted = fit_anchored_logistic(&[0.0, 0.01, 0.3, 0.4], &[false, false, true, true]);
        assert!(matches!(fitted, Some(Calibration::AnchoredLogistic { .. })));
    }

    #[test]
    fn overlap_fit_grades_partial_overlaps_where_the_clear_case_fit_snaps() {
        // Raw score grows with overlap; clear cases separate perfectly, partial ones lie between.
        let mut raw = vec![];
        let mut overlap = vec![];
        for i in 0..300 {
            let o = i as f32 / 300.0;
            overlap.push(o);
            raw.push(0.1 * o + 0.002 * ((i * 7919) % 13) as f32 / 13.0);
        }
        let (s, l): (Vec<f32>, Vec<bool>) = raw
            .iter()
            .zip(&overlap)
            .filter(|(_, &o)| !(OVERLAP_NON_MATCH..=OVERLAP_MATCH).contains(&o))
            .map(|(&s, &o)| (s, o > OVERLAP_MATCH))
            .unzip();
        let hard = fit_anchored_logistic(&s, &l).unwrap();
        let soft = fit_anchored_overlap(&raw, &overlap).unwrap();
        let (
            Calibration::AnchoredLogistic { a: a_hard, .. },
            Calibration::AnchoredLogistic { a: a_soft, .. },
        ) = (hard, soft)
        else {
            panic!("not anchored")
        };
        assert!(
            a_soft > 0.0 && a_soft < a_hard,
            "soft {a_soft} hard {a_hard}"
        );
        // A pair at overlap 0.15 (raw ≈ 0.015) is graded, not snapped to 0 or 1.
        let mid = soft.apply(&[0.0151])[0];
        assert!(mid > 0.15 && mid < 0.85, "mid {mid}");
        let ends = soft.apply(&[0.0, 0.1]);
        assert_eq!(ends[0], 0.0);
        assert!(ends[1] > 0.85, "{ends:?}");
        assert!(fit_anchored_overlap(&raw, &overlap[1..]).is_none());
        assert!(fit_anchored_overlap(&[f32::NAN, 0.1], &[0.0, 1.0]).is_none());
    }

    #[test]
    fn inverse_round_trips_the_fixed_maps() {
        for cal in [
            Calibration::Identity,
            Calibration::Logistic { a: 12.0, b: -3.0 },
            Calibration::AnchoredLogistic { a: 25.0, b: -2.0 },
        ] {
            for v in [0.01f32, 0.2, 0.5, 0.9] {
                let raw = cal.inverse(v).unwrap();
                let back = cal.apply(&[raw])[0];
                assert!((back - v).abs() < 1e-4, "{cal:?}: {v} -> {raw} -> {back}");
            }
        }
        assert_eq!(
            Calibration::AnchoredLogistic { a: 25.0, b: -2.0 }.inverse(0.0),
            Some(0.0)
        );
        assert_eq!(Calibration::MinMax.inverse(0.5), None);
        assert_eq!(Calibration::Identity.inverse(f32::NAN), None);
    }
}
