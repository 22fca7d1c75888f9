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
//!
//! (A box-agreement factor and counting only the matches on the masks' pixels were measured
//! and rejected; `docs/results/` holds the figures.)

use std::collections::HashMap;

use mesa_core::{AreaImageRef, AreaSimilarity, BoxF, CoreError, Correspondence, ImageSide};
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

    /// Evidence from a matcher's correspondences (graph frame): each match counts once, or
    /// with `weighted` by its score clamped to [0, 1]. Errors as [`Self::new`].
    pub fn from_correspondences(
        matches: &[Correspondence],
        weighted: bool,
    ) -> Result<Self, SimilarityError> {
        Self::new(
            matches.iter().map(|c| [c.x0, c.y0]).collect(),
            matches.iter().map(|c| [c.x1, c.y1]).collect(),
            matches
                .iter()
                .map(|c| {
                    if weighted {
                        c.score.clamp(0.0, 1.0)
                    } else {
                        1.0
                    }
                })
                .collect(),
        )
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
        let (a, b) = (
            self.in_box(ImageSide::First, box0),
            self.in_box(ImageSide::Second, box1),
        );
        (
            self.weight_of(&a.and(&b)),
            self.weight_of(&a),
            self.weight_of(&b),
        )
    }

    /// Total weight of the matches in `set`.
    pub fn weight_of(&self, set: &MatchSet) -> f32 {
        set.iter().map(|i| self.weight[i]).sum()
    }

    /// The match points in image `side`: the starts in image 0, the ends in image 1.
    fn points(&self, side: ImageSide) -> &[[f32; 2]] {
        match side {
            ImageSide::First => &self.xy0,
            ImageSide::Second => &self.xy1,
        }
    }

    /// The matches whose point in image `side` lies inside `b` (graph frame of that image).
    pub fn in_box(&self, side: ImageSide, b: &BoxF) -> MatchSet {
        let points = self.points(side);
        MatchSet::from_fn(points.len(), |i| inside(b, &points[i]))
    }

    /// Per-patch point-match channels of an area pair, the input of a head with
    /// [`crate::HeadConfig::point_evidence`]: each box is cut into `grid × grid` cells
    /// (row-major, the layout of the shared-map descriptors); for side 0, `w_all` is the weight
    /// of the matches that start in a cell and `w_in` that of those among them that end in
    /// `box1`; the cell's channels are `[1 − e^(−w_all), w_in / w_all (0 without matches),
    /// 1 − e^(−w_in)]`. Side 1 likewise, with the matches that end in a cell of `box1` and
    /// start in `box0`. Returns `grid² × POINT_EVIDENCE_DIM` values per side.
    pub fn patch_channels(&self, box0: &BoxF, box1: &BoxF, grid: usize) -> [Vec<f32>; 2] {
        let side = |own: &[[f32; 2]], other: &[[f32; 2]], b_own: &BoxF, b_other: &BoxF| {
            let mut all = vec![0f32; grid * grid];
            let mut linked = vec![0f32; grid * grid];
            for (i, p) in own.iter().enumerate() {
                if let Some(cell) = grid_cell(b_own, p, grid) {
                    all[cell] += self.weight[i];
                    if inside(b_other, &other[i]) {
                        linked[cell] += self.weight[i];
                    }
                }
            }
            let mut out = Vec::with_capacity(grid * grid * POINT_EVIDENCE_DIM);
            for (a, l) in all.into_iter().zip(linked) {
                let share = if a > 0.0 { (l / a).min(1.0) } else { 0.0 };
                out.extend([1.0 - (-a).exp(), share, 1.0 - (-l).exp()]);
            }
            out
        };
        [
            side(&self.xy0, &self.xy1, box0, box1),
            side(&self.xy1, &self.xy0, box1, box0),
        ]
    }

    /// Raw match-share similarity `(Sim, σ⁰, σ¹)` of an area pair with pseudo-count `kappa` (see
    /// the module docs).
    pub fn match_share(&self, box0: &BoxF, box1: &BoxF, kappa: f32) -> (f32, f32, f32) {
        let (a, b) = (
            self.in_box(ImageSide::First, box0),
            self.in_box(ImageSide::Second, box1),
        );
        self.share_of_sets(&a, &b, kappa)
    }

    /// [`Self::match_share`] for the matches `a` that start in area a and `b` that end in area b.
    pub fn share_of_sets(&self, a: &MatchSet, b: &MatchSet, kappa: f32) -> (f32, f32, f32) {
        let ab = self.weight_of(&a.and(b));
        if ab <= 0.0 {
            return (0.0, 0.0, 0.0);
        }
        let s0 = (ab / (self.weight_of(a) + kappa)).min(1.0);
        let s1 = (ab / (self.weight_of(b) + kappa)).min(1.0);
        ((s0 * s1).sqrt(), s0, s1)
    }
}

