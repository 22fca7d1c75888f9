//! The sparse deformable descriptor head (SDDH; ALIKED, Zhao et al. 2023, §III-C): for each
//! keypoint, `M` sample positions are predicted from the feature patch around it, the feature
//! map is sampled there, and the samples are aggregated by `M` learned `dim × dim` matrices
//! into one L2-normalised descriptor (the package's `SDDH` without mask, `conv2D = False`).

use tch::{Kind, Tensor};

use crate::model::{normalize, Conv};
use crate::AlikedError;
use mesa_tch::WeightStore;

use mesa_tch::{GRID_BILINEAR, GRID_ZEROS};

/// The descriptor head's weights.
#[derive(Debug)]
pub struct Sddh {
    kernel: i64,
    n_pos: i64,
    offset_conv0: Conv,
    offset_conv2: Conv,
    sf_conv: Conv,
    /// `(M, dim, dim)`.
    agg_weights: Tensor,
}

impl Sddh {
    pub(crate) fn load(
        ws: &WeightStore,
        dim: i64,
        kernel: i64,
        n_pos: i64,
    ) -> Result<Self, AlikedError> {
        let ch = 2 * n_pos;
        Ok(Self {
            kernel,
            n_pos,
            offset_conv0: Conv::load(ws, "desc_head.offset_conv.0", ch, dim, kernel, 0, true)?,
            offset_conv2: Conv::load(ws, "desc_head.offset_conv.2", ch, ch, 1, 0, true)?,
            sf_conv: Conv::load(ws, "desc_head.sf_conv", dim, dim, 1, 0, false)?,
            agg_weights: ws.get("desc_head.agg_weights", &[n_pos, dim, dim])?,
        })
    }

    /// Descriptors `(N, dim)` of the keypoints `(N, 2)` (normalised, align-corners frame of
    /// the map) on the feature map `(1, dim, H, W)`.
    pub fn forward(&self, features: &Tensor, keypoints: &Tensor) -> Result<Tensor, AlikedError> {
        let s = features.size();
        if s.len() != 4 || s[0] != 1 || keypoints.dim() != 2 {
            return Err(AlikedError::Input(format!(
                "descriptor head: features must be (1, C, H, W) and keypoints (N, 2), got {s:?} \
                 and {:?}",
                keypoints.size()
            )));
        }
        let (c, h, w) = (s[1], s[2], s[3]);
        let n = keypoints.size()[0];
        let device = features.device();
        if n == 0 {
            return Ok(Tensor::f_zeros([0, c], (Kind::Float, device))?);
        }
        let ps = self.kernel;
        if w < ps + 1 || h < ps + 1 {
            return Err(AlikedError::Input(format!(
                "feature map of {w}x{h} is too small for the {ps}x{ps} descriptor patches"
            )));
        }
        let wh = Tensor::f_from_slice(&[w - 1, h - 1])?
            .f_to_device(device)?
            .f_view([1, 2])?;
        let max_offset = h.max(w) as f64 / 4.0;
        // Keypoints in map pixels.
        let kpts_wh = keypoints.f_div_scalar(2.0)?.f_add_scalar(0.5)?.f_mul(&wh)?;

        // `get_patches`: the ps × ps window whose corner is the truncated pixel minus
        // (ps / 2 − 1), clamped inside the map.
        let corner = kpts_wh
            .f_to_kind(Kind::Int64)?
            .f_sub_scalar(ps as f64 / 2.0)?
            .f_add_scalar(1.0)?
            .f_to_kind(Kind::Int64)?;
        let cx = corner.f_select(1, 0)?.f_clamp(0, w - 1 - ps)?;
        let cy = corner.f_select(1, 1)?.f_clamp(0, h - 1 - ps)?;
        let win = Tensor::f_arange(ps, (Kind::Int64, device))?;
        let win_y = win.f_repeat_interleave_self_int(ps, None, None)?;
        let win_x = win.f_repeat([ps])?;
        let at = cy
            .f_view([n, 1])?
            .f_add(&win_y.f_view([1, ps * ps])?)?
            .f_mul_scalar(w)?
            .f_add(&cx.f_view([n, 1])?.f_add(&win_x.f_view([1, ps * ps])?)?)?;
        let patch = features
            .f_reshape([c, h * w])?
            .f_index_select(1, &at.f_view([-1])?)?
            .f_view([c, n, ps, ps])?
            .f_permute([1, 0, 2, 3])?;

        let offset = self
            .offset_conv2
            .forward(&self.offset_conv0.forward(&patch)?.f_selu()?)?
            .f_clamp(-max_offset, max_offset)?;
        // (N, 2M, 1, 1) → (N, M, 2)
        let offset = offset.f_view([n, 2, self.n_pos])?.f_permute([0, 2, 1])?;
        let pos = kpts_wh
            .f_unsqueeze(1)?
            .f_add(&offset)?
            .f_mul_scalar(2.0)?
            .f_div(&wh.f_view([1, 1, 2])?)?
            .f_sub_scalar(1.0)?
            .f_reshape([1, n * self.n_pos, 1, 2])?;
        let sampled = features
            .f_grid_sampler(&pos, GRID_BILINEAR, GRID_ZEROS, true)?
            .f_reshape([c, n, self.n_pos, 1])?
            .f_permute([1, 0, 2, 3])?;
        let sampled = self
            .sf_conv
            .forward(&sampled)?
            .f_selu()?
            .f_squeeze_dim(-1)?;
        let descs = Tensor::f_einsum("ncp,pcd->nd", &[&sampled, &self.agg_weights], None::<i64>)?;
        normalize(&descs, 1)
    }
}
