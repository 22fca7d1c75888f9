//! Area similarity from sparse point matches between the two whole images (training-free).
//!
//! A learned sparse matcher (LighterGlue on XFeat keypoints) keeps finding correct matches where
//! two views are 30–90° apart, long after mutual-nearest-neighbour patch matches have vanished.
//! One matcher pass per image pair gives a set of matches `(p⁰ᵢ, p¹ᵢ, wᵢ)` in the graph frame;
//! an area pair `(a, b)` is then scored by how much of the match mass that touches either area
//! links the two:
//!
//! ```text
//! m_ab = Σ wᵢ [p⁰ᵢ ∈ a ∧ p¹ᵢ ∈ b]      m_a = Σ wᵢ [p⁰ᵢ ∈ a]      m_b = Σ wᵢ [p¹ᵢ ∈ b]
//! σ⁰ = m_ab / (m_a + κ)                 σ¹ = m_ab / (m_b + κ)      Sim = √(σ⁰ · σ¹)
//! ```
//!
//! σ⁰ is the share of a's matched points that land in b (the paper's activity of a, measured on
//! points instead of patches), σ¹ the same for b; their geometric mean is 1 only when the two
//! areas exchange all their matches, so a small area inside a large one scores low in both directions,
//! which the Area MRF needs (paper §3.2, unary `|x − S|`). `κ` (a pseudo-count, in units of match
//! weight) keeps an area with one or two matches from scoring 1 on no evidence. An area no match
//! touches scores 0, so the ABN can prune it.

use mesa_core::{AreaImageRef, AreaSimilarity, BoxF, CoreError};
use serde::{Deserialize, Serialize};

use crate::{Calibration, SimilarityError};

/// Point matches between the two graph-frame images of a pair.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointMatchEvidence {
    /// Match start, image 0 graph-frame pixels (pixel i covers [i, i+1)).
    pub xy0: Vec<[f32; 2]>,
    /// Match end, image 1 graph-frame pixels.
    pub xy1: Vec<[f32; 2]>,
    /// Weight of each match (the matcher's confidence, in [0, 1]).
    pub weight: Vec<f32>,
}

impl PointMatchEvidence {
    /// Evidence from parallel lists; errors when their lengths differ or a value is not finite.
    pub fn new(
        xy0: Vec<[f32; 2]>,
        xy1: Vec<[f32; 2]>,
        weight: Vec<f32>,
    ) -> Result<Self, SimilarityError> {
        if xy0.len() != xy1.len() || xy0.len() != weight.len() {
            return Err(SimilarityError::BadParameter {
                name: "point matches",
                message: format!(
                    "{} starts, {} ends and {} weights",
                    xy0.len(),
                    xy1.len(),
                    weight.len()
                ),
            });
        }
        let finite = |p: &[f32; 2]| p[0].is_finite() && p[1].is_finite();
        if let Some(i) = (0..xy0.len()).find(|&i| {
            !finite(&xy0[i]) || !finite(&xy1[i]) || !weight[i].is_finite() || weight[i] < 0.0
        }) {
            return Err(SimilarityError::BadParameter {
                name: "point matches",
                message: format!("match {i} has a non-finite coordinate or a negative weight"),
            });
        }
        Ok(Self { xy0, xy1, weight })
    }

    /// Number of matches.
    pub fn len(&self) -> usize {
        self.xy0.len()
    }

    /// Whether there are no matches.
    pub fn is_empty(&self) -> bool {
        self.xy0.is_empty()
    }

    /// `(m_ab, m_a, m_b)`: match weight between the boxes, from `box0`, into `box1`.
    pub fn masses(&self, box0: &BoxF, box1: &BoxF) -> (f32, f32, f32) {
        let (mut ab, mut a, mut b) = (0.0f32, 0.0f32, 0.0f32);
        for ((p0, p1), &w) in self.xy0.iter().zip(&self.xy1).zip(&self.weight) {
            let in0 = inside(box0, p0);
            let in1 = inside(box1, p1);
            if in0 {
                a += w;
            }
            if in1 {
                b += w;
            }
            if in0 && in1 {
                ab += w;
            }
        }
        (ab, a, b)
    }

