//! The package's input pipeline: RGB bytes to `[0, 1]` floats, and kornia's
//! `resize(img, max_side, side="long", antialias=True)` (a Gaussian blur before a downscale,
//! then bilinear interpolation with `align_corners = False`).

use mesa_core::{RgbImage, Size};
use tch::{Device, Tensor};

use crate::AlikedError;

/// `(1, 3, H, W)` f32 in [0, 1] on `device`: each byte `v` becomes `v / 255` computed in f64
/// and rounded to f32, as the package's `numpy_image_to_torch` does.
pub fn image_tensor(image: &RgbImage, device: Device) -> Result<Tensor, AlikedError> {
    let lut: Vec<f32> = (0..=255u32).map(|v| (v as f64 / 255.0) as f32).collect();
    let values: Vec<f32> = image.as_raw().iter().map(|&v| lut[v as usize]).collect();
    let (h, w) = (image.height() as i64, image.width() as i64);
    Ok(Tensor::f_from_slice(&values)?
        .f_view([1, h, w, 3])?
        .f_permute([0, 3, 1, 2])?
        .f_contiguous()?
        .f_to_device(device)?)
}

/// The size kornia's `resize(…, side="long")` gives an image of `size`: the longer side
/// becomes `max_side`, the other `int(max_side / aspect)` (or `int(max_side · aspect)`), with
/// `aspect = W / H` in f64 as Python computes it.
pub fn resized_size(size: Size, max_side: u32) -> Size {
    let (w, h) = (size.width as f64, size.height as f64);
    let aspect = w / h;
    let s = max_side as f64;
    if aspect < 1.0 {
        Size::new((s * aspect) as u32, max_side)
    } else {
        Size::new(max_side, (s / aspect) as u32)
    }
}

/// kornia's antialiased bilinear resize of a `(1, C, H, W)` f32 tensor to `to`.
pub fn resize_antialiased(x: &Tensor, to: Size) -> Result<Tensor, AlikedError> {
    let s = x.size();
    if s.len() != 4 {
        return Err(AlikedError::Input(format!(
            "resize: expected a (B, C, H, W) tensor, got shape {s:?}"
        )));
    }
    let (h, w) = (s[2], s[3]);
    let (oh, ow) = (to.height as i64, to.width as i64);
    if oh < 1 || ow < 1 {
        return Err(AlikedError::Input(format!(
            "cannot resize a {w}x{h} image to {ow}x{oh}"
        )));
    }
    let factors = (h as f64 / oh as f64, w as f64 / ow as f64);
    let mut x = x.shallow_clone();
    if factors.0.max(factors.1) > 1.0 {
        let sigma = |f: f64| ((f - 1.0) / 2.0).max(0.001);
        let (sy, sx) = (sigma(factors.0), sigma(factors.1));
        let ksize = |sig: f64, len: i64| {
            let k = (2.0 * 2.0 * sig).max(3.0) as i64;
            let k = if k % 2 == 1 { k } else { k + 1 };
            if len == 1 {
                1
            } else {
                k
            }
        };
        x = gaussian_blur(&x, (ksize(sy, h), ksize(sx, w)), (sy, sx))?;
    }
    Ok(x.f_upsample_bilinear2d([oh, ow], false, None::<f64>, None::<f64>)?)
}

/// kornia's `get_gaussian_kernel1d(k, sigma)` in f32 as kornia computes it:
/// `exp(−d / 2σ²)` with `d = (i − k/2)²` minus its minimum, divided by its sum.
fn gaussian_kernel(k: i64, sigma: f64) -> Result<Tensor, AlikedError> {
    let opts = (tch::Kind::Float, Device::Cpu);
    let x = Tensor::f_arange(k, opts)?.f_sub_scalar((k / 2) as f64)?;
    let dist = x.f_pow_tensor_scalar(2.0)?;
    let dist = dist.f_sub(&dist.f_min()?)?;
    let sigma = Tensor::f_from_slice(&[sigma as f32])?;
    let denominator = sigma.f_pow_tensor_scalar(2.0)?.f_mul_scalar(2.0)?;
    let gauss = dist.f_neg()?.f_div(&denominator)?.f_exp()?;
    Ok(gauss.f_div(&gauss.f_sum(tch::Kind::Float)?)?)
}

