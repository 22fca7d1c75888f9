//! Image preprocessing as the reference does it: `ResizeLongestSide.apply_image` (a PIL
//! bilinear resize through torchvision's `resize(to_pil_image(...))`) and `Sam.preprocess`
//! (pixel normalisation, zero padding to 1024² at the bottom and right), plus the coordinate
//! transform of prompts and the postprocessing of mask logits to the original image frame.

use tch::{Device, Kind, Tensor};

use crate::encoder::IMAGE_SIZE;
use crate::SamError;

/// SAM's pixel mean (RGB, 0–255).
pub const PIXEL_MEAN: [f64; 3] = [123.675, 116.28, 103.53];
/// SAM's pixel standard deviation (RGB, 0–255).
pub const PIXEL_STD: [f64; 3] = [58.395, 57.12, 57.375];

/// How an image was brought to the encoder: its original size and the resized size inside the
/// 1024² input (both `(height, width)`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InputFrame {
    /// Original image `(height, width)`.
    pub original: (i64, i64),
    /// Resized image `(height, width)` (longest side 1024) before padding.
    pub resized: (i64, i64),
}

impl InputFrame {
    /// The frame of an image of `height × width` pixels.
    pub fn new(height: i64, width: i64) -> Self {
        Self {
            original: (height, width),
            resized: preprocess_shape(height, width, IMAGE_SIZE),
        }
    }

    /// Maps `(x, y)` from the original image to the encoder's input frame (`apply_coords`).
    pub fn apply_coords(&self, x: f64, y: f64) -> (f64, f64) {
        let (oh, ow) = self.original;
        let (nh, nw) = self.resized;
        (x * (nw as f64 / ow as f64), y * (nh as f64 / oh as f64))
    }
}

/// `ResizeLongestSide.get_preprocess_shape`: `(height, width)` with the longer side
/// `long_side` and the other rounded half up. Sides that would round to 0 (aspect above
/// 2048:1) are kept at 1 pixel, where the reference would fail.
pub fn preprocess_shape(height: i64, width: i64, long_side: i64) -> (i64, i64) {
    let scale = long_side as f64 / height.max(width) as f64;
    let nh = (height as f64 * scale + 0.5) as i64;
    let nw = (width as f64 * scale + 0.5) as i64;
    (nh.max(1), nw.max(1))
}

const PRECISION_BITS: u32 = 32 - 8 - 2;

/// Fixed-point coefficients of PIL's separable bilinear resampling along one axis.
struct Coeffs {
    /// `(first source index, count)` per output index.
    bounds: Vec<(usize, usize)>,
    /// `ksize` fixed-point weights per output index.
    k: Vec<i32>,
    ksize: usize,
}

/// PIL's `precompute_coeffs` (bilinear filter, support 1, widened by the scale when reducing)
/// and `normalize_coeffs_8bpc`.
fn precompute_coeffs(in_size: usize, out_size: usize) -> Coeffs {
    let scale = in_size as f64 / out_size as f64;
    let filterscale = scale.max(1.0);
    let support = filterscale;
    let ksize = support.ceil() as usize * 2 + 1;
    let mut bounds = Vec::with_capacity(out_size);
    let mut k = vec![0i32; out_size * ksize];
    let mut w = vec![0f64; ksize];
    for xx in 0..out_size {
        let center = (xx as f64 + 0.5) * scale;
        let ss = 1.0 / filterscale;
        // C's (int) cast truncates toward zero, as `as` does.
        let xmin = ((center - support + 0.5) as i64).max(0) as usize;
        let xmax = ((center + support + 0.5) as i64).min(in_size as i64) as usize;
        let n = xmax.saturating_sub(xmin);
        let mut ww = 0.0;
        for (x, wx) in w.iter_mut().enumerate().take(n) {
            let t = ((x + xmin) as f64 - center + 0.5) * ss;
            let t = t.abs();
            *wx = if t < 1.0 { 1.0 - t } else { 0.0 };
            ww += *wx;
        }
        for x in 0..n {
            let v = if ww != 0.0 { w[x] / ww } else { w[x] };
            let f = v * (1u32 << PRECISION_BITS) as f64;
            k[xx * ksize + x] = if v < 0.0 {
                (-0.5 + f) as i32
            } else {
                (0.5 + f) as i32
            };
        }
        bounds.push((xmin, n));
    }
    Coeffs { bounds, k, ksize }
}

