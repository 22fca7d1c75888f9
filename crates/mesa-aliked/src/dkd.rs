//! Differentiable keypoint detection (DKD) at inference: non-maximum suppression of the score
//! map, selection by threshold or top-k, and the sub-pixel soft-argmax refinement inside each
//! keypoint's window (ALIKED, Zhao et al. 2023, §III-B; the package's `DKD`).

use tch::{Kind, Tensor};

use crate::AlikedError;

use mesa_tch::{GRID_BILINEAR, GRID_ZEROS};
/// The package's soft-argmax temperature.
const TEMPERATURE: f64 = 0.1;
/// The package's cap on keypoints in threshold mode without `max_keypoints`.
pub const N_LIMIT_MAX: usize = 20_000;

/// How keypoints are selected from the suppressed score map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Selection {
    /// Every local maximum above the threshold (or, when none is, above the map's mean), the
    /// `limit` best of them when there are more, in raster order otherwise.
    Threshold {
        /// Score threshold, > 0.
        threshold: f32,
        /// At most this many keypoints.
        limit: usize,
    },
    /// Every local maximum above the map's mean (the package's threshold ≤ 0 without a
    /// keypoint budget), at most `limit`.
    AboveMean {
        /// At most this many keypoints.
        limit: usize,
    },
    /// The `k` highest suppressed scores, best first (all pixels when the map has fewer; the
    /// package's `torch.topk` would raise there).
    TopK(usize),
}

/// Keypoints of one image in the score map's normalised frame.
#[derive(Debug)]
pub struct Detections {
    /// `(N, 2)` f32: `(x, y)` in [−1, 1], `−1` the first pixel's centre and `1` the last's
    /// (align-corners convention).
    pub keypoints: Tensor,
    /// `(N,)` f32: the score map sampled bilinearly at each keypoint.
    pub scores: Tensor,
}

/// `simple_nms`: keeps the scores that are the maximum of their `(2r + 1)²` window, then twice
/// adds maxima that are not within reach of a kept one.
pub fn simple_nms(scores: &Tensor, radius: i64) -> Result<Tensor, AlikedError> {
    let k = 2 * radius + 1;
    let pool = |t: &Tensor| t.f_max_pool2d([k, k], [1, 1], [radius, radius], [1, 1], false);
    let zeros = scores.f_zeros_like()?;
    let mut max_mask = scores.f_eq_tensor(&pool(scores)?)?;
    for _ in 0..2 {
        let supp_mask = pool(&max_mask.f_to_kind(Kind::Float)?)?.f_gt(0.0)?;
        let supp_scores = zeros.f_where_self(&supp_mask, scores)?;
        let new_max = supp_scores.f_eq_tensor(&pool(&supp_scores)?)?;
        max_mask = max_mask.f_logical_or(&new_max.f_logical_and(&supp_mask.f_logical_not()?)?)?;
    }
    Ok(scores.f_where_self(&max_mask, &zeros)?)
}

