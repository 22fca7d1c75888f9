//! Small building blocks shared by the image encoder and the mask decoder: SAM's
//! `LayerNorm2d`, TinyViT's convolution with folded batch norm, GELU, and (from
//! [`mesa_tch::nn`]) `Linear` and `LayerNorm`.

use tch::{Kind, Tensor};

use crate::SamError;
pub(crate) use mesa_tch::nn::{LayerNorm, Linear};
use mesa_tch::WeightStore;

/// Epsilon of `nn.BatchNorm2d`.
const BN_EPS: f64 = 1e-5;
/// Epsilon of SAM's `LayerNorm2d`.
pub(crate) const LN2D_EPS: f64 = 1e-6;

/// SAM's `LayerNorm2d`: normalisation over the channels of `(B, C, H, W)`, eps 1e-6, written as
/// the reference writes it (mean, biased variance, `/ sqrt(var + eps)`).
#[derive(Debug)]
pub(crate) struct LayerNorm2d {
    weight: Tensor,
    bias: Tensor,
}

impl LayerNorm2d {
    pub(crate) fn load(w: &WeightStore, prefix: &str, dim: i64) -> Result<Self, SamError> {
        Ok(Self {
            weight: w
                .get(&format!("{prefix}.weight"), &[dim])?
                .f_view([dim, 1, 1])?,
            bias: w
                .get(&format!("{prefix}.bias"), &[dim])?
                .f_view([dim, 1, 1])?,
        })
    }

    pub(crate) fn forward(&self, x: &Tensor) -> Result<Tensor, SamError> {
        let u = x.f_mean_dim([1i64].as_slice(), true, None::<Kind>)?;
        let d = x.f_sub(&u)?;
        let s = d
            .f_square()?
            .f_mean_dim([1i64].as_slice(), true, None::<Kind>)?;
        let y = d.f_div(&s.f_add_scalar(LN2D_EPS)?.f_sqrt()?)?;
        Ok(y.f_mul(&self.weight)?.f_add(&self.bias)?)
    }
}

/// TinyViT's `Conv2d_BN` (convolution without bias, then `BatchNorm2d` in eval mode), with the
/// batch norm folded into the convolution's weight and bias at load time (as the reference's
/// `Conv2d_BN.fuse`; differs from the unfused pass by float rounding only).
#[derive(Debug)]
pub(crate) struct ConvBn {
    weight: Tensor,
    bias: Tensor,
    stride: i64,
    padding: i64,
    groups: i64,
}

impl ConvBn {
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn load(
        w: &WeightStore,
        prefix: &str,
        cin: i64,
        cout: i64,
        kernel: i64,
        stride: i64,
        padding: i64,
        groups: i64,
    ) -> Result<Self, SamError> {
        let weight = w.get(
            &format!("{prefix}.c.weight"),
            &[cout, cin / groups, kernel, kernel],
        )?;
        let gamma = w.get(&format!("{prefix}.bn.weight"), &[cout])?;
        let beta = w.get(&format!("{prefix}.bn.bias"), &[cout])?;
        let mean = w.get(&format!("{prefix}.bn.running_mean"), &[cout])?;
        let var = w.get(&format!("{prefix}.bn.running_var"), &[cout])?;
        let scale = gamma.f_div(&var.f_add_scalar(BN_EPS)?.f_sqrt()?)?;
        let weight = weight
            .f_mul(&scale.f_view([-1, 1, 1, 1])?)?
            .f_contiguous()?;
        let bias = beta.f_sub(&mean.f_mul(&scale)?)?;
        Ok(Self {
            weight,
            bias,
            stride,
            padding,
            groups,
        })
    }

    pub(crate) fn forward(&self, x: &Tensor) -> Result<Tensor, SamError> {
        Ok(x.f_conv2d(
            &self.weight,
            Some(&self.bias),
            [self.stride, self.stride],
            [self.padding, self.padding],
            [1, 1],
            self.groups,
        )?)
    }
}

/// Exact (erf) GELU, as `nn.GELU()`.
pub(crate) fn gelu(x: &Tensor) -> Result<Tensor, SamError> {
    Ok(x.f_gelu("none")?)
}