#[inline]
fn clip8(v: i32) -> u8 {
    if v >= (1 << PRECISION_BITS << 8) {
        255
    } else if v <= 0 {
        0
    } else {
        (v >> PRECISION_BITS) as u8
    }
}

/// PIL's `Image.resize(size, BILINEAR)` of an interleaved RGB8 raster (`ImagingResample`:
/// horizontal pass over the rows the vertical pass needs, then vertical pass, both in 8-bit
/// fixed point with rounding and clipping). Bit-exact with Pillow for RGB images.
pub fn resize_bilinear_pil(
    src: &[u8],
    width: usize,
    height: usize,
    new_width: usize,
    new_height: usize,
) -> Vec<u8> {
    if new_width == width && new_height == height {
        return src.to_vec();
    }
    let need_h = new_width != width;
    let need_v = new_height != height;
    let horiz = precompute_coeffs(width, new_width);
    let mut vert = precompute_coeffs(height, new_height);
    let (y_first, y_last) = if need_v {
        let (last_min, last_n) = vert.bounds[new_height - 1];
        (vert.bounds[0].0, last_min + last_n)
    } else {
        (0, height)
    };
    let (tmp, tmp_w) = if need_h {
        for b in vert.bounds.iter_mut() {
            b.0 -= y_first;
        }
        let rows = y_last - y_first;
        let mut out = vec![0u8; rows * new_width * 3];
        for yy in 0..rows {
            let row = &src[(yy + y_first) * width * 3..(yy + y_first + 1) * width * 3];
            for xx in 0..new_width {
                let (xmin, n) = horiz.bounds[xx];
                let k = &horiz.k[xx * horiz.ksize..xx * horiz.ksize + n];
                let mut ss = [1i32 << (PRECISION_BITS - 1); 3];
                for (x, &kx) in k.iter().enumerate() {
                    let p = &row[(x + xmin) * 3..(x + xmin) * 3 + 3];
                    for c in 0..3 {
                        ss[c] += p[c] as i32 * kx;
                    }
                }
                let o = (yy * new_width + xx) * 3;
                for c in 0..3 {
                    out[o + c] = clip8(ss[c]);
                }
            }
        }
        (out, new_width)
    } else {
        (src.to_vec(), width)
    };
    if !need_v {
        return tmp;
    }
    let mut out = vec![0u8; new_height * tmp_w * 3];
    for yy in 0..new_height {
        let (ymin, n) = vert.bounds[yy];
        let k = &vert.k[yy * vert.ksize..yy * vert.ksize + n];
        for xx in 0..tmp_w {
            let mut ss = [1i32 << (PRECISION_BITS - 1); 3];
            for (y, &ky) in k.iter().enumerate() {
                let o = ((y + ymin) * tmp_w + xx) * 3;
                for c in 0..3 {
                    ss[c] += tmp[o + c] as i32 * ky;
                }
            }
            let o = (yy * tmp_w + xx) * 3;
            for c in 0..3 {
                out[o + c] = clip8(ss[c]);
            }
        }
    }
    out
}

/// How the image is resized to the longest side 1024.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ResizeMode {
    /// PIL's bilinear resize on 8-bit pixels, bit-exact with the reference
    /// (`ResizeLongestSide.apply_image`).
    #[default]
    Pil,
    /// libtorch's bilinear interpolation on float pixels (antialiased when reducing;
    /// `apply_image_torch`), not rounded to 8 bits. Slightly different from the reference.
    Torch,
}