/// DKD on a `(1, 1, H, W)` score map with NMS radius `radius` (another shape is
/// [`AlikedError::Input`]).
pub fn detect(
    score_map: &Tensor,
    radius: i64,
    selection: Selection,
) -> Result<Detections, AlikedError> {
    let s = score_map.size();
    if s.len() != 4 || s[0] != 1 || s[1] != 1 {
        return Err(AlikedError::Input(format!(
            "the score map must be (1, 1, H, W), got {s:?}"
        )));
    }
    let (h, w) = (s[2], s[3]);
    let device = score_map.device();
    let nms = simple_nms(score_map, radius)?;
    // Borders of width `radius` hold no keypoint.
    for (dim, len) in [(2, h), (3, w)] {
        let r = radius.min(len);
        let _ = nms.f_narrow(dim, 0, r)?.f_fill_(0.0)?;
        let _ = nms.f_narrow(dim, len - r, r)?.f_fill_(0.0)?;
    }
    let flat_nms = nms.f_view([-1])?;
    let flat_scores = score_map.f_reshape([-1])?;
    let indices = match selection {
        Selection::TopK(k) => {
            let k = (k as i64).min(h * w);
            flat_nms.f_topk(k, 0, true, true)?.1
        }
        Selection::Threshold { threshold, limit } => {
            let mut mask = flat_nms.f_gt(threshold as f64)?;
            if mask.f_sum(Kind::Int64)?.f_int64_value(&[])? == 0 {
                mask = above_mean(&flat_nms, &flat_scores)?;
            }
            limited(&mask, &flat_scores, limit)?
        }
        Selection::AboveMean { limit } => {
            limited(&above_mean(&flat_nms, &flat_scores)?, &flat_scores, limit)?
        }
    };
    let n = indices.size()[0];
    let opts = (Kind::Float, device);
    if n == 0 {
        return Ok(Detections {
            keypoints: Tensor::f_zeros([0, 2], opts)?,
            scores: Tensor::f_zeros([0], opts)?,
        });
    }

    // The (2r + 1)² window of each keypoint, read from the zero-padded map (the values
    // `nn.Unfold(kernel, padding=r)` gives, for the selected pixels only).
    let k = 2 * radius + 1;
    let padded_w = w + 2 * radius;
    let padded = score_map
        .f_constant_pad_nd([radius, radius, radius, radius])?
        .f_reshape([-1])?;
    let ix = indices.f_remainder(w)?;
    let iy = indices.f_div_scalar_mode(w, "trunc")?;
    let win = Tensor::f_arange(k, (Kind::Int64, device))?;
    let win_y = win.f_repeat_interleave_self_int(k, None, None)?;
    let win_x = win.f_repeat([k])?;
    let at = iy
        .f_view([n, 1])?
        .f_add(&win_y.f_view([1, k * k])?)?
        .f_mul_scalar(padded_w)?
        .f_add(&ix.f_view([n, 1])?.f_add(&win_x.f_view([1, k * k])?)?)?;
    let patch = padded
        .f_index_select(0, &at.f_view([-1])?)?
        .f_view([n, k * k])?;

    // Soft-argmax: offsets (x, y) of the window weighted by exp((s − max) / T).
    let grid = Tensor::f_linspace(-radius as f64, radius as f64, k, opts)?;
    let hw_grid = Tensor::f_stack(
        &[
            grid.f_repeat([k])?,
            grid.f_repeat_interleave_self_int(k, None, None)?,
        ],
        1,
    )?;
    let max_v = patch.f_amax([1].as_slice(), true)?;
    let x_exp = patch.f_sub(&max_v)?.f_div_scalar(TEMPERATURE)?.f_exp()?;
    let residual = x_exp.f_matmul(&hw_grid)?.f_div(&x_exp.f_sum_dim_intlist(
        [1].as_slice(),
        true,
        None::<Kind>,
    )?)?;
    let xy_nms = Tensor::f_stack(&[ix, iy], 1)?;
    let wh = Tensor::f_from_slice(&[w - 1, h - 1])?.f_to_device(device)?;
    let keypoints = xy_nms
        .f_add(&residual)?
        .f_div(&wh)?
        .f_mul_scalar(2.0)?
        .f_sub_scalar(1.0)?;
    let scores = score_map
        .f_grid_sampler(
            &keypoints.f_view([1, 1, -1, 2])?,
            GRID_BILINEAR,
            GRID_ZEROS,
            true,
        )?
        .f_view([-1])?;
    Ok(Detections { keypoints, scores })
}

/// `nms > mean(scores)` (the package's fallback threshold).
fn above_mean(flat_nms: &Tensor, flat_scores: &Tensor) -> Result<Tensor, AlikedError> {
    let mean = flat_scores.f_mean(Kind::Float)?;
    Ok(flat_nms.f_gt_tensor(&mean)?)
}

