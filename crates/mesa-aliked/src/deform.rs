//! Deformable convolution (Dai et al., "Deformable Convolutional Networks", ICCV 2017), as
//! torchvision's `torchvision.ops.deform_conv2d` computes it without a modulation mask.
//!
//! libtorch has no deformable convolution, so it is built as torchvision computes it: every
//! kernel tap's sampling positions are read bilinearly with torchvision's formula (four
//! neighbours gathered by index, each outside the input counting as zero), the samples form
//! the `(C_in · k_h · k_w) × (H_out · W_out)` column matrix of an im2col convolution, and one
//! matrix product with the weight gives the output.

use tch::{Kind, Tensor};

use crate::AlikedError;

/// Geometry of a deformable convolution (torchvision's `stride`, `padding`, `dilation`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DeformGeometry {
    /// Stride `(sy, sx)`, each ≥ 1.
    pub stride: (i64, i64),
    /// Zero padding `(py, px)`, each ≥ 0.
    pub padding: (i64, i64),
    /// Dilation `(dy, dx)`, each ≥ 1.
    pub dilation: (i64, i64),
}

impl Default for DeformGeometry {
    /// Stride 1, padding 1, dilation 1 (a 3 × 3 convolution that keeps the size).
    fn default() -> Self {
        Self {
            stride: (1, 1),
            padding: (1, 1),
            dilation: (1, 1),
        }
    }
}

/// `torchvision.ops.deform_conv2d(input, offset, weight, bias, stride, padding, dilation)`
/// with one offset group and no mask.
///
/// * `input`: `(N, C_in, H, W)`;
/// * `offset`: `(N, 2 · k_h · k_w, H_out, W_out)`, for kernel tap `k = i · k_w + j` the
///   channels `2k` (Δy) and `2k + 1` (Δx), in input pixels;
/// * `weight`: `(C_out, C_in, k_h, k_w)`; `bias`: `(C_out,)` or none.
///
/// Output `(N, C_out, H_out, W_out)` with `H_out = (H + 2 p_y − d_y (k_h − 1) − 1) / s_y + 1`
/// (likewise `W_out`). Tap `(i, j)` of output `(y, x)` samples the input at
/// `(y s_y − p_y + i d_y + Δy, x s_x − p_x + j d_x + Δx)` bilinearly, each of the four
/// neighbours outside the input counting as zero. Shapes that do not fit give
/// [`AlikedError::Input`].
pub fn deform_conv2d(
    input: &Tensor,
    offset: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    geometry: DeformGeometry,
) -> Result<Tensor, AlikedError> {
    let (is, os, ws) = (input.size(), offset.size(), weight.size());
    if is.len() != 4 || os.len() != 4 || ws.len() != 4 {
        return Err(AlikedError::Input(format!(
            "deform_conv2d: input {is:?}, offset {os:?} and weight {ws:?} must all be 4-D"
        )));
    }
    let (n, c_in, h, w) = (is[0], is[1], is[2], is[3]);
    let (c_out, kh, kw) = (ws[0], ws[2], ws[3]);
    let DeformGeometry {
        stride: (sy, sx),
        padding: (py, px),
        dilation: (dy, dx),
    } = geometry;
    if sy < 1 || sx < 1 || dy < 1 || dx < 1 || py < 0 || px < 0 {
        return Err(AlikedError::Input(format!(
            "deform_conv2d: stride and dilation must be ≥ 1 and padding ≥ 0, got {geometry:?}"
        )));
    }
    if ws[1] != c_in {
        return Err(AlikedError::Input(format!(
            "deform_conv2d: weight {ws:?} takes {} channels, input {is:?} has {c_in}",
            ws[1]
        )));
    }
    let h_out = (h + 2 * py - dy * (kh - 1) - 1) / sy + 1;
    let w_out = (w + 2 * px - dx * (kw - 1) - 1) / sx + 1;
    if h_out < 1 || w_out < 1 {
        return Err(AlikedError::Input(format!(
            "deform_conv2d: a {kh}x{kw} kernel does not fit the {w}x{h} input"
        )));
    }
    let taps = kh * kw;
    if os != [n, 2 * taps, h_out, w_out] {
        return Err(AlikedError::Input(format!(
            "deform_conv2d: offset must be {:?}, got {os:?}",
            [n, 2 * taps, h_out, w_out]
        )));
    }
    if let Some(b) = bias {
        if b.size() != [c_out] {
            return Err(AlikedError::Input(format!(
                "deform_conv2d: bias must be ({c_out},), got {:?}",
                b.size()
            )));
        }
    }
    let opts = (Kind::Float, input.device());
    // Regular sampling positions of every tap, (taps, H_out, W_out) each.
    let tap_i = Tensor::f_arange(kh, opts)?.f_repeat_interleave_self_int(kw, None, None)?;
    let tap_j = Tensor::f_arange(kw, opts)?.f_repeat([kh])?;
    let out_y = Tensor::f_arange(h_out, opts)?.f_mul_scalar(sy as f64)?;
    let out_x = Tensor::f_arange(w_out, opts)?.f_mul_scalar(sx as f64)?;
    let base_y = tap_i
        .f_mul_scalar(dy as f64)?
        .f_sub_scalar(py as f64)?
        .f_view([taps, 1, 1])?
        .f_add(&out_y.f_view([1, h_out, 1])?)?;
    let base_x = tap_j
        .f_mul_scalar(dx as f64)?
        .f_sub_scalar(px as f64)?
        .f_view([taps, 1, 1])?
        .f_add(&out_x.f_view([1, 1, w_out])?)?;
    let offset = offset
        .f_to_kind(Kind::Float)?
        .f_view([n, taps, 2, h_out, w_out])?;
    let input = input.f_to_kind(Kind::Float)?;
    let weight = weight.f_view([c_out, c_in * taps])?;
    let mut outs = Vec::with_capacity(n as usize);
    for b in 0..n {
        // Sampling positions (taps, H_out, W_out), flattened tap-major.
        let off = offset.f_get(b)?;
        let y = off.f_select(1, 0)?.f_add(&base_y)?.f_reshape([-1])?;
        let x = off.f_select(1, 1)?.f_add(&base_x)?.f_reshape([-1])?;
        let columns = bilinear_columns(&input.f_get(b)?, &y, &x)?;
        // (C_in, taps · H_out · W_out) → (C_in · taps, H_out · W_out): channel-major,
        // tap-minor, the order of weight.view(C_out, C_in · k_h · k_w).
        let columns = columns.f_view([c_in * taps, h_out * w_out])?;
        outs.push(weight.f_mm(&columns)?.f_view([c_out, h_out, w_out])?);
    }
    let out = Tensor::f_stack(&outs, 0)?;
    Ok(match bias {
        Some(b) => out.f_add(&b.f_view([1, c_out, 1, 1])?)?,
        None => out,
    })
}

