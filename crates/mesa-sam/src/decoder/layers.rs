//! The mask decoder's layers with their weights (`modeling/transformer.py`,
//! `modeling/mask_decoder.py`): the two-way transformer's attention and block, and the MLP of
//! the output heads, with the forward passes the factored algebra and the plain form share,
//! written as the reference writes them.

use tch::{Kind, Tensor};

use super::{DOWNSAMPLE, MLP_DIM, NUM_HEADS};
use crate::encoder::EMBED_DIM;
use crate::nn::{LayerNorm, Linear};
use crate::SamError;
use mesa_tch::WeightStore;

/// The two-way transformer's `Attention` (with optional internal downsampling).
#[derive(Debug)]
pub(super) struct Attention {
    pub(super) q: Linear,
    pub(super) k: Linear,
    pub(super) v: Linear,
    pub(super) out: Linear,
    /// Channels inside the attention (`256 / downsample`), split over [`NUM_HEADS`] heads.
    pub(super) internal: i64,
}

impl Attention {
    pub(super) fn load(w: &WeightStore, p: &str, downsample: i64) -> Result<Self, SamError> {
        let internal = EMBED_DIM / downsample;
        Ok(Self {
            q: Linear::load(w, &format!("{p}.q_proj"), EMBED_DIM, internal)?,
            k: Linear::load(w, &format!("{p}.k_proj"), EMBED_DIM, internal)?,
            v: Linear::load(w, &format!("{p}.v_proj"), EMBED_DIM, internal)?,
            out: Linear::load(w, &format!("{p}.out_proj"), internal, EMBED_DIM)?,
            internal,
        })
    }

    /// `(B, N, internal)` → per-head `(B, H, N, ch)` (`_separate_heads`).
    pub(super) fn heads(&self, x: &Tensor) -> Result<Tensor, SamError> {
        let s = x.size();
        Ok(
            x.f_reshape([s[0], s[1], NUM_HEADS, self.internal / NUM_HEADS])?
                .f_transpose(1, 2)?,
        )
    }

    /// Attention of `q` over `k`/`v` (batch dimensions broadcast: a batch-1 side is shared).
    pub(super) fn forward(&self, q: &Tensor, k: &Tensor, v: &Tensor) -> Result<Tensor, SamError> {
        let q = self.heads(&self.q.forward(q)?)?;
        let k = self.heads(&self.k.forward(k)?)?;
        let v = self.heads(&self.v.forward(v)?)?;
        let c = (self.internal / NUM_HEADS) as f64;
        let attn = q
            .f_matmul(&k.f_transpose(-2, -1)?)?
            .f_div_scalar(c.sqrt())?
            .f_softmax(-1, Kind::Float)?;
        let out = attn.f_matmul(&v)?.f_transpose(1, 2)?;
        let s = out.size();
        Ok(self
            .out
            .forward(&out.f_reshape([s[0], s[1], self.internal])?)?)
    }

    /// Per-head projection weights `(heads, c_per_head, 256)` of a `(internal, 256)` weight.
    pub(super) fn per_head(w: &Tensor, internal: i64) -> Result<Tensor, SamError> {
        Ok(w.f_view([NUM_HEADS, internal / NUM_HEADS, EMBED_DIM])?)
    }
}

/// `TwoWayAttentionBlock`: token self-attention, token-to-image attention, MLP, then
/// image-to-token attention (the image tokens' update, normalised by `norm4`).
#[derive(Debug)]
pub(super) struct TwoWayBlock {
    pub(super) self_attn: Attention,
    pub(super) norm1: LayerNorm,
    pub(super) t2i: Attention,
    pub(super) norm2: LayerNorm,
    pub(super) lin1: Linear,
    pub(super) lin2: Linear,
    pub(super) norm3: LayerNorm,
    pub(super) norm4: LayerNorm,
    pub(super) i2t: Attention,
    pub(super) skip_first_pe: bool,
}

impl TwoWayBlock {
    pub(super) fn load(w: &WeightStore, p: &str, skip_first_pe: bool) -> Result<Self, SamError> {
        Ok(Self {
            self_attn: Attention::load(w, &format!("{p}.self_attn"), 1)?,
            norm1: LayerNorm::load(w, &format!("{p}.norm1"), EMBED_DIM)?,
            t2i: Attention::load(w, &format!("{p}.cross_attn_token_to_image"), DOWNSAMPLE)?,
            norm2: LayerNorm::load(w, &format!("{p}.norm2"), EMBED_DIM)?,
            lin1: Linear::load(w, &format!("{p}.mlp.lin1"), EMBED_DIM, MLP_DIM)?,
            lin2: Linear::load(w, &format!("{p}.mlp.lin2"), MLP_DIM, EMBED_DIM)?,
            norm3: LayerNorm::load(w, &format!("{p}.norm3"), EMBED_DIM)?,
            norm4: LayerNorm::load(w, &format!("{p}.norm4"), EMBED_DIM)?,
            i2t: Attention::load(w, &format!("{p}.cross_attn_image_to_token"), DOWNSAMPLE)?,
            skip_first_pe,
        })
    }

    /// The block's first step, on the tokens alone: self-attention (with the prompt PE unless
    /// `skip_first_pe`), residual, `norm1`.
    pub(super) fn self_attention(
        &self,
        queries: &Tensor,
        query_pe: &Tensor,
    ) -> Result<Tensor, SamError> {
        let queries = if self.skip_first_pe {
            self.self_attn.forward(queries, queries, queries)?
        } else {
            let q = queries.f_add(query_pe)?;
            queries.f_add(&self.self_attn.forward(&q, &q, queries)?)?
        };
        Ok(self.norm1.forward(&queries)?)
    }

    /// The token-to-image attention's residual and `norm2`, then the MLP with its residual
    /// and `norm3`: the tokens after the block's second and third steps, given the attention
    /// output `attn` for `queries`.
    pub(super) fn token_mlp(&self, queries: &Tensor, attn: &Tensor) -> Result<Tensor, SamError> {
        let queries = self.norm2.forward(&queries.f_add(attn)?)?;
        let mlp = self.lin2.forward(&self.lin1.forward(&queries)?.f_relu()?)?;
        Ok(self.norm3.forward(&queries.f_add(&mlp)?)?)
    }
}

/// A 3-layer MLP with ReLU between layers (`MLP` of `mask_decoder.py`).
#[derive(Debug)]
pub(super) struct Mlp3 {
    layers: [Linear; 3],
}

impl Mlp3 {
    pub(super) fn load(
        w: &WeightStore,
        p: &str,
        cin: i64,
        hidden: i64,
        cout: i64,
    ) -> Result<Self, SamError> {
        Ok(Self {
            layers: [
                Linear::load(w, &format!("{p}.layers.0"), cin, hidden)?,
                Linear::load(w, &format!("{p}.layers.1"), hidden, hidden)?,
                Linear::load(w, &format!("{p}.layers.2"), hidden, cout)?,
            ],
        })
    }

    pub(super) fn forward(&self, x: &Tensor) -> Result<Tensor, SamError> {
        let x = self.layers[0].forward(x)?.f_relu()?;
        let x = self.layers[1].forward(&x)?.f_relu()?;
        Ok(self.layers[2].forward(&x)?)
    }
}