/// Indices of `mask` in raster order, or the `limit` best by score (best first) when more.
fn limited(mask: &Tensor, flat_scores: &Tensor, limit: usize) -> Result<Tensor, AlikedError> {
    let indices = mask.f_nonzero()?.f_select(1, 0)?;
    let n = indices.size()[0];
    if n as usize <= limit {
        return Ok(indices);
    }
    let kpt_scores = flat_scores.f_index_select(0, &indices)?;
    let (_, order) = kpt_scores.f_sort(0, true)?;
    Ok(indices.f_index_select(0, &order.f_narrow(0, 0, limit as i64)?)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    fn map(values: &[f32], h: i64, w: i64) -> Tensor {
        Tensor::from_slice(values).view([1, 1, h, w])
    }

    #[test]
    fn nms_keeps_isolated_maxima_only() {
        let mut v = vec![0.0f32; 100];
        v[3 * 10 + 3] = 0.9;
        v[3 * 10 + 4] = 0.5; // next to a larger one: suppressed
        v[7 * 10 + 7] = 0.6;
        let out = simple_nms(&map(&v, 10, 10), 2).unwrap();
        let o = Vec::<f32>::try_from(out.view([-1])).unwrap();
        let kept: Vec<usize> = (0..100).filter(|&i| o[i] > 0.0).collect();
        assert_eq!(kept, [33, 77]);
    }

    #[test]
    fn a_symmetric_peak_is_found_at_its_centre() {
        // A peak at (5, 4) with symmetric neighbours: the soft-argmax residual is zero.
        let (h, w) = (9i64, 11i64);
        let mut v = vec![0.01f32; (h * w) as usize];
        let put = |v: &mut Vec<f32>, x: i64, y: i64, s: f32| v[(y * w + x) as usize] = s;
        put(&mut v, 5, 4, 0.9);
        for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
            put(&mut v, 5 + dx, 4 + dy, 0.5);
        }
        let d = detect(
            &map(&v, h, w),
            2,
            Selection::Threshold {
                threshold: 0.2,
                limit: 10,
            },
        )
        .unwrap();
        let k = Vec::<f32>::try_from(d.keypoints.view([-1])).unwrap();
        assert_eq!(k.len(), 2);
        let x = (k[0] + 1.0) / 2.0 * (w - 1) as f32;
        let y = (k[1] + 1.0) / 2.0 * (h - 1) as f32;
        assert!((x - 5.0).abs() < 1e-4 && (y - 4.0).abs() < 1e-4, "{x} {y}");
        let s = Vec::<f32>::try_from(d.scores).unwrap();
        assert!((s[0] - 0.9).abs() < 1e-4, "{s:?}");
    }

    #[test]
    fn an_asymmetric_peak_moves_towards_the_larger_neighbour() {
        let (h, w) = (9i64, 9i64);
        let mut v = vec![0.0f32; 81];
        v[(4 * w + 4) as usize] = 0.9;
        v[(4 * w + 5) as usize] = 0.8;
        let d = detect(&map(&v, h, w), 2, Selection::TopK(1)).unwrap();
        let k = Vec::<f32>::try_from(d.keypoints.view([-1])).unwrap();
        let x = (k[0] + 1.0) / 2.0 * 8.0;
        // Weights exp(0) and exp(-1) over the window: x = 4 + e⁻¹ / (1 + e⁻¹ + 23 e⁻⁹).
        let e1 = (-1f32).exp();
        let e9 = (-9f32).exp();
        let want = 4.0 + e1 / (1.0 + e1 + 23.0 * e9);
        assert!((x - want).abs() < 1e-4, "{x} vs {want}");
    }

    #[test]
    fn the_limit_keeps_the_best_and_threshold_falls_back_to_the_mean() {
        let (h, w) = (20i64, 20i64);
        let mut v = vec![0.0f32; 400];
        let peaks = [
            (4, 4, 0.15f32),
            (10, 4, 0.12),
            (4, 12, 0.18),
            (14, 14, 0.11),
        ];
        for &(x, y, s) in &peaks {
            v[(y * w + x) as usize] = s;
        }
        // Nothing above 0.2: every local maximum above the mean, in raster order.
        let sel = Selection::Threshold {
            threshold: 0.2,
            limit: 10,
        };
        let d = detect(&map(&v, h, w), 2, sel).unwrap();
        assert_eq!(d.keypoints.size()[0], 4);
        let d = detect(
            &map(&v, h, w),
            2,
            Selection::Threshold {
                threshold: 0.2,
                limit: 2,
            },
        )
        .unwrap();
        let s = Vec::<f32>::try_from(d.scores).unwrap();
        assert_eq!(s.len(), 2);
        assert!(
            (s[0] - 0.18).abs() < 1e-6 && (s[1] - 0.15).abs() < 1e-6,
            "{s:?}"
        );
        let none = detect(
            &Tensor::zeros([1, 1, 8, 8], (Kind::Float, Device::Cpu)),
            2,
            sel,
        )
        .unwrap();
        assert_eq!(none.keypoints.size(), [0, 2]);
    }
}