/// The encoder input `(1, 3, 1024, 1024)` of an interleaved RGB8 raster: resized to the longest
/// side 1024, normalised with SAM's mean and std, zero-padded at the bottom and right.
pub fn preprocess(
    rgb: &[u8],
    width: usize,
    height: usize,
    mode: ResizeMode,
    device: Device,
) -> Result<(Tensor, InputFrame), SamError> {
    if width == 0 || height == 0 {
        return Err(SamError::Input(format!(
            "image of {width}x{height} pixels is empty"
        )));
    }
    if rgb.len() != width * height * 3 {
        return Err(SamError::Input(format!(
            "{} bytes do not make a {width}x{height} RGB image",
            rgb.len()
        )));
    }
    let frame = InputFrame::new(height as i64, width as i64);
    let (nh, nw) = frame.resized;
    let x = match mode {
        ResizeMode::Pil => {
            let resized = resize_bilinear_pil(rgb, width, height, nw as usize, nh as usize);
            Tensor::f_from_slice(&resized)?
                .f_view([1, nh, nw, 3])?
                .f_to_device(device)?
                .f_permute([0, 3, 1, 2])?
                .f_to_kind(Kind::Float)?
        }
        ResizeMode::Torch => {
            let t = Tensor::f_from_slice(rgb)?
                .f_view([1, height as i64, width as i64, 3])?
                .f_to_device(device)?
                .f_permute([0, 3, 1, 2])?
                .f_to_kind(Kind::Float)?;
            if (nh, nw) == (height as i64, width as i64) {
                t
            } else {
                t.f_internal_upsample_bilinear2d_aa([nh, nw], false, None::<f64>, None::<f64>)?
            }
        }
    };
    let mean = Tensor::f_from_slice(&PIXEL_MEAN.map(|v| v as f32))?
        .f_to_device(device)?
        .f_view([1, 3, 1, 1])?;
    let std = Tensor::f_from_slice(&PIXEL_STD.map(|v| v as f32))?
        .f_to_device(device)?
        .f_view([1, 3, 1, 1])?;
    let x = x.f_sub(&mean)?.f_div(&std)?;
    let x = x.f_constant_pad_nd([0, IMAGE_SIZE - nw, 0, IMAGE_SIZE - nh])?;
    Ok((x, frame))
}

/// The interpolation matrix `(out, in)` of a 1-D bilinear resize with `align_corners=False`
/// as libtorch computes it (`scale` = in / out unless given; source index clamped at 0; the
/// upper neighbour clamped at the last sample).
fn bilinear_matrix(n_in: usize, n_out: usize, scale: Option<f64>) -> Vec<f64> {
    let scale = scale.unwrap_or(n_in as f64 / n_out as f64);
    let mut m = vec![0.0; n_out * n_in];
    for i in 0..n_out {
        let src = (scale * (i as f64 + 0.5) - 0.5).max(0.0);
        let i0 = (src as usize).min(n_in - 1);
        let i1 = if i0 < n_in - 1 { i0 + 1 } else { i0 };
        let l1 = src - i0 as f64;
        m[i * n_in + i0] += 1.0 - l1;
        m[i * n_in + i1] += l1;
    }
    m
}

/// `(out, mid) × (mid, in)` for row-major matrices.
fn matmul(a: &[f64], b: &[f64], n_out: usize, n_mid: usize, n_in: usize) -> Vec<f64> {
    let mut c = vec![0.0; n_out * n_in];
    for i in 0..n_out {
        for k in 0..n_mid {
            let v = a[i * n_mid + k];
            if v != 0.0 {
                for j in 0..n_in {
                    c[i * n_in + j] += v * b[k * n_in + j];
                }
            }
        }
    }
    c
}

/// The composed resize of one axis of `postprocess_masks`: `low` samples → 1024 (scale
/// fixed at 1024 / `low`), keep the first `resized`, → `original`. `(original, low)`.
fn postprocess_axis(low: usize, resized: usize, original: usize) -> Vec<f64> {
    let up = bilinear_matrix(
        low,
        IMAGE_SIZE as usize,
        Some(low as f64 / IMAGE_SIZE as f64),
    );
    let up = &up[..resized * low];
    if resized == original {
        return up.to_vec();
    }
    let down = bilinear_matrix(resized, original, None);
    matmul(&down, up, original, resized, low)
}

/// The composed resize of [`postprocess_masks`] for `frame` and `low × low` logits, as
/// sparse taps per axis: every output row (column) is a weighted sum of at most a few input
/// rows (columns) — two bilinear resizes in a row touch ≤ 4 low-resolution samples — so the
/// product `R_y · L · R_xᵀ` is applied as a few gathers and multiply-adds instead of dense
/// matrix products (same weights, same values up to float summation order).
#[derive(Debug)]
pub struct PostprocessTaps {
    /// Per tap k: source indices `(H,)` and weights `(H,)` of the rows.
    rows: Vec<(Tensor, Tensor)>,
    /// Per tap k: source indices `(W,)` and weights `(W,)` of the columns.
    cols: Vec<(Tensor, Tensor)>,
    out: (i64, i64),
}

