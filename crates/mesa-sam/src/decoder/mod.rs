//! SAM's prompt encoder (`modeling/prompt_encoder.py`) and mask decoder
//! (`modeling/mask_decoder.py`, `modeling/transformer.py`), in modules by job:
//!
//! * `prompt`: [`PromptEncoder`], points and boxes to sparse prompt embeddings, and the dense
//!   positional encoding of the embedding grid;
//! * `layers`: the decoder's layers with their weights (attention, two-way block, MLP) and
//!   their forward passes as the reference writes them;
//! * `factored`: the algebra [`MaskDecoder`] runs. The decoder runs a batch of prompts against
//!   one image embedding. The image side (embedding + dense prompt, positional encoding, and
//!   their projections) is the same for every prompt, so it is computed once (`ImageSide`);
//!   the prompt-dependent changes of the image tokens are kept as low-rank updates with
//!   LayerNorm row statistics (`KeyUpdate`) and later projections go through them (the
//!   reference repeats the embedding per prompt); the result is the same up to float
//!   rounding;
//! * `plain` (tests only): the decoder as the reference computes it (embedding repeated per
//!   prompt, transformer on full image tokens, transposed convolutions), and the test that the
//!   factored algebra agrees with it on random weights.

mod factored;
mod layers;
#[cfg(test)]
mod plain;
mod prompt;

use tch::{Device, Tensor};

use crate::encoder::{EMBED_DIM, EMBED_SIZE};
use crate::nn::LayerNorm;
use crate::SamError;
use mesa_tch::WeightStore;

pub(crate) use factored::ImageSide;
use factored::Up0Factors;
use layers::{Attention, Mlp3, TwoWayBlock};
pub use prompt::PromptEncoder;

/// Number of mask tokens: the single-mask token and the three multimask tokens.
pub const NUM_MASK_TOKENS: i64 = 4;
/// Attention heads of the two-way transformer.
const NUM_HEADS: i64 = 8;
/// Hidden width of the two-way blocks' MLP.
const MLP_DIM: i64 = 2048;
/// Internal downsampling of the cross attentions (256 → 128 channels).
const DOWNSAMPLE: i64 = 2;

/// Which masks the decoder returns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MaskOutput {
    /// The three multimask tokens (`multimask_output=True`).
    Multi,
    /// The single-mask token (`multimask_output=False`).
    Single,
    /// All four tokens, single-mask token first.
    All,
}

impl MaskOutput {
    /// The first mask token returned and the number of them.
    fn range(self) -> (i64, i64) {
        match self {
            MaskOutput::Multi => (1, 3),
            MaskOutput::Single => (0, 1),
            MaskOutput::All => (0, 4),
        }
    }
}

/// SAM's mask decoder (weights `mask_decoder.*`).
#[derive(Debug)]
pub struct MaskDecoder {
    output_tokens: Tensor,
    layers: [TwoWayBlock; 2],
    final_attn: Attention,
    norm_final: LayerNorm,
    /// Constants of [`MaskDecoder::upscale_first`].
    up0_fact: Up0Factors,
    up_norm_w: Tensor,
    up_norm_b: Tensor,
    /// Second transposed convolution as a `(64, [ei, ej, c])` matrix.
    up1_mat: Tensor,
    up1_b: Tensor,
    hyper: Vec<Mlp3>,
    iou_head: Mlp3,
}

impl MaskDecoder {
    pub(crate) fn load(w: &WeightStore) -> Result<Self, SamError> {
        let p = "mask_decoder";
        let iou_token = w.get(&format!("{p}.iou_token.weight"), &[1, EMBED_DIM])?;
        let mask_tokens = w.get(
            &format!("{p}.mask_tokens.weight"),
            &[NUM_MASK_TOKENS, EMBED_DIM],
        )?;
        let t = format!("{p}.transformer");
        let c4 = EMBED_DIM / 4;
        let c8 = EMBED_DIM / 8;
        let layers = [
            TwoWayBlock::load(w, &format!("{t}.layers.0"), true)?,
            TwoWayBlock::load(w, &format!("{t}.layers.1"), false)?,
        ];
        let up0_mat = w
            .get(
                &format!("{p}.output_upscaling.0.weight"),
                &[EMBED_DIM, c4, 2, 2],
            )?
            .f_permute([0, 2, 3, 1])?
            .f_reshape([EMBED_DIM, 4 * c4])?
            .f_contiguous()?;
        let up0_b = w.get(&format!("{p}.output_upscaling.0.bias"), &[c4])?;
        let up0_fact = Up0Factors::new(&layers, &up0_mat, &up0_b)?;
        Ok(Self {
            output_tokens: Tensor::f_cat(&[iou_token, mask_tokens], 0)?,
            layers,
            final_attn: Attention::load(w, &format!("{t}.final_attn_token_to_image"), DOWNSAMPLE)?,
            norm_final: LayerNorm::load(w, &format!("{t}.norm_final_attn"), EMBED_DIM)?,
            up0_fact,
            up_norm_w: w.get(&format!("{p}.output_upscaling.1.weight"), &[c4])?,
            up_norm_b: w.get(&format!("{p}.output_upscaling.1.bias"), &[c4])?,
            up1_mat: w
                .get(&format!("{p}.output_upscaling.3.weight"), &[c4, c8, 2, 2])?
                .f_permute([0, 2, 3, 1])?
                .f_reshape([c4, 4 * c8])?
                .f_contiguous()?,
            up1_b: w.get(&format!("{p}.output_upscaling.3.bias"), &[c8])?,
            hyper: (0..NUM_MASK_TOKENS)
                .map(|i| {
                    Mlp3::load(
                        w,
                        &format!("{p}.output_hypernetworks_mlps.{i}"),
                        EMBED_DIM,
                        EMBED_DIM,
                        c8,
                    )
                })
                .collect::<Result<_, _>>()?,
            iou_head: Mlp3::load(
                w,
                &format!("{p}.iou_prediction_head"),
                EMBED_DIM,
                256,
                NUM_MASK_TOKENS,
            )?,
        })
    }
}

/// `(1, 256, 64, 64)` check of an image embedding.
pub(crate) fn check_embedding(e: &Tensor, device: Device) -> Result<(), SamError> {
    let s = e.size();
    if s != [1, EMBED_DIM, EMBED_SIZE, EMBED_SIZE] {
        return Err(SamError::Input(format!(
            "an image embedding is (1, {EMBED_DIM}, {EMBED_SIZE}, {EMBED_SIZE}), got {s:?}"
        )));
    }
    if e.device() != device {
        return Err(SamError::Input(format!(
            "the image embedding is on {:?}, the model on {device:?}",
            e.device()
        )));
    }
    Ok(())
}