    /// Raw match-share similarity `(√(σ⁰·σ¹), σ⁰, σ¹)` of an area pair with pseudo-count
    /// `kappa`.
    pub fn match_share(&self, box0: &BoxF, box1: &BoxF, kappa: f32) -> (f32, f32, f32) {
        let (ab, a, b) = self.masses(box0, box1);
        if ab <= 0.0 {
            return (0.0, 0.0, 0.0);
        }
        let s0 = (ab / (a + kappa)).min(1.0);
        let s1 = (ab / (b + kappa)).min(1.0);
        ((s0 * s1).sqrt(), s0, s1)
    }
}

#[inline]
fn inside(b: &BoxF, p: &[f32; 2]) -> bool {
    p[0] >= b.x0 && p[0] < b.x1 && p[1] >= b.y0 && p[1] < b.y1
}

/// Settings of [`MatchShareSimilarity`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MatchShareConfig {
    /// Pseudo-count κ added to each side's match mass (in match-weight units).
    pub kappa: f32,
    /// Raw → calibrated map.
    pub calibration: Calibration,
}

/// Default [`MatchShareConfig::kappa`]: one full-confidence match.
pub const DEFAULT_MATCH_SHARE_KAPPA: f32 = 1.0;

impl Default for MatchShareConfig {
    fn default() -> Self {
        Self {
            kappa: DEFAULT_MATCH_SHARE_KAPPA,
            calibration: Calibration::Identity,
        }
    }
}

impl MatchShareConfig {
    /// Checks the values (κ finite and ≥ 0).
    pub fn validate(&self) -> Result<(), SimilarityError> {
        if !(self.kappa.is_finite() && self.kappa >= 0.0) {
            return Err(SimilarityError::BadParameter {
                name: "kappa",
                message: format!("{} is not a finite number ≥ 0", self.kappa),
            });
        }
        Ok(())
    }
}

/// Training-free area similarity from whole-image point matches (see the module docs).
pub struct MatchShareSimilarity {
    evidence: PointMatchEvidence,
    config: MatchShareConfig,
    name: String,
}

impl MatchShareSimilarity {
    /// Scores areas of one image pair from its point matches; `name` is reported by
    /// [`AreaSimilarity::name`] (e.g. `lighterglue`).
    pub fn new(
        evidence: PointMatchEvidence,
        config: MatchShareConfig,
        name: impl Into<String>,
    ) -> Result<Self, SimilarityError> {
        config.validate()?;
        Ok(Self {
            evidence,
            config,
            name: name.into(),
        })
    }

    /// The evidence the scores come from.
    pub fn evidence(&self) -> &PointMatchEvidence {
        &self.evidence
    }

    /// Raw (uncalibrated) scores.
    pub fn raw_scores(&self, pairs: &[(AreaImageRef, AreaImageRef)]) -> Vec<f32> {
        pairs
            .iter()
            .map(|(a, b)| {
                self.evidence
                    .match_share(&a.box_in_graph, &b.box_in_graph, self.config.kappa)
                    .0
            })
            .collect()
    }
}

