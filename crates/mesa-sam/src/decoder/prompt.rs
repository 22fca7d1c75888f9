//! SAM's prompt encoder for points and boxes (`modeling/prompt_encoder.py`): random-Fourier
//! positional encodings of prompt coordinates plus learned point-type embeddings, and the
//! dense positional encoding of the 64 × 64 embedding grid.

use std::f64::consts::PI;

use tch::{Kind, Tensor};

use crate::encoder::{EMBED_DIM, EMBED_SIZE, IMAGE_SIZE};
use crate::SamError;
use mesa_tch::WeightStore;

/// SAM's prompt encoder for points and boxes (mask prompts are not supported).
#[derive(Debug)]
pub struct PromptEncoder {
    /// `positional_encoding_gaussian_matrix`: `(2, 128)`.
    gaussian: Tensor,
    point_embeddings: [Tensor; 4],
    not_a_point: Tensor,
    no_mask: Tensor,
    dense_pe: Tensor,
}

impl PromptEncoder {
    pub(crate) fn load(w: &WeightStore) -> Result<Self, SamError> {
        let p = "prompt_encoder";
        let gaussian = w.get(
            &format!("{p}.pe_layer.positional_encoding_gaussian_matrix"),
            &[2, EMBED_DIM / 2],
        )?;
        let pe = |i: usize| w.get(&format!("{p}.point_embeddings.{i}.weight"), &[1, EMBED_DIM]);
        let mut me = Self {
            point_embeddings: [pe(0)?, pe(1)?, pe(2)?, pe(3)?],
            not_a_point: w.get(&format!("{p}.not_a_point_embed.weight"), &[1, EMBED_DIM])?,
            no_mask: w.get(&format!("{p}.no_mask_embed.weight"), &[1, EMBED_DIM])?,
            dense_pe: Tensor::zeros([1], (Kind::Float, gaussian.device())),
            gaussian,
        };
        me.dense_pe = me.make_dense_pe()?;
        Ok(me)
    }

    /// Random-Fourier encoding of coordinates normalised to [0, 1]: `(..., 2)` → `(..., 256)`.
    fn pe_encoding(&self, coords: &Tensor) -> Result<Tensor, SamError> {
        let c = coords
            .f_to_kind(Kind::Float)?
            .f_mul_scalar(2.0)?
            .f_sub_scalar(1.0)?;
        let c = c.f_matmul(&self.gaussian)?.f_mul_scalar(2.0 * PI)?;
        Ok(Tensor::f_cat(&[c.f_sin()?, c.f_cos()?], -1)?)
    }

    fn make_dense_pe(&self) -> Result<Tensor, SamError> {
        let n = EMBED_SIZE;
        let dev = self.gaussian.device();
        let grid = Tensor::f_ones([n, n], (Kind::Float, dev))?;
        let y = grid
            .f_cumsum(0, None::<Kind>)?
            .f_sub_scalar(0.5)?
            .f_div_scalar(n as f64)?;
        let x = grid
            .f_cumsum(1, None::<Kind>)?
            .f_sub_scalar(0.5)?
            .f_div_scalar(n as f64)?;
        let pe = self.pe_encoding(&Tensor::f_stack(&[x, y], -1)?)?;
        Ok(pe.f_permute([2, 0, 1])?.f_unsqueeze(0)?.f_contiguous()?)
    }

    /// The positional encoding of the embedding grid, `(1, 256, 64, 64)` (`get_dense_pe`).
    pub fn dense_pe(&self) -> &Tensor {
        &self.dense_pe
    }

    /// Sparse embeddings `(B, N, 256)` of point prompts and/or boxes, in the encoder's input
    /// frame (1024² pixels).
    ///
    /// * `points`: coordinates `(B, N, 2)` (x, y; any float kind) and labels `(B, N)` (1
    ///   foreground, 0 background, −1 padding); a padding point is appended when there is no box.
    /// * `boxes`: `(B, 4)` XYXY.
    pub fn embed(
        &self,
        points: Option<(&Tensor, &Tensor)>,
        boxes: Option<&Tensor>,
    ) -> Result<Tensor, SamError> {
        let mut parts = Vec::new();
        if let Some((coords, labels)) = points {
            let cs = coords.size();
            if cs.len() != 3 || cs[2] != 2 || labels.size() != [cs[0], cs[1]] {
                return Err(SamError::Input(format!(
                    "points must be (B, N, 2) with labels (B, N), got {cs:?} and {:?}",
                    labels.size()
                )));
            }
            let dev = coords.device();
            let mut coords = coords.f_add_scalar(0.5)?;
            let mut labels = labels.f_to_kind(Kind::Int64)?;
            if boxes.is_none() {
                let pad_c = Tensor::f_zeros([cs[0], 1, 2], (coords.kind(), dev))?;
                let pad_l = Tensor::f_full([cs[0], 1], -1, (Kind::Int64, dev))?;
                coords = Tensor::f_cat(&[coords, pad_c], 1)?;
                labels = Tensor::f_cat(&[labels, pad_l], 1)?;
            }
            let pe = self.pe_encoding(&coords.f_div_scalar(IMAGE_SIZE as f64)?)?;
            let lab = labels.f_unsqueeze(-1)?;
            let pad = lab.f_eq(-1)?;
            let pe = pe.f_where_self(&pad.f_logical_not()?, &self.not_a_point.f_expand_as(&pe)?)?;
            let neg = lab.f_eq(0)?.f_to_kind(Kind::Float)?;
            let pos = lab.f_eq(1)?.f_to_kind(Kind::Float)?;
            let pe = pe
                .f_add(&neg.f_mul(&self.point_embeddings[0])?)?
                .f_add(&pos.f_mul(&self.point_embeddings[1])?)?;
            parts.push(pe);
        }
        if let Some(b) = boxes {
            let bs = b.size();
            if bs.len() != 2 || bs[1] != 4 {
                return Err(SamError::Input(format!("boxes must be (B, 4), got {bs:?}")));
            }
            let c = b.f_add_scalar(0.5)?.f_reshape([-1, 2, 2])?;
            let pe = self.pe_encoding(&c.f_div_scalar(IMAGE_SIZE as f64)?)?;
            let corners =
                Tensor::f_cat(&[&self.point_embeddings[2], &self.point_embeddings[3]], 0)?;
            parts.push(pe.f_add(&corners.f_unsqueeze(0)?)?);
        }
        if parts.is_empty() {
            return Err(SamError::Input("a prompt needs points or a box".into()));
        }
        if parts.len() == 2 && parts[0].size()[0] != parts[1].size()[0] {
            return Err(SamError::Input(format!(
                "points and boxes have different batch sizes ({} and {})",
                parts[0].size()[0],
                parts[1].size()[0]
            )));
        }
        Ok(Tensor::f_cat(&parts, 1)?)
    }

    /// The dense prompt embedding used when no mask is given (`no_mask_embed`),
    /// `(1, 256, 1, 1)`.
    pub(crate) fn no_mask_dense(&self) -> Result<Tensor, SamError> {
        Ok(self.no_mask.f_view([1, EMBED_DIM, 1, 1])?)
    }
}
