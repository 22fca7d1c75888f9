//! PyTorch layers the model crates share, with their weights read by state-dict name from a
//! [`WeightStore`] (shapes checked there):
//!
//! * [`Linear`]: `nn.Linear` with bias (`{prefix}.weight` `(out, in)`, `{prefix}.bias` `(out,)`);
//! * [`LayerNorm`]: `nn.LayerNorm` over the last dimension (`{prefix}.weight`, `{prefix}.bias`,
//!   eps [`LAYER_NORM_EPS`]).
//!
//! Loading fails with a [`WeightsError`]; a forward pass with libtorch's [`tch::TchError`]
//! (each model crate's error converts both).

use tch::Tensor;

use crate::{WeightStore, WeightsError};

/// Epsilon of `nn.LayerNorm` (PyTorch's default).
pub const LAYER_NORM_EPS: f64 = 1e-5;

/// `nn.Linear(in_dim, out_dim)` with bias: `y = x·Wᵀ + b` over the last dimension.
#[derive(Debug)]
pub struct Linear {
    /// `{prefix}.weight`, `(out_dim, in_dim)`.
    pub weight: Tensor,
    /// `{prefix}.bias`, `(out_dim,)`.
    pub bias: Tensor,
}

impl Linear {
    /// Reads `{prefix}.weight` `(out_dim, in_dim)` and `{prefix}.bias` `(out_dim,)`.
    pub fn load(
        w: &WeightStore,
        prefix: &str,
        in_dim: i64,
        out_dim: i64,
    ) -> Result<Self, WeightsError> {
        Ok(Self {
            weight: w.get(&format!("{prefix}.weight"), &[out_dim, in_dim])?,
            bias: w.get(&format!("{prefix}.bias"), &[out_dim])?,
        })
    }

    /// `x·Wᵀ + b` for `x` `(..., in_dim)` → `(..., out_dim)`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor, tch::TchError> {
        x.f_linear(&self.weight, Some(&self.bias))
    }
}

/// `nn.LayerNorm(dim)` over the last dimension, eps [`LAYER_NORM_EPS`].
#[derive(Debug)]
pub struct LayerNorm {
    /// `{prefix}.weight` (γ), `(dim,)`.
    pub weight: Tensor,
    /// `{prefix}.bias` (β), `(dim,)`.
    pub bias: Tensor,
    dim: i64,
}

impl LayerNorm {
    /// Reads `{prefix}.weight` and `{prefix}.bias`, both `(dim,)`.
    pub fn load(w: &WeightStore, prefix: &str, dim: i64) -> Result<Self, WeightsError> {
        Ok(Self {
            weight: w.get(&format!("{prefix}.weight"), &[dim])?,
            bias: w.get(&format!("{prefix}.bias"), &[dim])?,
            dim,
        })
    }

    /// The normalised width (the last dimension of the input).
    pub fn dim(&self) -> i64 {
        self.dim
    }

    /// `(x − μ)/√(σ² + eps)·γ + β` per row of `x` `(..., dim)` (biased variance).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor, tch::TchError> {
        x.f_layer_norm(
            [self.dim],
            Some(&self.weight),
            Some(&self.bias),
            LAYER_NORM_EPS,
            true,
        )
    }

    /// As [`LayerNorm::forward`], also returning the row means μ and reciprocal standard
    /// deviations `1/√(σ² + eps)` (`(..., 1)` each) it normalised with.
    pub fn forward_stats(&self, x: &Tensor) -> Result<(Tensor, Tensor, Tensor), tch::TchError> {
        x.f_native_layer_norm(
            [self.dim],
            Some(&self.weight),
            Some(&self.bias),
            LAYER_NORM_EPS,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    fn store(tensors: &[(&str, Tensor)]) -> WeightStore {
        let named = tensors
            .iter()
            .map(|(n, t)| (n.to_string(), t.shallow_clone()));
        WeightStore::from_tensors("Test", "memory".into(), named, Device::Cpu)
    }

    fn values(t: &Tensor) -> Vec<f32> {
        Vec::<f32>::try_from(t.reshape([-1])).unwrap()
    }

    #[test]
    fn linear_is_x_times_w_transposed_plus_bias() {
        let w = Tensor::from_slice(&[1f32, 2., 3., 4., 5., 6.]).reshape([3, 2]);
        let b = Tensor::from_slice(&[0.5f32, -1., 2.]);
        let s = store(&[("fc.weight", w), ("fc.bias", b)]);
        let fc = Linear::load(&s, "fc", 2, 3).unwrap();
        let x = Tensor::from_slice(&[1f32, -1., 2., 0.5]).reshape([2, 2]);
        // Row (1, −1): (1−2, 3−4, 5−6) + b; row (2, 0.5): (2+1, 6+2, 10+3) + b.
        assert_eq!(
            values(&fc.forward(&x).unwrap()),
            [-0.5, -2., 1., 3.5, 7., 15.]
        );
        // Shapes are (out, in): in and out swapped do not load.
        let e = Linear::load(&s, "fc", 3, 2).unwrap_err();
        assert!(matches!(e, WeightsError::TensorShape { .. }), "{e}");
        let e = Linear::load(&s, "other", 2, 3).unwrap_err();
        assert!(matches!(e, WeightsError::MissingTensor { .. }), "{e}");
    }

    #[test]
    fn layer_norm_normalises_rows_and_reports_its_statistics() {
        let s = store(&[
            ("ln.weight", Tensor::from_slice(&[2f32, 1., 1., 1.])),
            ("ln.bias", Tensor::from_slice(&[0f32, 0., 0., 10.])),
        ]);
        let ln = LayerNorm::load(&s, "ln", 4).unwrap();
        assert_eq!(ln.dim(), 4);
        // Row (1, 2, 3, 4): mean 2.5, biased variance 1.25.
        let x = Tensor::from_slice(&[1f32, 2., 3., 4.]).reshape([1, 4]);
        let r = 1.0 / (1.25f64 + LAYER_NORM_EPS).sqrt();
        let want = [-1.5 * r * 2.0, -0.5 * r, 0.5 * r, 1.5 * r + 10.0];
        let (y, mean, rstd) = ln.forward_stats(&x).unwrap();
        for (got, want) in values(&ln.forward(&x).unwrap()).iter().zip(want) {
            assert!((*got as f64 - want).abs() < 1e-5, "{got} vs {want}");
        }
        assert!(y.allclose(&ln.forward(&x).unwrap(), 0.0, 1e-6, false));
        assert_eq!(mean.size(), [1, 1]);
        assert!((mean.double_value(&[0, 0]) - 2.5).abs() < 1e-6);
        assert!((rstd.double_value(&[0, 0]) - r).abs() < 1e-5);
        assert_eq!(y.kind(), Kind::Float);
        let e = LayerNorm::load(&s, "ln", 3).unwrap_err();
        assert!(matches!(e, WeightsError::TensorShape { .. }), "{e}");
    }
}