/// Non-zero taps of a dense `(n_out, n_in)` interpolation matrix, padded with zero weights
/// to the same count per row: per tap, `(indices, weights)`.
fn sparse_taps(
    m: &[f64],
    n_out: usize,
    n_in: usize,
    device: Device,
) -> Result<Vec<(Tensor, Tensor)>, SamError> {
    let rows: Vec<Vec<(i64, f32)>> = (0..n_out)
        .map(|i| {
            (0..n_in)
                .filter_map(|j| {
                    let v = m[i * n_in + j] as f32;
                    (v != 0.0).then_some((j as i64, v))
                })
                .collect()
        })
        .collect();
    let k = rows.iter().map(Vec::len).max().unwrap_or(0).max(1);
    let mut taps = Vec::with_capacity(k);
    for t in 0..k {
        let idx: Vec<i64> = rows
            .iter()
            .map(|r| r.get(t).map_or(0, |&(j, _)| j))
            .collect();
        let w: Vec<f32> = rows
            .iter()
            .map(|r| r.get(t).map_or(0.0, |&(_, v)| v))
            .collect();
        taps.push((
            Tensor::f_from_slice(&idx)?.f_to_device(device)?,
            Tensor::f_from_slice(&w)?.f_to_device(device)?,
        ));
    }
    Ok(taps)
}

impl PostprocessTaps {
    /// The taps for `frame` and `low × low` logits on `device`.
    pub fn new(frame: &InputFrame, low: i64, device: Device) -> Result<Self, SamError> {
        let (oh, ow) = frame.original;
        let (rh, rw) = frame.resized;
        let l = low as usize;
        let rows = postprocess_axis(l, rh as usize, oh as usize);
        let cols = postprocess_axis(l, rw as usize, ow as usize);
        Ok(Self {
            rows: sparse_taps(&rows, oh as usize, l, device)?,
            cols: sparse_taps(&cols, ow as usize, l, device)?,
            out: (oh, ow),
        })
    }

    /// Low-resolution logits `(..., low, low)` → `(..., H, W)`.
    pub fn apply(&self, low_res: &Tensor) -> Result<Tensor, SamError> {
        let nd = low_res.dim() as i64;
        let (oh, ow) = self.out;
        let y = self.columns(low_res)?;
        let mut z: Option<Tensor> = None;
        for (idx, w) in &self.rows {
            let g = y.f_index_select(nd - 2, idx)?.f_mul(&w.f_view([oh, 1])?)?;
            z = Some(match z {
                None => g,
                Some(mut acc) => {
                    let _ = acc.f_add_(&g)?;
                    acc
                }
            });
        }
        let z = z.ok_or_else(|| SamError::Input("no interpolation taps".into()))?;
        debug_assert_eq!(z.size()[nd as usize - 1], ow);
        Ok(z)
    }

    /// The column pass of [`PostprocessTaps::apply`]: `(..., low, low)` → `(..., low, W)`.
    fn columns(&self, low_res: &Tensor) -> Result<Tensor, SamError> {
        let x = low_res.f_to_kind(Kind::Float)?;
        let nd = x.dim() as i64;
        // Columns first (on the smaller low-resolution rows), then rows.
        let mut y: Option<Tensor> = None;
        for (idx, w) in &self.cols {
            let g = x.f_index_select(nd - 1, idx)?.f_mul(w)?;
            y = Some(match y {
                None => g,
                Some(mut acc) => {
                    let _ = acc.f_add_(&g)?;
                    acc
                }
            });
        }
        y.ok_or_else(|| SamError::Input("no interpolation taps".into()))
    }

