//! The log double-softmax assignment with matchability, and match filtering (kornia's
//! `sigmoid_log_double_softmax` and `filter_matches`).

use tch::{Kind, Tensor};

use crate::LightGlueError;

/// The `(B, M, N)` block of the log assignment: `log_softmax` of `sim` over rows plus over
/// columns plus `log σ(z0_i) + log σ(z1_j)` (kornia adds them in this order).
///
/// `sim` is `(B, M, N)`, `z0` `(B, M, 1)`, `z1` `(B, N, 1)`.
pub fn log_double_softmax_block(
    sim: &Tensor,
    z0: &Tensor,
    z1: &Tensor,
) -> Result<Tensor, LightGlueError> {
    check_logits(sim, z0, z1)?;
    let certainties = z0
        .f_log_sigmoid()?
        .f_add(&z1.f_log_sigmoid()?.f_transpose(1, 2)?)?;
    let scores0 = sim.f_log_softmax(2, None::<Kind>)?;
    let scores1 = sim
        .f_transpose(-1, -2)?
        .f_contiguous()?
        .f_log_softmax(2, None::<Kind>)?
        .f_transpose(-1, -2)?;
    Ok(scores0.f_add(&scores1)?.f_add(&certainties)?)
}

/// kornia's `sigmoid_log_double_softmax`: the full `(B, M + 1, N + 1)` log assignment, with
/// [`log_double_softmax_block`] in the `M × N` block, `log σ(−z0)` in the last column,
/// `log σ(−z1)` in the last row and 0 in the corner.
pub fn sigmoid_log_double_softmax(
    sim: &Tensor,
    z0: &Tensor,
    z1: &Tensor,
) -> Result<Tensor, LightGlueError> {
    let block = log_double_softmax_block(sim, z0, z1)?;
    let s = sim.size();
    let (b, m, n) = (s[0], s[1], s[2]);
    let scores = Tensor::f_zeros([b, m + 1, n + 1], (sim.kind(), sim.device()))?;
    scores
        .f_narrow(1, 0, m)?
        .f_narrow(2, 0, n)?
        .f_copy_(&block)?;
    scores
        .f_narrow(1, 0, m)?
        .f_select(2, n)?
        .f_copy_(&z0.f_squeeze_dim(-1)?.f_neg()?.f_log_sigmoid()?)?;
    scores
        .f_select(1, m)?
        .f_narrow(1, 0, n)?
        .f_copy_(&z1.f_squeeze_dim(-1)?.f_neg()?.f_log_sigmoid()?)?;
    Ok(scores)
}

fn check_logits(sim: &Tensor, z0: &Tensor, z1: &Tensor) -> Result<(), LightGlueError> {
    let (s, a, b) = (sim.size(), z0.size(), z1.size());
    let ok = s.len() == 3
        && a.len() == 3
        && b.len() == 3
        && a[0] == s[0]
        && b[0] == s[0]
        && a[1] == s[1]
        && b[1] == s[2]
        && a[2] == 1
        && b[2] == 1;
    if ok {
        Ok(())
    } else {
        Err(LightGlueError::Input(format!(
            "log assignment needs sim (B, M, N), z0 (B, M, 1), z1 (B, N, 1); got {s:?}, {a:?}, {b:?}"
        )))
    }
}

/// Matches of a log-assignment block (kornia's `filter_matches` on `scores[:, :-1, :-1]`).
#[derive(Debug)]
pub struct Filtered {
    /// `(B, M)` i64: the match in image 1 of each point of image 0, or −1.
    pub matches0: Tensor,
    /// `(B, N)` i64: the match in image 0 of each point of image 1, or −1.
    pub matches1: Tensor,
    /// `(B, M)`: `exp` of the row maximum where it is mutual, else 0 (also below the threshold,
    /// as in kornia).
    pub scores0: Tensor,
    /// `(B, N)`: the same seen from image 1.
    pub scores1: Tensor,
}