/// A set of indices below a fixed length (one bit each).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct MatchSet {
    words: Vec<u64>,
}

impl MatchSet {
    /// The indices `i < n` for which `f(i)` holds.
    pub fn from_fn(n: usize, mut f: impl FnMut(usize) -> bool) -> Self {
        let mut words = vec![0u64; n.div_ceil(64)];
        for i in 0..n {
            if f(i) {
                words[i / 64] |= 1 << (i % 64);
            }
        }
        Self { words }
    }

    /// The indices in both sets.
    pub fn and(&self, other: &Self) -> Self {
        Self {
            words: self
                .words
                .iter()
                .zip(&other.words)
                .map(|(a, b)| a & b)
                .collect(),
        }
    }

    /// Number of indices in the set.
    pub fn len(&self) -> usize {
        self.words.iter().map(|w| w.count_ones() as usize).sum()
    }

    /// Whether the set is empty.
    pub fn is_empty(&self) -> bool {
        self.words.iter().all(|&w| w == 0)
    }

    /// The indices, ascending.
    pub fn iter(&self) -> impl Iterator<Item = usize> + '_ {
        self.words.iter().enumerate().flat_map(|(k, &w)| {
            let mut w = w;
            std::iter::from_fn(move || {
                if w == 0 {
                    return None;
                }
                let bit = w.trailing_zeros() as usize;
                w &= w - 1;
                Some(k * 64 + bit)
            })
        })
    }
}

#[inline]
fn inside(b: &BoxF, p: &[f32; 2]) -> bool {
    p[0] >= b.x0 && p[0] < b.x1 && p[1] >= b.y0 && p[1] < b.y1
}

/// Channels per patch of [`PointMatchEvidence::patch_channels`].
pub const POINT_EVIDENCE_DIM: usize = 3;

/// Row-major index of the `grid × grid` cell of `b` that holds `p`; `None` outside `b`.
fn grid_cell(b: &BoxF, p: &[f32; 2], grid: usize) -> Option<usize> {
    if !inside(b, p) || grid == 0 {
        return None;
    }
    let cell = |v: f32, lo: f32, len: f32| {
        let c = ((v - lo) / len * grid as f32).floor();
        (c.max(0.0) as usize).min(grid - 1)
    };
    Some(cell(p[1], b.y0, b.height()) * grid + cell(p[0], b.x0, b.width()))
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
    /// Per image: node id → the matches whose point in that image lies in the area's box,
    /// computed once per node.
    members: [HashMap<usize, MatchSet>; 2],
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
            members: [HashMap::new(), HashMap::new()],
        })
    }

    /// The evidence the scores come from.
    pub fn evidence(&self) -> &PointMatchEvidence {
        &self.evidence
    }

    /// Raw (uncalibrated) scores.
    pub fn raw_scores(&mut self, pairs: &[(AreaImageRef, AreaImageRef)]) -> Vec<f32> {
        for (a, b) in pairs {
            for r in [a, b] {
                let evidence = &self.evidence;
                self.members[side_index(r.side)]
                    .entry(r.node)
                    .or_insert_with(|| evidence.in_box(r.side, &r.box_in_graph));
            }
        }
        pairs
            .iter()
            .map(|(a, b)| {
                let set = |r: &AreaImageRef| &self.members[side_index(r.side)][&r.node];
                self.evidence
                    .share_of_sets(set(a), set(b), self.config.kappa)
                    .0
            })
            .collect()
    }
}