impl AreaSimilarity for MatchShareSimilarity {
    fn name(&self) -> &str {
        &self.name
    }
    fn score(&mut self, pairs: &[(AreaImageRef, AreaImageRef)]) -> Result<Vec<f32>, CoreError> {
        let _span = tracing::info_span!("similarity_match_share", pairs = pairs.len()).entered();
        let raw = self.raw_scores(pairs);
        Ok(self.config.calibration.apply(&raw))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mesa_core::ImageSide;

    fn area(side: ImageSide, node: usize, b: BoxF) -> AreaImageRef {
        AreaImageRef {
            side,
            node,
            box_in_graph: b,
        }
    }

    /// A grid of matches under a known translation: image 1 = image 0 shifted by (+100, +50).
    fn translated_grid() -> PointMatchEvidence {
        let mut xy0 = Vec::new();
        let mut xy1 = Vec::new();
        for y in 0..10 {
            for x in 0..10 {
                let p = [10.0 + 20.0 * x as f32, 10.0 + 20.0 * y as f32];
                xy0.push(p);
                xy1.push([p[0] + 100.0, p[1] + 50.0]);
            }
        }
        let n = xy0.len();
        PointMatchEvidence::new(xy0, xy1, vec![1.0; n]).unwrap()
    }

    #[test]
    fn masses_match_brute_force_counts() {
        let ev = translated_grid();
        let b0 = BoxF::new(0.0, 0.0, 60.0, 60.0); // 3×3 points
        let b1 = BoxF::new(100.0, 50.0, 140.0, 200.0); // x ∈ {110, 130}: 2 columns × 7 rows
        let (ab, a, b) = ev.masses(&b0, &b1);
        let mut brute = (0, 0, 0);
        for (p0, p1) in ev.xy0.iter().zip(&ev.xy1) {
            let i0 = p0[0] >= 0.0 && p0[0] < 60.0 && p0[1] >= 0.0 && p0[1] < 60.0;
            let i1 = p1[0] >= 100.0 && p1[0] < 140.0 && p1[1] >= 50.0 && p1[1] < 200.0;
            brute.0 += (i0 && i1) as i32;
            brute.1 += i0 as i32;
            brute.2 += i1 as i32;
        }
        assert_eq!((ab, a, b), (brute.0 as f32, brute.1 as f32, brute.2 as f32));
        assert_eq!((a, b), (9.0, 14.0));
        assert_eq!(ab, 6.0);
    }

    #[test]
    fn the_true_counterpart_scores_highest() {
        let ev = translated_grid();
        let a = BoxF::new(0.0, 0.0, 100.0, 100.0);
        let same = BoxF::new(100.0, 50.0, 200.0, 150.0);
        let larger = BoxF::new(100.0, 50.0, 300.0, 250.0);
        let smaller = BoxF::new(100.0, 50.0, 150.0, 100.0);
        let elsewhere = BoxF::new(200.0, 150.0, 300.0, 250.0);
        let s = |b: &BoxF| ev.match_share(&a, b, 0.0).0;
        assert!((s(&same) - 1.0).abs() < 1e-6);
        // A target 4× the size that contains the counterpart: σ⁰ = 1, σ¹ = 1/4.
        assert!((s(&larger) - 0.5).abs() < 1e-6, "{}", s(&larger));
        // A target a quarter the size inside it: 2×2 of a's 5×5 points, σ⁰ = 4/25, σ¹ = 1.
        assert!((s(&smaller) - 0.4).abs() < 1e-6, "{}", s(&smaller));
        assert_eq!(s(&elsewhere), 0.0);
    }

    #[test]
    fn kappa_damps_areas_with_few_matches() {
        let ev = PointMatchEvidence::new(vec![[5.0, 5.0]], vec![[5.0, 5.0]], vec![1.0]).unwrap();
        let b = BoxF::new(0.0, 0.0, 10.0, 10.0);
        assert_eq!(ev.match_share(&b, &b, 0.0).0, 1.0);
        let damped = ev.match_share(&b, &b, 2.0).0;
        assert!((damped - 1.0 / 3.0).abs() < 1e-6, "{damped}");
    }

    #[test]
    fn backend_scores_pairs_in_order_and_handles_no_matches() {
        let ev = translated_grid();
        let mut sim =
            MatchShareSimilarity::new(ev, MatchShareConfig::default(), "lighterglue").unwrap();
        let a = area(ImageSide::First, 0, BoxF::new(0.0, 0.0, 100.0, 100.0));
        let t = area(ImageSide::Second, 0, BoxF::new(100.0, 50.0, 200.0, 150.0));
        let f = area(ImageSide::Second, 1, BoxF::new(200.0, 150.0, 300.0, 250.0));
        let s = sim.score(&[(a, t), (a, f)]).unwrap();
        assert_eq!(s.len(), 2);
        assert!(s[0] > 0.8 && s[1] == 0.0, "{s:?}");
        assert_eq!(sim.name(), "lighterglue");

        let mut empty = MatchShareSimilarity::new(
            PointMatchEvidence::default(),
            MatchShareConfig::default(),
            "lighterglue",
        )
        .unwrap();
        assert_eq!(empty.score(&[(a, t)]).unwrap(), vec![0.0]);
    }

    #[test]
    fn bad_evidence_and_config_are_errors() {
        assert!(PointMatchEvidence::new(vec![[0.0, 0.0]], vec![], vec![1.0]).is_err());
        assert!(
            PointMatchEvidence::new(vec![[f32::NAN, 0.0]], vec![[0.0, 0.0]], vec![1.0]).is_err()
        );
        assert!(PointMatchEvidence::new(vec![[0.0, 0.0]], vec![[0.0, 0.0]], vec![-1.0]).is_err());
        let bad = MatchShareConfig {
            kappa: f32::NAN,
            ..MatchShareConfig::default()
        };
        assert!(
            MatchShareSimilarity::new(PointMatchEvidence::default(), bad, "lighterglue").is_err()
        );
    }
}
