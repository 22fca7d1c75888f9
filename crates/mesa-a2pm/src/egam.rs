//! EGAM, geometric area matching (MESA's A2PM with the geometry area matcher of SGAM, Zhang et
//! al. 2023, Sec. 3.3; docs/a2pm.md): wrong area matches are found from the epipolar geometry of
//! the point matches inside them, and whole-image matches are collected where they agree with the
//! geometry of the right ones.
//!
//! 1. **Per area**: a fundamental matrix `F_i` by RANSAC on the area's matches (image frames,
//!    Sampson distance < `f_threshold_px`, local optimisation on the inliers). An area with at
//!    least `min_area_matches` matches and inliers is *judged*; its *self distance* `d_i` is the
//!    mean squared Sampson distance of its inliers under `F_i`.
//! 2. **Reference geometry**: the candidates are a RANSAC F of the pooled inliers of all judged
//!    areas and every `F_i`; each is scored by the median squared Sampson distance of the pooled
//!    inliers, and the best is the reference. (The authors keep each area whose own `F_i` gives a
//!    *mean* over the pooled inliers below `α·mean(d)`; a single wrong area then inflates every
//!    mean and rejects the right areas with it, and a small or near-planar area's `F_i` is
//!    ill-conditioned away from its region, which rejects right areas too (seen on rendered
//!    scenes). The median and the best-conditioned reference keep the idea — every area is
//!    judged by the geometry of the other areas' inliers — without either failure.)
//! 3. **Rejection**: an area is kept when the median squared Sampson distance under the
//!    reference of its inliers (judged areas) or of all its matches (areas too sparse for an F of
//!    their own) is ≤ `α · mean(d)` (α = 3.5, the reference's value); an area whose own `F_i` is
//!    the reference is kept. (The authors drop sparse areas unseen; with a sparse matcher on
//!    wide pairs — LighterGlue finds 10–20 matches in many crops — that dropped most areas.)
//! 4. **Collection**: one F is fitted to the kept areas' inliers; the matches of kept sparse
//!    areas and the whole-image matches within `collect_threshold_px` (Sampson distance) of it
//!    join the kept areas' inliers. (The authors' bound, 2 × the mean squared distance of the
//!    fit's inliers, kept 12 of 217 whole-image matches on a wide ScanNet pair.)
//!
//! Without any judged area nothing is judged: every area match passes, and the whole-image
//! matches join when the caller would have collected them without EGAM.

use mesa_core::Correspondence;
use serde::{Deserialize, Serialize};

use crate::geometric::{ransac_fundamental, sampson_px, Mat3};

/// Settings of [`egam`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EgamConfig {
    /// Rejection factor α on the mean self distance (the reference: 3.5).
    pub alpha: f64,
    /// An area needs this many matches (and RANSAC inliers) for an F of its own; sparser areas
    /// are judged by the reference geometry alone.
    pub min_area_matches: usize,
    /// RANSAC threshold on the Sampson distance in pixels of a 640×480 image (the reference's
    /// F fit: 1 px in its 640×480 evaluation frame); scaled by the images' size
    /// ([`threshold_scale`]) so that EGAM judges a pair the same at any resolution.
    pub f_threshold_px: f64,
    /// Whole-image matches (and the matches of kept areas too sparse for a geometry of their
    /// own) within this Sampson distance of the kept areas' common F are collected, pixels of a
    /// 640×480 image (scaled as `f_threshold_px`).
    pub collect_threshold_px: f64,
    /// RANSAC iterations per fit (8-point samples).
    pub iterations: usize,
    /// Seed of the deterministic sampler.
    pub seed: u64,
}

/// The default rejection factor α (the reference's 3.5).
pub const DEFAULT_ALPHA: f64 = 3.5;

impl Default for EgamConfig {
    fn default() -> Self {
        Self {
            alpha: DEFAULT_ALPHA,
            min_area_matches: 20,
            f_threshold_px: 1.0,
            collect_threshold_px: 3.0,
            iterations: 1000,
            seed: 0,
        }
    }
}

/// The verdict on one area.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AreaVerdict {
    /// Consistent with the reference geometry: its inliers are kept.
    Kept,
    /// Inconsistent: a wrong area match, its matches dropped.
    Rejected,
    /// Not judged: no area had enough matches for a geometry (every match then passes), or the
    /// area has no finite match.
    Unjudged,
}

/// Result of [`egam`].
#[derive(Debug, Clone)]
pub struct EgamResult {
    /// Per input area.
    pub verdicts: Vec<AreaVerdict>,
    /// Index of the area whose geometry was the reference (`None` when it was the pooled fit
    /// or no area was judged).
    pub reference_area: Option<usize>,
    /// Mean self distance `mean(d_i)` over the judged areas, px².
    pub mean_self_distance_px2: Option<f64>,
    /// Whole-image matches collected.
    pub collected: usize,
    /// The kept areas' inliers, then the collected whole-image matches (image frames).
    pub matches: Vec<Correspondence>,
}