    /// [`PostprocessTaps::apply`] of low-resolution logits `(K, low, low)` thresholded per
    /// mask without keeping the upsampled logits: for each mask the pixels above
    /// `threshold + offset` and `threshold - offset` (the stability score's counts) and the
    /// mask `logits > threshold` as bits of its box. The row pass runs here on the CPU with the
    /// same float operations in the same order as `apply`, so the counts and bits are those of
    /// thresholding `apply`'s logits (as f32, like the tensor comparison), without its
    /// `(K, H, W)` temporaries.
    pub fn threshold(
        &self,
        low_res: &Tensor,
        threshold: f64,
        offset: f64,
    ) -> Result<Vec<ThresholdedMask>, SamError> {
        let s = low_res.size();
        if s.len() != 3 {
            return Err(SamError::Input(format!(
                "mask logits must be (K, n, n), got {s:?}"
            )));
        }
        let (k, low) = (s[0] as usize, s[1] as usize);
        let (oh, ow) = (self.out.0 as usize, self.out.1 as usize);
        let y = Vec::<f32>::try_from(
            self.columns(low_res)?
                .f_to_device(Device::Cpu)?
                .f_contiguous()?
                .f_reshape([-1])?,
        )?;
        let taps: Vec<(Vec<i64>, Vec<f32>)> = self
            .rows
            .iter()
            .map(|(i, w)| {
                Ok((
                    Vec::<i64>::try_from(i.f_to_device(Device::Cpu)?)?,
                    Vec::<f32>::try_from(w.f_to_device(Device::Cpu)?)?,
                ))
            })
            .collect::<Result<_, SamError>>()?;
        let (hi, lo, mid) = (
            (threshold + offset) as f32,
            (threshold - offset) as f32,
            threshold as f32,
        );
        let mut out = Vec::with_capacity(k);
        let mut acc = vec![0f32; ow];
        let mut bits = vec![false; oh * ow];
        for m in 0..k {
            let plane = &y[m * low * ow..(m + 1) * low * ow];
            let (mut above_hi, mut above_lo) = (0u64, 0u64);
            let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0usize, 0usize);
            for r in 0..oh {
                for (t, (idx, w)) in taps.iter().enumerate() {
                    let src = &plane[idx[r] as usize * ow..(idx[r] as usize + 1) * ow];
                    let wr = w[r];
                    if t == 0 {
                        for (a, &v) in acc.iter_mut().zip(src) {
                            *a = v * wr;
                        }
                    } else {
                        for (a, &v) in acc.iter_mut().zip(src) {
                            *a += v * wr;
                        }
                    }
                }
                let row = &mut bits[r * ow..(r + 1) * ow];
                let (mut first, mut last) = (usize::MAX, 0usize);
                for (c, (&v, b)) in acc.iter().zip(row.iter_mut()).enumerate() {
                    above_hi += u64::from(v > hi);
                    above_lo += u64::from(v > lo);
                    *b = v > mid;
                    if *b {
                        first = first.min(c);
                        last = c;
                    }
                }
                if first != usize::MAX {
                    x0 = x0.min(first);
                    x1 = x1.max(last);
                    y0 = y0.min(r);
                    y1 = r;
                }
            }
            let bbox = (x0 != usize::MAX).then_some([x0 as u32, y0 as u32, x1 as u32, y1 as u32]);
            let box_bits = match bbox {
                Some([bx0, by0, bx1, by1]) => {
                    let (bx0, bx1) = (bx0 as usize, bx1 as usize + 1);
                    let mut v = Vec::with_capacity((bx1 - bx0) * (by1 - by0 + 1) as usize);
                    for r in by0 as usize..=by1 as usize {
                        v.extend_from_slice(&bits[r * ow + bx0..r * ow + bx1]);
                    }
                    v
                }
                None => Vec::new(),
            };
            out.push(ThresholdedMask {
                above_hi,
                above_lo,
                bbox,
                bits: box_bits,
            });
        }
        Ok(out)
    }
}

/// One mask of [`PostprocessTaps::threshold`].
#[derive(Debug, Clone, PartialEq)]
pub struct ThresholdedMask {
    /// Pixels with logits above `threshold + offset`.
    pub above_hi: u64,
    /// Pixels with logits above `threshold - offset`.
    pub above_lo: u64,
    /// The box `[x0, y0, x1, y1]` (inclusive ends) of the pixels above `threshold`, `None`
    /// when there are none.
    pub bbox: Option<[u32; 4]>,
    /// Those pixels, row-major over the box.
    pub bits: Vec<bool>,
}

