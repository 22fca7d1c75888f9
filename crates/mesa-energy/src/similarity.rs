//! Similarities for tests and benchmarks (no network): [`BoxOverlapSimilarity`] scores from a
//! known box warp, [`HashSimilarity`] is a deterministic random adversary.

use mesa_core::{AreaImageRef, AreaSimilarity, BoxF, CoreError};

/// Scores a pair by the IoU of the image-0 box warped into image 1's graph frame with the
/// image-1 box: a ground-truth similarity when the warp is the true one.
pub struct BoxOverlapSimilarity {
    warp: Box<dyn Fn(BoxF) -> BoxF + Send>,
    calls: usize,
    pairs: usize,
}

impl BoxOverlapSimilarity {
    /// With a warp `graph-frame 0 → graph-frame 1`.
    pub fn new(warp: impl Fn(BoxF) -> BoxF + Send + 'static) -> Self {
        Self {
            warp: Box::new(warp),
            calls: 0,
            pairs: 0,
        }
    }

    /// With a per-axis affine warp (`graph1_from_graph0`).
    pub fn from_affine(graph1_from_graph0: mesa_core::Affine2) -> Self {
        Self::new(move |b| graph1_from_graph0.apply_box(&b))
    }

    /// `score` calls so far.
    pub fn calls(&self) -> usize {
        self.calls
    }

    /// Pairs scored so far.
    pub fn pairs(&self) -> usize {
        self.pairs
    }

    /// The score of one pair.
    pub fn score_one(&self, box0_in_graph: BoxF, box1_in_graph: BoxF) -> f32 {
        (self.warp)(box0_in_graph).iou(&box1_in_graph)
    }
}

impl AreaSimilarity for BoxOverlapSimilarity {
    fn name(&self) -> &str {
        "box-overlap"
    }
    fn score(&mut self, pairs: &[(AreaImageRef, AreaImageRef)]) -> Result<Vec<f32>, CoreError> {
        self.calls += 1;
        self.pairs += pairs.len();
        Ok(pairs
            .iter()
            .map(|(a, b)| self.score_one(a.box_in_graph, b.box_in_graph))
            .collect())
    }
}

/// A deterministic pseudo-random similarity in [0, 1): a hash of `(seed, node0, node1)`.
/// Scores are independent of the query order and the batching.
#[derive(Debug, Clone)]
pub struct HashSimilarity {
    /// The seed.
    pub seed: u64,
    /// Scores are `hash^power` (a power > 1 makes low scores, and so pruning, more common).
    pub power: f32,
}

impl HashSimilarity {
    /// Uniform scores from `seed`.
    pub fn new(seed: u64) -> Self {
        Self { seed, power: 1.0 }
    }

    /// The score of nodes `(node0, node1)`.
    pub fn score_nodes(&self, node0: usize, node1: usize) -> f32 {
        // splitmix64 of the combined key.
        let mut z = self
            .seed
            .wrapping_add((node0 as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15))
            .wrapping_add((node1 as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F));
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        let u = (z >> 40) as f32 / (1u64 << 24) as f32;
        u.powf(self.power)
    }
}

impl AreaSimilarity for HashSimilarity {
    fn name(&self) -> &str {
        "hash"
    }
    fn score(&mut self, pairs: &[(AreaImageRef, AreaImageRef)]) -> Result<Vec<f32>, CoreError> {
        Ok(pairs
            .iter()
            .map(|(a, b)| self.score_nodes(a.node, b.node))
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_overlap_is_one_for_the_warped_box() {
        let warp = mesa_core::Affine2::new(0.5, 0.5, 10.0, 20.0);
        let s = BoxOverlapSimilarity::from_affine(warp);
        let b0 = BoxF::new(0.0, 0.0, 100.0, 100.0);
        assert!((s.score_one(b0, BoxF::new(10.0, 20.0, 60.0, 70.0)) - 1.0).abs() < 1e-6);
        assert!((s.score_one(b0, BoxF::new(35.0, 20.0, 85.0, 70.0)) - 1.0 / 3.0).abs() < 1e-6);
    }

    #[test]
    fn hash_is_deterministic_and_spread() {
        let h = HashSimilarity::new(3);
        let v: Vec<f32> = (0..1000).map(|i| h.score_nodes(i, i * 7 + 1)).collect();
        assert!(v.iter().all(|x| (0.0..1.0).contains(x)));
        let mean = v.iter().sum::<f32>() / v.len() as f32;
        assert!((mean - 0.5).abs() < 0.05, "{mean}");
        assert_eq!(
            h.score_nodes(5, 9),
            HashSimilarity::new(3).score_nodes(5, 9)
        );
        assert_ne!(h.score_nodes(5, 9), h.score_nodes(9, 5));
    }
}