/// kornia's separable `gaussian_blur2d` with reflect borders: a vertical then a horizontal
/// depthwise pass.
fn gaussian_blur(x: &Tensor, ksize: (i64, i64), sigma: (f64, f64)) -> Result<Tensor, AlikedError> {
    let c = x.size()[1];
    let device = x.device();
    let (ky, kx) = ksize;
    let kernel = |k: i64, s: f64, shape: [i64; 4]| -> Result<Tensor, AlikedError> {
        Ok(gaussian_kernel(k, s)?
            .f_to_device(device)?
            .f_view(shape)?
            .f_expand([c, 1, shape[2], shape[3]], false)?
            .f_contiguous()?)
    };
    let (py, px) = (ky / 2, kx / 2);
    let padded = x.f_reflection_pad2d([px, px, py, py])?;
    let wx = kernel(kx, sigma.1, [1, 1, 1, kx])?;
    let wy = kernel(ky, sigma.0, [1, 1, ky, 1])?;
    let out = padded.f_conv2d::<Tensor>(&wx, None, [1, 1], [0, 0], [1, 1], c)?;
    Ok(out.f_conv2d::<Tensor>(&wy, None, [1, 1], [0, 0], [1, 1], c)?)
}

/// Checks that every value of `x` is finite.
pub(crate) fn check_finite(x: &Tensor, what: &str) -> Result<(), AlikedError> {
    if !mesa_tch::all_finite(x)? {
        return Err(AlikedError::Input(format!(
            "{what} contains NaN or infinite values"
        )));
    }
    Ok(())
}

/// Kind check of a caller's image tensor.
pub(crate) fn check_image_tensor(x: &Tensor) -> Result<(), AlikedError> {
    let s = x.size();
    if s.len() != 4 || s[0] != 1 || s[1] != 3 {
        return Err(AlikedError::Input(format!(
            "expected a (1, 3, H, W) image tensor, got shape {s:?}"
        )));
    }
    if !x.is_floating_point() {
        return Err(AlikedError::Input(format!(
            "the image tensor must be floating point in [0, 1], got {:?}",
            x.kind()
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Kind;

    #[test]
    fn resized_size_is_kornias() {
        assert_eq!(
            resized_size(Size::new(640, 480), 1024),
            Size::new(1024, 768)
        );
        assert_eq!(
            resized_size(Size::new(1296, 968), 1024),
            Size::new(1024, 764)
        );
        assert_eq!(
            resized_size(Size::new(480, 640), 1024),
            Size::new(768, 1024)
        );
        assert_eq!(
            resized_size(Size::new(1000, 1000), 1024),
            Size::new(1024, 1024)
        );
    }

    #[test]
    fn gaussian_kernel_is_normalised_and_symmetric() {
        let k = Vec::<f32>::try_from(gaussian_kernel(5, 1.3).unwrap()).unwrap();
        let s: f32 = k.iter().sum();
        assert!((s - 1.0).abs() < 1e-6);
        assert!((k[0] - k[4]).abs() < 1e-7 && (k[1] - k[3]).abs() < 1e-7 && k[2] > k[1]);
    }

    #[test]
    fn blur_keeps_a_constant_image_and_upscaling_does_not_blur() {
        let x = Tensor::full([1, 3, 10, 12], 0.25, (Kind::Float, Device::Cpu));
        let y = resize_antialiased(&x, Size::new(5, 4)).unwrap();
        assert_eq!(y.size(), [1, 3, 4, 5]);
        let err = (y - 0.25).abs().max().double_value(&[]);
        assert!(err < 1e-6, "{err}");
        let r = Tensor::rand([1, 3, 6, 8], (Kind::Float, Device::Cpu));
        let up = resize_antialiased(&r, Size::new(16, 12)).unwrap();
        let plain = r.upsample_bilinear2d([12, 16], false, None::<f64>, None::<f64>);
        assert_eq!((up - plain).abs().max().double_value(&[]), 0.0);
    }
}