/// `Sam.postprocess_masks`: low-resolution logits `(B, M, 256, 256)` → bilinear to 1024²,
/// crop the padding, bilinear to the original size; `(B, M, H, W)` logits.
///
/// Both resizes are linear and separable, so they are applied per axis with the composed
/// weights ([`PostprocessTaps`]): the same values up to float rounding (~1e-6), without the
/// 1024² intermediate.
pub fn postprocess_masks(low_res: &Tensor, frame: &InputFrame) -> Result<Tensor, SamError> {
    let s = low_res.size();
    if s.len() != 4 || s[2] != s[3] || s[2] == 0 {
        return Err(SamError::Input(format!(
            "mask logits must be (B, M, n, n), got {s:?}"
        )));
    }
    PostprocessTaps::new(frame, s[2], low_res.device())?.apply(low_res)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_follow_the_reference() {
        assert_eq!(preprocess_shape(480, 640, 1024), (768, 1024));
        assert_eq!(preprocess_shape(458, 739, 1024), (635, 1024));
        assert_eq!(preprocess_shape(1, 1, 1024), (1024, 1024));
        assert_eq!(preprocess_shape(3, 500, 1024), (6, 1024));
        assert_eq!(preprocess_shape(1, 5000, 1024), (1, 1024));
    }

    #[test]
    fn pil_resize_keeps_flat_images_flat() {
        let src = vec![77u8; 3 * 5 * 3];
        let out = resize_bilinear_pil(&src, 5, 3, 17, 2);
        assert_eq!(out.len(), 17 * 2 * 3);
        assert!(out.iter().all(|&v| v == 77));
        let one = resize_bilinear_pil(&[1, 2, 3], 1, 1, 4, 4);
        assert_eq!(one, [1, 2, 3].repeat(16));
    }

    #[test]
    fn composed_postprocess_equals_two_resizes() {
        let frame = InputFrame::new(37, 61);
        let low = Tensor::randn([2, 3, 256, 256], (Kind::Float, Device::Cpu));
        let fast = postprocess_masks(&low, &frame).unwrap();
        let (rh, rw) = frame.resized;
        let slow = low
            .upsample_bilinear2d([1024, 1024], false, None::<f64>, None::<f64>)
            .narrow(2, 0, rh)
            .narrow(3, 0, rw)
            .upsample_bilinear2d([37, 61], false, None::<f64>, None::<f64>);
        let err = (&fast - &slow).abs().max().double_value(&[]);
        assert!(err < 1e-4, "{err}");
    }

    #[test]
    fn thresholding_equals_thresholding_the_upsampled_logits() {
        for (h, w) in [(37, 61), (480, 640), (968, 1296)] {
            let frame = InputFrame::new(h, w);
            let low = Tensor::randn([3, 256, 256], (Kind::Float, Device::Cpu)) * 3.0;
            // A mask with no pixel above 0.
            let _ = low.get(2).fill_(-5.0);
            let taps = PostprocessTaps::new(&frame, 256, Device::Cpu).unwrap();
            let logits = taps.apply(&low).unwrap();
            let got = taps.threshold(&low, 0.0, 1.0).unwrap();
            assert_eq!(got.len(), 3);
            for (k, g) in got.iter().enumerate() {
                let l = logits.get(k as i64);
                let count = |t: f64| l.gt(t).sum(Kind::Int64).int64_value(&[]) as u64;
                assert_eq!((g.above_hi, g.above_lo), (count(1.0), count(-1.0)));
                let full: Vec<bool> =
                    Vec::<u8>::try_from(l.gt(0.0).to_kind(Kind::Uint8).reshape([-1]))
                        .unwrap()
                        .into_iter()
                        .map(|v| v != 0)
                        .collect();
                match g.bbox {
                    None => assert!(full.iter().all(|&b| !b)),
                    Some([x0, y0, x1, y1]) => {
                        let (x0, y0, x1, y1) = (x0 as usize, y0 as usize, x1 as usize, y1 as usize);
                        let mut want = Vec::new();
                        for r in y0..=y1 {
                            want.extend_from_slice(
                                &full[r * w as usize + x0..=r * w as usize + x1],
                            );
                        }
                        assert_eq!(g.bits, want, "{h}x{w} mask {k}");
                        assert_eq!(
                            full.iter().filter(|&&b| b).count(),
                            want.iter().filter(|&&b| b).count()
                        );
                    }
                }
            }
        }
    }
}