/// One judged area: its F, inliers and self distance.
struct AreaFit {
    f: Mat3,
    inliers: Vec<Correspondence>,
    self_distance: f64,
}

fn sq(f: &Mat3, m: &Correspondence) -> f64 {
    let d = sampson_px(f, m);
    d * d
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::INFINITY;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f64::total_cmp);
    *m
}

/// The diagonal of the frame [`EgamConfig::f_threshold_px`] is given in (640×480).
pub const REFERENCE_DIAGONAL_PX: f64 = 800.0;

/// Scale of the pixel thresholds for images of sizes `size0`, `size1`: their mean diagonal
/// over [`REFERENCE_DIAGONAL_PX`].
pub fn threshold_scale(size0: mesa_core::Size, size1: mesa_core::Size) -> f64 {
    let diag = |s: mesa_core::Size| (s.width as f64).hypot(s.height as f64);
    let scale = (diag(size0) + diag(size1)) / (2.0 * REFERENCE_DIAGONAL_PX);
    if scale.is_finite() && scale > 0.0 {
        scale
    } else {
        1.0
    }
}

fn fit_area(matches: &[Correspondence], threshold_px: f64, config: &EgamConfig) -> Option<AreaFit> {
    let finite: Vec<Correspondence> = matches
        .iter()
        .filter(|c| c.x0.is_finite() && c.y0.is_finite() && c.x1.is_finite() && c.y1.is_finite())
        .copied()
        .collect();
    if finite.len() < config.min_area_matches.max(8) {
        return None;
    }
    let (f, inl) = ransac_fundamental(&finite, threshold_px, config.iterations, config.seed)?;
    let inliers: Vec<Correspondence> = finite
        .iter()
        .zip(&inl)
        .filter(|(_, &k)| k)
        .map(|(c, _)| *c)
        .collect();
    if inliers.len() < config.min_area_matches.max(8) {
        return None;
    }
    let self_distance = inliers.iter().map(|m| sq(&f, m)).sum::<f64>() / inliers.len() as f64;
    self_distance.is_finite().then_some(AreaFit {
        f,
        inliers,
        self_distance,
    })
}