/// Mutual best matches of a `(B, M, N)` log-assignment block with `exp(score) > threshold`.
///
/// For every row i, j = argmax; the pair is kept when i is also the argmax of column j and
/// `exp(block[i, j]) > threshold`. Ties go to the first maximum (libtorch's `max`).
pub fn filter_matches(block: &Tensor, threshold: f64) -> Result<Filtered, LightGlueError> {
    let s = block.size();
    if s.len() != 3 || s[1] == 0 || s[2] == 0 {
        return Err(LightGlueError::Input(format!(
            "filter_matches needs a non-empty (B, M, N) block, got {s:?}"
        )));
    }
    let device = block.device();
    let (max0, m0) = block.f_max_dim(2, false)?;
    let (_, m1) = block.f_max_dim(1, false)?;
    let indices0 = Tensor::f_arange(s[1], (Kind::Int64, device))?.f_unsqueeze(0)?;
    let indices1 = Tensor::f_arange(s[2], (Kind::Int64, device))?.f_unsqueeze(0)?;
    let mutual0 = indices0.f_eq_tensor(&m1.f_gather(1, &m0, false)?)?;
    let mutual1 = indices1.f_eq_tensor(&m0.f_gather(1, &m1, false)?)?;
    let max0_exp = max0.f_exp()?;
    let zero = Tensor::f_zeros([], (max0_exp.kind(), device))?;
    let scores0 = max0_exp.f_where_self(&mutual0, &zero)?;
    let scores1 = scores0
        .f_gather(1, &m1, false)?
        .f_where_self(&mutual1, &zero)?;
    let valid0 = mutual0.f_logical_and(&scores0.f_gt(threshold)?)?;
    let valid1 = mutual1.f_logical_and(&valid0.f_gather(1, &m1, false)?)?;
    let none = Tensor::f_full([], -1, (Kind::Int64, device))?;
    Ok(Filtered {
        matches0: m0.f_where_self(&valid0, &none)?,
        matches1: m1.f_where_self(&valid1, &none)?,
        scores0,
        scores1,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    fn t(rows: &[&[f32]]) -> Tensor {
        let (m, n) = (rows.len() as i64, rows[0].len() as i64);
        let flat: Vec<f32> = rows.iter().flat_map(|r| r.iter().copied()).collect();
        Tensor::from_slice(&flat).reshape([1, m, n])
    }

    fn log_sigmoid(x: f64) -> f64 {
        -(1.0 + (-x).exp()).ln()
    }

    #[test]
    fn log_double_softmax_equals_brute_force() {
        let sim_rows: [&[f32]; 3] = [
            &[0.5, -1.0, 2.0, 0.1],
            &[1.5, 0.3, -0.7, 0.0],
            &[-2.0, 0.8, 0.4, 3.0],
        ];
        let sim = t(&sim_rows);
        let z0v = [0.3f32, -1.2, 2.5];
        let z1v = [-0.4f32, 0.9, 0.0, 1.7];
        let z0 = Tensor::from_slice(&z0v).reshape([1, 3, 1]);
        let z1 = Tensor::from_slice(&z1v).reshape([1, 4, 1]);
        let full = sigmoid_log_double_softmax(&sim, &z0, &z1).unwrap();
        assert_eq!(full.size(), [1, 4, 5]);
        let got = Vec::<f32>::try_from(full.reshape([-1])).unwrap();
        let s = |i: usize, j: usize| sim_rows[i][j] as f64;
        for i in 0..4 {
            for j in 0..5 {
                let want = match (i, j) {
                    (3, 4) => 0.0,
                    (i, 4) => log_sigmoid(-z0v[i] as f64),
                    (3, j) => log_sigmoid(-z1v[j] as f64),
                    (i, j) => {
                        let row: f64 = (0..4).map(|k| s(i, k).exp()).sum();
                        let col: f64 = (0..3).map(|k| s(k, j).exp()).sum();
                        (s(i, j) - row.ln())
                            + (s(i, j) - col.ln())
                            + log_sigmoid(z0v[i] as f64)
                            + log_sigmoid(z1v[j] as f64)
                    }
                };
                let g = got[i * 5 + j] as f64;
                assert!((g - want).abs() < 1e-5, "({i}, {j}): {g} vs {want}");
            }
        }
        // The block alone equals the full matrix's M × N part.
        let block = log_double_softmax_block(&sim, &z0, &z1).unwrap();
        let diff = (block - full.narrow(1, 0, 3).narrow(2, 0, 4)).abs().max();
        assert_eq!(diff.double_value(&[]), 0.0);
    }

    #[test]
    fn log_assignment_rejects_mismatched_shapes() {
        let sim = Tensor::zeros([1, 3, 4], (Kind::Float, Device::Cpu));
        let z0 = Tensor::zeros([1, 3, 1], (Kind::Float, Device::Cpu));
        let z1 = Tensor::zeros([1, 5, 1], (Kind::Float, Device::Cpu));
        assert!(matches!(
            sigmoid_log_double_softmax(&sim, &z0, &z1),
            Err(LightGlueError::Input(_))
        ));
    }

    #[test]
    fn filter_keeps_mutual_best_above_threshold() {
        let l = |p: f32| p.ln();
        // Row 0 ↔ col 1 mutual (0.8); row 1's best is col 1 too (not mutual); row 2 ↔ col 3
        // mutual but 0.05 ≤ threshold; row 3 ↔ col 0 mutual (0.5).
        let block = t(&[
            &[l(0.01), l(0.8), l(0.02), l(0.01)],
            &[l(0.02), l(0.6), l(0.01), l(0.01)],
            &[l(0.01), l(0.01), l(0.01), l(0.05)],
            &[l(0.5), l(0.01), l(0.2), l(0.01)],
        ]);
        let f = filter_matches(&block, 0.1).unwrap();
        let m0 = Vec::<i64>::try_from(f.matches0.reshape([-1])).unwrap();
        let m1 = Vec::<i64>::try_from(f.matches1.reshape([-1])).unwrap();
        assert_eq!(m0, [1, -1, -1, 0]);
        assert_eq!(m1, [3, 0, -1, -1]);
        let s0 = Vec::<f32>::try_from(f.scores0.reshape([-1])).unwrap();
        // Mutual pairs keep their score even below the threshold (kornia's mscores0).
        let want = [0.8, 0.0, 0.05, 0.5];
        for (a, b) in s0.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{s0:?}");
        }
        let s1 = Vec::<f32>::try_from(f.scores1.reshape([-1])).unwrap();
        let want = [0.5, 0.8, 0.0, 0.05];
        for (a, b) in s1.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{s1:?}");
        }
        // A threshold above every score keeps nothing.
        let f = filter_matches(&block, 0.9).unwrap();
        assert!(Vec::<i64>::try_from(f.matches0.reshape([-1]))
            .unwrap()
            .iter()
            .all(|&m| m == -1));
        assert!(
            filter_matches(&Tensor::zeros([1, 0, 3], (Kind::Float, Device::Cpu)), 0.1).is_err()
        );
    }
}