/// torchvision's `bilinear_interpolate` of a `(C, H, W)` map at the positions `(y, x)` (two
/// `(P,)` f32 tensors): the four neighbours' values weighted `(1 − ly)(1 − lx)`, `(1 − ly) lx`,
/// `ly (1 − lx)`, `ly lx` and summed in that order, a neighbour outside the map counting as 0.
/// Returns `(C, P)`.
fn bilinear_columns(map: &Tensor, y: &Tensor, x: &Tensor) -> Result<Tensor, AlikedError> {
    let s = map.size();
    let (c, h, w) = (s[0], s[1], s[2]);
    let flat = map.f_reshape([c, h * w])?;
    let y_low = y.f_floor()?;
    let x_low = x.f_floor()?;
    let ly = y.f_sub(&y_low)?;
    let lx = x.f_sub(&x_low)?;
    let hy = ly.f_neg()?.f_add_scalar(1.0)?;
    let hx = lx.f_neg()?.f_add_scalar(1.0)?;
    let y_low = y_low.f_to_kind(Kind::Int64)?;
    let x_low = x_low.f_to_kind(Kind::Int64)?;
    let corner = |dy: i64, dx: i64, wy: &Tensor, wx: &Tensor| -> Result<Tensor, AlikedError> {
        let yy = y_low.f_add_scalar(dy)?;
        let xx = x_low.f_add_scalar(dx)?;
        let inside = yy
            .f_ge(0)?
            .f_logical_and(&yy.f_lt(h)?)?
            .f_logical_and(&xx.f_ge(0)?)?
            .f_logical_and(&xx.f_lt(w)?)?;
        let index = yy
            .f_clamp(0, h - 1)?
            .f_mul_scalar(w)?
            .f_add(&xx.f_clamp(0, w - 1)?)?;
        let weight = wy.f_mul(wx)?.f_mul(&inside.f_to_kind(Kind::Float)?)?;
        Ok(flat
            .f_index_select(1, &index)?
            .f_mul(&weight.f_unsqueeze(0)?)?)
    };
    let v = corner(0, 0, &hy, &hx)?
        .f_add(&corner(0, 1, &hy, &lx)?)?
        .f_add(&corner(1, 0, &ly, &hx)?)?
        .f_add(&corner(1, 1, &ly, &lx)?)?;
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// With zero offsets a deformable convolution is the regular one.
    #[test]
    fn zero_offsets_give_the_regular_convolution() {
        tch::manual_seed(3);
        for (stride, padding, dilation, k) in
            [(1, 1, 1, 3), (2, 0, 1, 3), (1, 2, 2, 3), (1, 0, 1, 1)]
        {
            let x = Tensor::randn([2, 3, 9, 11], (Kind::Float, tch::Device::Cpu));
            let w = Tensor::randn([4, 3, k, k], (Kind::Float, tch::Device::Cpu));
            let b = Tensor::randn([4], (Kind::Float, tch::Device::Cpu));
            let want = x.conv2d(
                &w,
                Some(&b),
                [stride, stride],
                [padding, padding],
                [dilation, dilation],
                1,
            );
            let s = want.size();
            let off = Tensor::zeros([2, 2 * k * k, s[2], s[3]], (Kind::Float, tch::Device::Cpu));
            let g = DeformGeometry {
                stride: (stride, stride),
                padding: (padding, padding),
                dilation: (dilation, dilation),
            };
            let got = deform_conv2d(&x, &off, &w, Some(&b), g).unwrap();
            let err = (got - want).abs().max().double_value(&[]);
            assert!(
                err < 1e-4,
                "stride {stride} padding {padding} dilation {dilation}: {err}"
            );
        }
    }

    /// Random fractional offsets, some reaching outside the input: against a hand loop.
    #[test]
    fn fractional_offsets_match_a_brute_force_loop() {
        tch::manual_seed(5);
        let (c_in, c_out, h, w) = (2i64, 3i64, 5i64, 6i64);
        let x = Tensor::randn([1, c_in, h, w], (Kind::Float, tch::Device::Cpu));
        let wt = Tensor::randn([c_out, c_in, 3, 3], (Kind::Float, tch::Device::Cpu));
        let off = Tensor::randn([1, 18, h, w], (Kind::Float, tch::Device::Cpu)) * 1.7;
        let got = deform_conv2d(&x, &off, &wt, None, DeformGeometry::default()).unwrap();
        let xv = Vec::<f32>::try_from(x.reshape([-1])).unwrap();
        let wv = Vec::<f32>::try_from(wt.reshape([-1])).unwrap();
        let ov = Vec::<f32>::try_from(off.reshape([-1])).unwrap();
        let gv = Vec::<f32>::try_from(got.reshape([-1])).unwrap();
        let px = |c: i64, yy: i64, xx: i64| -> f64 {
            if yy < 0 || yy >= h || xx < 0 || xx >= w {
                0.0
            } else {
                xv[((c * h + yy) * w + xx) as usize] as f64
            }
        };
        let bilinear = |c: i64, y: f64, x: f64| -> f64 {
            if y <= -1.0 || y >= h as f64 || x <= -1.0 || x >= w as f64 {
                return 0.0;
            }
            let (y0, x0) = (y.floor(), x.floor());
            let (ly, lx) = (y - y0, x - x0);
            let (y0, x0) = (y0 as i64, x0 as i64);
            (1.0 - ly) * (1.0 - lx) * px(c, y0, x0)
                + (1.0 - ly) * lx * px(c, y0, x0 + 1)
                + ly * (1.0 - lx) * px(c, y0 + 1, x0)
                + ly * lx * px(c, y0 + 1, x0 + 1)
        };
        let mut worst = 0f64;
        for o in 0..c_out {
            for oy in 0..h {
                for ox in 0..w {
                    let mut acc = 0.0;
                    for c in 0..c_in {
                        for i in 0..3 {
                            for j in 0..3 {
                                let k = i * 3 + j;
                                let at = |ch: i64| ov[((ch * h + oy) * w + ox) as usize] as f64;
                                let sy = (oy - 1 + i) as f64 + at(2 * k);
                                let sx = (ox - 1 + j) as f64 + at(2 * k + 1);
                                acc += wv[(((o * c_in + c) * 3 + i) * 3 + j) as usize] as f64
                                    * bilinear(c, sy, sx);
                            }
                        }
                    }
                    let g = gv[((o * h + oy) * w + ox) as usize] as f64;
                    worst = worst.max((g - acc).abs());
                }
            }
        }
        assert!(worst < 1e-4, "max error {worst}");
    }

    #[test]
    fn bad_shapes_are_errors() {
        let x = Tensor::zeros([1, 2, 4, 4], (Kind::Float, tch::Device::Cpu));
        let w = Tensor::zeros([3, 2, 3, 3], (Kind::Float, tch::Device::Cpu));
        let off = Tensor::zeros([1, 17, 4, 4], (Kind::Float, tch::Device::Cpu));
        let e = deform_conv2d(&x, &off, &w, None, DeformGeometry::default()).unwrap_err();
        assert!(e.to_string().contains("offset must be"), "{e}");
        let w1 = Tensor::zeros([3, 5, 3, 3], (Kind::Float, tch::Device::Cpu));
        let e = deform_conv2d(&x, &off, &w1, None, DeformGeometry::default()).unwrap_err();
        assert!(e.to_string().contains("channels"), "{e}");
        let small = Tensor::zeros([1, 2, 1, 1], (Kind::Float, tch::Device::Cpu));
        let g = DeformGeometry {
            padding: (0, 0),
            ..DeformGeometry::default()
        };
        let e = deform_conv2d(&small, &off, &w, None, g).unwrap_err();
        assert!(e.to_string().contains("does not fit"), "{e}");
    }
}
