//! The Area MRF solve with a persistency pre-pass.
//!
//! A Potts node whose unary preference exceeds the total weight of its pair terms,
//! `|U_i(1) − U_i(0)| > Σ_j w_ij`, takes its preferred label in **every** minimiser (flipping it
//! always lowers the energy). Such nodes are fixed first; their pair terms become unaries of
//! their free neighbours, and only the free nodes go to the graph cut. Since the minimisers of
//! the reduced problem are exactly the minimisers of the full one restricted to the free nodes,
//! the cut's tie rule (the largest label-1 set) is preserved. With calibrated similarities (most
//! scores near 0, λ = 0.1) almost every node is fixed.

use mesa_graphcut::BinaryMrf;

use crate::EnergyError;

/// Reusable buffers for [`solve_potts`].
#[derive(Default)]
pub(crate) struct AmrfSolver {
    mrf: Option<BinaryMrf<f32>>,
    sum_w: Vec<f32>,
    fixed: Vec<Option<bool>>,
    free_index: Vec<u32>,
    free_nodes: Vec<u32>,
    reduced: Vec<[f32; 2]>,
    labels: Vec<bool>,
}

impl AmrfSolver {
    /// Minimises `Σ U_i(x_i) + Σ w_ij [x_i ≠ x_j]` (`unary[i] = [U_i(0), U_i(1)]`, `w ≥ 0`) and
    /// writes the labelling into `out` (the cut's largest-label-1 minimiser).
    pub fn solve_potts(
        &mut self,
        unary: &[[f32; 2]],
        pairs: &[(u32, u32, f32)],
        out: &mut Vec<bool>,
    ) -> Result<(), EnergyError> {
        let n = unary.len();
        self.sum_w.clear();
        self.sum_w.resize(n, 0.0);
        for &(a, b, w) in pairs {
            self.sum_w[a as usize] += w;
            self.sum_w[b as usize] += w;
        }
        self.fixed.clear();
        self.fixed
            .extend(unary.iter().zip(&self.sum_w).map(|(u, &sw)| {
                let d = u[1] - u[0];
                if d > sw {
                    Some(false)
                } else if -d > sw {
                    Some(true)
                } else {
                    None
                }
            }));
        self.free_index.clear();
        self.free_index.resize(n, u32::MAX);
        self.free_nodes.clear();
        self.reduced.clear();
        for (i, f) in self.fixed.iter().enumerate() {
            if f.is_none() {
                self.free_index[i] = self.free_nodes.len() as u32;
                self.free_nodes.push(i as u32);
                self.reduced.push(unary[i]);
            }
        }
        out.clear();
        out.extend(self.fixed.iter().map(|f| f.unwrap_or(false)));
        if self.free_nodes.is_empty() {
            return Ok(());
        }
        // Pairs to fixed neighbours become unaries: w·[x ≠ f] costs w for label !f.
        let mrf = self.mrf.get_or_insert_with(|| BinaryMrf::new(0));
        mrf.reset(self.free_nodes.len());
        for &(a, b, w) in pairs {
            let (fa, fb) = (self.fixed[a as usize], self.fixed[b as usize]);
            match (fa, fb) {
                (None, None) => mrf.add_potts(
                    self.free_index[a as usize] as usize,
                    self.free_index[b as usize] as usize,
                    w,
                )?,
                (None, Some(f)) => {
                    self.reduced[self.free_index[a as usize] as usize][!f as usize] += w
                }
                (Some(f), None) => {
                    self.reduced[self.free_index[b as usize] as usize][!f as usize] += w
                }
                (Some(_), Some(_)) => {}
            }
        }
        for (k, u) in self.reduced.iter().enumerate() {
            mrf.set_unary(k, u[0], u[1])?;
        }
        mrf.solve_into(&mut self.labels);
        for (k, &i) in self.free_nodes.iter().enumerate() {
            out[i as usize] = self.labels[k];
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn energy(unary: &[[f32; 2]], pairs: &[(u32, u32, f32)], x: &[bool]) -> f32 {
        let mut e: f32 = unary.iter().zip(x).map(|(u, &l)| u[l as usize]).sum();
        for &(a, b, w) in pairs {
            if x[a as usize] != x[b as usize] {
                e += w;
            }
        }
        e
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]
        /// Same labelling as the plain cut, and minimal against exhaustive search. Values on a
        /// 1/64 grid keep all sums exact in f32, so ties are real ties.
        #[test]
        fn reduction_is_exact(n in 1usize..11, seed_u in prop::collection::vec(0u32..=64, 22),
                              edges in prop::collection::vec((0u32..11, 0u32..11, 0u32..=16), 0..30)) {
            let unary: Vec<[f32; 2]> = (0..n).map(|i| {
                let s = seed_u[i] as f32 / 64.0;
                [s, 1.0 - s]
            }).collect();
            let pairs: Vec<(u32, u32, f32)> = edges.iter()
                .filter(|(a, b, _)| (*a as usize) < n && (*b as usize) < n && a != b)
                .map(|&(a, b, w)| (a, b, w as f32 / 64.0)).collect();
            let mut solver = AmrfSolver::default();
            let mut got = Vec::new();
            solver.solve_potts(&unary, &pairs, &mut got).unwrap();
            let mut plain = BinaryMrf::<f32>::new(n);
            for (i, u) in unary.iter().enumerate() { plain.set_unary(i, u[0], u[1]).unwrap(); }
            for &(a, b, w) in &pairs { plain.add_potts(a as usize, b as usize, w).unwrap(); }
            let want = plain.solve().labels;
            prop_assert_eq!(&got, &want);
            let best = (0u32..1 << n).map(|m| {
                let x: Vec<bool> = (0..n).map(|i| m >> i & 1 == 1).collect();
                energy(&unary, &pairs, &x)
            }).fold(f32::INFINITY, f32::min);
            prop_assert_eq!(energy(&unary, &pairs, &got), best);
        }
    }
}