/// EGAM over `areas` (each area's matches, image frames) and the whole-image matches `global`
/// (see the module docs); `threshold_scale` multiplies the pixel thresholds (see
/// [`threshold_scale`]; 1 for 640×480 images). When no area can be judged, the whole-image
/// matches join unfiltered only if `collect_unjudged` (A2PM: the areas cover less than the
/// global-collection threshold, as without EGAM).
pub fn egam(
    areas: &[&[Correspondence]],
    global: &[Correspondence],
    threshold_scale: f64,
    collect_unjudged: bool,
    config: &EgamConfig,
) -> EgamResult {
    let _span = tracing::info_span!("a2pm_egam", areas = areas.len()).entered();
    let threshold_px = config.f_threshold_px * threshold_scale;
    let fits: Vec<Option<AreaFit>> = areas
        .iter()
        .map(|a| fit_area(a, threshold_px, config))
        .collect();
    let judged: Vec<usize> = (0..fits.len()).filter(|&i| fits[i].is_some()).collect();
    let mut verdicts = vec![AreaVerdict::Unjudged; areas.len()];
    if judged.is_empty() {
        // No area has enough matches for a geometry: nothing to judge by, everything passes
        // (the whole-image matches only when `collect_unjudged`, as without EGAM).
        let extra: &[Correspondence] = if collect_unjudged { global } else { &[] };
        let matches: Vec<Correspondence> = areas
            .iter()
            .flat_map(|a| a.iter().copied())
            .chain(extra.iter().copied())
            .collect();
        return EgamResult {
            verdicts,
            reference_area: None,
            mean_self_distance_px2: None,
            collected: extra.len(),
            matches,
        };
    }
    let fit = |i: usize| fits[i].as_ref();
    let mean_self = judged
        .iter()
        .filter_map(|&i| fit(i))
        .map(|a| a.self_distance)
        .sum::<f64>()
        / judged.len() as f64;
    let pooled: Vec<&Correspondence> = judged
        .iter()
        .filter_map(|&i| fit(i))
        .flat_map(|a| a.inliers.iter())
        .collect();
    // Reference: of the geometries fitted to the pooled inliers and to each judged area, the
    // one that best explains every judged area's inliers (lowest median squared distance).
    let pooled_owned: Vec<Correspondence> = pooled.iter().map(|m| **m).collect();
    let pooled_fit =
        ransac_fundamental(&pooled_owned, threshold_px, config.iterations, config.seed)
            .map(|(f, _)| f);
    let score = |f: &Mat3| median(pooled.iter().map(|m| sq(f, m)).collect());
    let mut reference: Option<(Option<usize>, Mat3, f64)> = None;
    let candidates = pooled_fit.map(|f| (None, f)).into_iter().chain(
        judged
            .iter()
            .filter_map(|&i| fit(i).map(|a| (Some(i), a.f))),
    );
    for (area, f) in candidates {
        let s = score(&f);
        if reference.as_ref().is_none_or(|(_, _, best)| s < *best) {
            reference = Some((area, f, s));
        }
    }
    let Some((reference_area, f_ref, _)) = reference else {
        // Unreachable with a judged area (its own F is a candidate); keep everything.
        return EgamResult {
            verdicts,
            reference_area: None,
            mean_self_distance_px2: Some(mean_self),
            collected: 0,
            matches: areas.iter().flat_map(|a| a.iter().copied()).collect(),
        };
    };
    let limit = config.alpha * mean_self;
    // Judged areas keep their own inliers; areas with too few matches for a geometry of their
    // own are judged by the reference alone and keep their matches near it.
    let mut kept: Vec<Correspondence> = Vec::new();
    let mut sparse_kept: Vec<usize> = Vec::new();
    for (i, area) in areas.iter().enumerate() {
        // A judged area is judged by its own inliers, a sparse one by all its matches.
        let own: &[Correspondence] = fit(i).map_or(area, |a| a.inliers.as_slice());
        let finite: Vec<f64> = own
            .iter()
            .map(|m| sq(&f_ref, m))
            .filter(|d| d.is_finite())
            .collect();
        if finite.is_empty() {
            continue;
        }
        let consistency = median(finite);
        let keep = Some(i) == reference_area || consistency <= limit;
        verdicts[i] = if keep {
            AreaVerdict::Kept
        } else {
            AreaVerdict::Rejected
        };
        tracing::debug!(area = i, consistency, limit, verdict = ?verdicts[i], "egam");
        match (keep, fit(i)) {
            (true, Some(a)) => kept.extend_from_slice(&a.inliers),
            (true, None) => sparse_kept.push(i),
            (false, _) => {}
        }
    }
    // The common geometry of the kept areas: sparse areas' matches and whole-image matches are
    // collected within `collect_threshold_px` of it.
    let common = ransac_fundamental(&kept, threshold_px, config.iterations, config.seed)
        .map_or(f_ref, |(f, _)| f);
    let bound = config.collect_threshold_px * threshold_scale;
    let near = |m: &Correspondence| sampson_px(&common, m) <= bound;
    let mut matches = kept;
    for &i in &sparse_kept {
        matches.extend(areas[i].iter().filter(|m| near(m)).copied());
    }
    let before = matches.len();
    matches.extend(global.iter().filter(|m| near(m)).copied());
    let collected = matches.len() - before;
    EgamResult {
        verdicts,
        reference_area,
        mean_self_distance_px2: Some(mean_self),
        collected,
        matches,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Matches of 3-D points in a box region seen by two cameras (f = 500, 640×480, baseline
    /// along x), with `noise_px` uniform noise.
    fn area_matches(
        centre: (f64, f64, f64),
        n: usize,
        noise_px: f64,
        seed: u64,
    ) -> Vec<Correspondence> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (cx, cy, cz) = centre;
        // Camera 1: rotated 10° about y, moved 0.5 along x.
        let (s, c) = (0.1745f64.sin(), 0.1745f64.cos());
        (0..n)
            .map(|_| {
                let x = cx + rng.random_range(-0.5..0.5);
                let y = cy + rng.random_range(-0.5..0.5);
                let z = cz + rng.random_range(-0.5..0.5);
                let (x1, y1, z1) = (c * x + s * z - 0.5, y, -s * x + c * z);
                let mut noise = || rng.random_range(-noise_px..noise_px) as f32;
                Correspondence {
                    x0: (500.0 * x / z + 320.0) as f32 + noise(),
                    y0: (500.0 * y / z + 240.0) as f32 + noise(),
                    x1: (500.0 * x1 / z1 + 320.0) as f32 + noise(),
                    y1: (500.0 * y1 / z1 + 240.0) as f32 + noise(),
                    score: 1.0,
                }
            })
            .collect()
    }

    /// A wrong area match: the points of one region matched to a shifted other region.
    fn wrong_area(n: usize, seed: u64) -> Vec<Correspondence> {
        area_matches((-1.0, 0.8, 5.0), n, 0.3, seed)
            .into_iter()
            .map(|mut c| {
                c.x1 += 140.0;
                c.y1 -= 90.0;
                c
            })
            .collect()
    }

    #[test]
    fn a_wrong_area_is_rejected_and_right_ones_kept() {
        let a = area_matches((-1.0, -0.5, 5.0), 120, 0.3, 1);
        let b = area_matches((1.0, 0.5, 6.0), 150, 0.3, 2);
        let c = area_matches((0.0, 0.0, 4.0), 100, 0.3, 3);
        let w = wrong_area(130, 4);
        let few = area_matches((0.5, 0.5, 5.0), 10, 0.3, 5);
        let global = [
            area_matches((0.0, 0.0, 5.0), 200, 0.3, 6),
            wrong_area(50, 7),
        ]
        .concat();
        let areas: Vec<&[Correspondence]> = vec![&a, &w, &b, &few, &c];
        let r = egam(&areas, &global, 1.0, true, &EgamConfig::default());
        assert_eq!(
            r.verdicts,
            vec![
                AreaVerdict::Kept,
                AreaVerdict::Rejected,
                AreaVerdict::Kept,
                AreaVerdict::Kept,
                AreaVerdict::Kept
            ]
        );
        // Most of the 200 right whole-image matches collected, few of the 50 wrong ones.
        assert!(r.collected >= 150 && r.collected <= 215, "{}", r.collected);
        let wrong_in = r.matches.iter().filter(|m| (m.x1 - m.x0) > 100.0).count();
        assert!(wrong_in <= 5, "{wrong_in}");
    }

    #[test]
    fn without_judged_areas_every_match_passes() {
        let global = area_matches((0.0, 0.0, 5.0), 50, 0.3, 8);
        let few = area_matches((0.5, 0.5, 5.0), 5, 0.3, 9);
        let r = egam(&[&few], &global, 1.0, true, &EgamConfig::default());
        assert_eq!(r.verdicts, vec![AreaVerdict::Unjudged]);
        assert_eq!(r.matches.len(), 55);
        assert_eq!(r.reference_area, None);
        // Without the caller's say-so the unchecked whole-image matches stay out.
        let r = egam(&[&few], &global, 1.0, false, &EgamConfig::default());
        assert_eq!(r.matches.len(), 5);
        assert_eq!(r.collected, 0);
    }

    #[test]
    fn sparse_areas_are_judged_by_the_reference() {
        let a = area_matches((-1.0, -0.5, 5.0), 120, 0.3, 12);
        let b = area_matches((1.0, 0.5, 6.0), 150, 0.3, 13);
        let sparse_right = area_matches((0.0, 0.0, 4.0), 12, 0.3, 14);
        let sparse_wrong = wrong_area(12, 15);
        let areas: Vec<&[Correspondence]> = vec![&a, &sparse_right, &b, &sparse_wrong];
        let r = egam(&areas, &[], 1.0, true, &EgamConfig::default());
        use AreaVerdict::*;
        assert_eq!(r.verdicts, vec![Kept, Kept, Kept, Rejected]);
        // The sparse right area's matches are collected.
        let from_sparse = r
            .matches
            .iter()
            .filter(|m| sparse_right.iter().any(|s| s.x0 == m.x0 && s.y0 == m.y0))
            .count();
        assert!(from_sparse >= 10, "{from_sparse}");
    }

    #[test]
    fn thresholds_scale_with_the_image_diagonal() {
        use mesa_core::Size;
        assert!((threshold_scale(Size::new(640, 480), Size::new(640, 480)) - 1.0).abs() < 1e-12);
        let s = threshold_scale(Size::new(1296, 968), Size::new(1296, 968));
        assert!((s - 2.0225).abs() < 1e-3, "{s}");
    }

    #[test]
    fn nan_matches_are_ignored_and_results_are_deterministic() {
        let mut a = area_matches((-1.0, -0.5, 5.0), 80, 0.3, 10);
        a[3].x0 = f32::NAN;
        let b = area_matches((1.0, 0.5, 6.0), 80, 0.3, 11);
        let areas: Vec<&[Correspondence]> = vec![&a, &b];
        let r1 = egam(&areas, &[], 1.0, true, &EgamConfig::default());
        let r2 = egam(&areas, &[], 1.0, true, &EgamConfig::default());
        assert_eq!(r1.verdicts, vec![AreaVerdict::Kept, AreaVerdict::Kept]);
        assert!(r1.matches.iter().all(|m| m.x0.is_finite()));
        assert_eq!(r1.matches.len(), r2.matches.len());
        assert_eq!(r1.collected, 0);
    }
}
