//! Several similarity backends scored together: the larger calibrated score wins.
//!
//! Two kinds of evidence fail in different places: dense patch matches (the learned head,
//! coverage) are precise on small viewpoint changes and vanish beyond about 30°; sparse learned
//! point matches (the LighterGlue share) survive wide baselines but are coarser on small areas.
//! Every backend is calibrated so that a true match scores near 1 and a non-match near 0, so
//! the maximum keeps each backend's confident matches: `Sim(a, b) = max_k Sim_k(a, b)`.

use mesa_core::{AreaImageRef, AreaSimilarity, CoreError};

/// The elementwise maximum of several [`AreaSimilarity`] backends (see the module docs).
pub struct MaxSimilarity {
    parts: Vec<Box<dyn AreaSimilarity>>,
    name: String,
}

impl MaxSimilarity {
    /// Scores with every backend of `parts` (at least one); `name` is what
    /// [`AreaSimilarity::name`] reports.
    pub fn new(
        parts: Vec<Box<dyn AreaSimilarity>>,
        name: impl Into<String>,
    ) -> Result<Self, CoreError> {
        if parts.is_empty() {
            return Err(CoreError::backend("combined", "no backend to combine"));
        }
        Ok(Self {
            parts,
            name: name.into(),
        })
    }
}

impl AreaSimilarity for MaxSimilarity {
    fn name(&self) -> &str {
        &self.name
    }

    fn score(&mut self, pairs: &[(AreaImageRef, AreaImageRef)]) -> Result<Vec<f32>, CoreError> {
        let mut best = vec![f32::NEG_INFINITY; pairs.len()];
        for part in &mut self.parts {
            let scores = part.score(pairs)?;
            if scores.len() != pairs.len() {
                return Err(CoreError::backend(
                    part.name(),
                    format!("{} scores for {} pairs", scores.len(), pairs.len()),
                ));
            }
            for (b, s) in best.iter_mut().zip(scores) {
                // NaN never wins: `max` returns the other operand.
                *b = b.max(s);
            }
        }
        Ok(best
            .into_iter()
            .map(|s| if s.is_finite() { s } else { 0.0 })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mesa_core::{BoxF, ImageSide};

    struct Fixed(&'static str, Vec<f32>);
    impl AreaSimilarity for Fixed {
        fn name(&self) -> &str {
            self.0
        }
        fn score(&mut self, pairs: &[(AreaImageRef, AreaImageRef)]) -> Result<Vec<f32>, CoreError> {
            Ok(self.1.iter().copied().cycle().take(pairs.len()).collect())
        }
    }

    fn pairs(n: usize) -> Vec<(AreaImageRef, AreaImageRef)> {
        let r = |side, node| AreaImageRef {
            side,
            node,
            box_in_graph: BoxF::new(0.0, 0.0, 10.0, 10.0),
        };
        (0..n)
            .map(|i| (r(ImageSide::First, i), r(ImageSide::Second, i)))
            .collect()
    }

    #[test]
    fn elementwise_maximum_and_nan_never_wins() {
        let mut s = MaxSimilarity::new(
            vec![
                Box::new(Fixed("a", vec![0.9, 0.1, f32::NAN, 0.0])),
                Box::new(Fixed("b", vec![0.2, 0.7, 0.4, f32::NAN])),
            ],
            "a+b",
        )
        .unwrap();
        assert_eq!(s.name(), "a+b");
        assert_eq!(s.score(&pairs(4)).unwrap(), vec![0.9, 0.7, 0.4, 0.0]);
    }

    #[test]
    fn empty_and_short_backends_are_errors() {
        assert!(MaxSimilarity::new(Vec::new(), "none").is_err());
        struct Short;
        impl AreaSimilarity for Short {
            fn name(&self) -> &str {
                "short"
            }
            fn score(&mut self, _: &[(AreaImageRef, AreaImageRef)]) -> Result<Vec<f32>, CoreError> {
                Ok(vec![0.5])
            }
        }
        let mut s = MaxSimilarity::new(vec![Box::new(Short)], "short").unwrap();
        assert!(s.score(&pairs(3)).is_err());
    }
}