fn side_index(side: ImageSide) -> usize {
    match side {
        ImageSide::First => 0,
        ImageSide::Second => 1,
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

    /// Correspondences become starts, ends and unit (or clamped-score) weights; a NaN is refused.
    #[test]
    fn evidence_from_correspondences_keeps_points_and_weights() {
        let c = |x0: f32, score: f32| Correspondence {
            x0,
            y0: 2.0,
            x1: x0 + 10.0,
            y1: 3.0,
            score,
        };
        let m = [c(1.0, 0.5), c(4.0, 1.7)];
        let unit = PointMatchEvidence::from_correspondences(&m, false).unwrap();
        assert_eq!(unit.xy0, vec![[1.0, 2.0], [4.0, 2.0]]);
        assert_eq!(unit.xy1, vec![[11.0, 3.0], [14.0, 3.0]]);
        assert_eq!(unit.weight, vec![1.0, 1.0]);
        let weighted = PointMatchEvidence::from_correspondences(&m, true).unwrap();
        assert_eq!(weighted.weight, vec![0.5, 1.0]);
        let e = PointMatchEvidence::from_correspondences(&[c(f32::NAN, 1.0)], false).unwrap_err();
        assert!(e.to_string().contains("non-finite"), "{e}");
    }

    /// The channels equal a count over every match and every cell done by hand.
    #[test]
    fn patch_channels_count_each_match_in_its_cell() {
        let box0 = BoxF::new(0.0, 0.0, 40.0, 20.0);
        let box1 = BoxF::new(100.0, 100.0, 120.0, 140.0);
        // (start, end, weight): two in cell (0, 0) of box0, one linking; one in cell (1, 3);
        // one outside box0 ending in box1.
        let ev = PointMatchEvidence::new(
            vec![[1.0, 1.0], [9.0, 4.0], [35.0, 15.0], [50.0, 5.0]],
            vec![[101.0, 139.0], [10.0, 10.0], [119.0, 101.0], [110.0, 120.0]],
            vec![1.0, 0.5, 2.0, 1.0],
        )
        .unwrap();
        let [c0, c1] = ev.patch_channels(&box0, &box1, 4);
        assert_eq!(c0.len(), 16 * POINT_EVIDENCE_DIM);
        assert_eq!(c1.len(), 16 * POINT_EVIDENCE_DIM);
        let at = |c: &[f32], cell: usize| c[cell * 3..cell * 3 + 3].to_vec();
        let soft = |w: f32| 1.0 - (-w).exp();
        let close = |a: Vec<f32>, b: [f32; 3]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6);
        // Side 0: cell (row 0, col 0) holds weights 1.0 (linking) and 0.5; cell (row 3,
        // col 3) holds the linking weight 2.0 (x 35 of 40 → col 3, y 15 of 20 → row 3).
        assert!(close(at(&c0, 0), [soft(1.5), 1.0 / 1.5, soft(1.0)]));
        assert!(close(at(&c0, 15), [soft(2.0), 1.0, soft(2.0)]));
        let used0 = [0usize, 15];
        for cell in (0..16).filter(|c| !used0.contains(c)) {
            assert!(close(at(&c0, cell), [0.0; 3]), "cell {cell}");
        }
        // Side 1: match 0 ends at (101, 139) → col 0, row 3 (cell 12); match 2 at (119, 101)
        // → col 3, row 0 (cell 3); match 3 ends in box1 at (110, 120) → col 2, row 2 (cell
        // 10) but starts outside box0.
        assert!(close(at(&c1, 12), [soft(1.0), 1.0, soft(1.0)]));
        assert!(close(at(&c1, 3), [soft(2.0), 1.0, soft(2.0)]));
        assert!(close(at(&c1, 10), [soft(1.0), 0.0, 0.0]));
        let used1 = [12usize, 3, 10];
        for cell in (0..16).filter(|c| !used1.contains(c)) {
            assert!(close(at(&c1, cell), [0.0; 3]), "cell {cell}");
        }
    }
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
    fn match_sets_agree_with_a_bool_vector() {
        let n = 200;
        let bits: Vec<bool> = (0..n).map(|i| (i * 7 + i / 3) % 5 < 2).collect();
        let other: Vec<bool> = (0..n).map(|i| i % 3 == 0).collect();
        let a = MatchSet::from_fn(n, |i| bits[i]);
        let b = MatchSet::from_fn(n, |i| other[i]);
        let listed: Vec<usize> = (0..n).filter(|&i| bits[i]).collect();
        assert_eq!(a.iter().collect::<Vec<_>>(), listed);
        assert_eq!(a.len(), listed.len());
        let both: Vec<usize> = (0..n).filter(|&i| bits[i] && other[i]).collect();
        assert_eq!(a.and(&b).iter().collect::<Vec<_>>(), both);
        assert!(MatchSet::from_fn(n, |_| false).is_empty());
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
