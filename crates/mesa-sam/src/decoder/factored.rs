//! The factored algebra of the mask decoder: the reference's `predict_masks` for a batch of
//! prompts on one image, rewritten for speed (the automatic mask generator runs hundreds of
//! prompts per image).
//!
//! * The image side (embedding + dense prompt, positional encoding, and their projections) is
//!   the same for every prompt, so it is computed once ([`ImageSide`]).
//! * The prompt-dependent changes of the image tokens are kept as low-rank updates with
//!   LayerNorm row statistics ([`KeyUpdate`]): block i changes the image tokens to
//!   `keysᵢ = LN(keysᵢ₋₁ + PᵢᵀVᵢ + bᵢ)` with `LN(x) = r ⊙ (x − μ)Γ + β` and `PᵢᵀVᵢ` of rank
//!   H·T = 56; later projections go through the ranks and the per-position statistics instead
//!   of the 256 channels per prompt ([`FirstKeys`], [`MaskDecoder::upscale_first`]).
//! * Projections move to the side with fewer rows (`q·(W_k x) = (W_kᵀ q)·x`, `W_o Σ P v =
//!   Σ P (W_o v)`), and constants over image positions are dropped where a softmax over
//!   positions cancels them.
//! * The upscaling's two transposed convolutions (stride 2, kernel 2, no overlap) are matrix
//!   products per pixel, channels last.
//!
//! Same values as the plain form (`super::plain`, tests only) up to float rounding.

use tch::{Device, Kind, Tensor};

use super::layers::{Attention, TwoWayBlock};
use super::{MaskDecoder, MaskOutput, NUM_HEADS, NUM_MASK_TOKENS};
use crate::encoder::{EMBED_DIM, EMBED_SIZE};
use crate::nn::LN2D_EPS;
use crate::SamError;

/// Prompts run through the transformer at once: its largest temporaries are ~4 MB per
/// prompt, and glibc maps (and page-faults) every allocation above 32 MB afresh, which cost
/// more than the arithmetic at larger chunks.
const PROMPT_CHUNK: i64 = 4;
/// Prompts upscaled at once (~12 MB per prompt; small for the same reason).
const UPSCALE_CHUNK: i64 = 2;

impl Attention {
    /// The token-to-image attention ([`Attention::forward`] with token queries `q`
    /// `(B, T, 256)`) on image tokens given by the first block's update
    /// `keys₁ = r₁ ⊙ (src + P₁ᵀV₁ + b₁ − μ₁)Γ₁ + β₁` (keys `keys₁ + pos`, values `keys₁`),
    /// without the 256 channels of `keys₁` per prompt: the shared `src` and `pos` are projected
    /// once (`src·(W_kΓ₁)ᵀ`, `pos·W_kᵀ`, `src·(W_vΓ₁)ᵀ`), the update through its 56 ranks
    /// (`P₁ᵀ·(V₁(W_kΓ₁)ᵀ q)`), the row statistics as per-position factors. The constant
    /// `q·(W_kβ₁ + b_k)` is dropped (it cancels in the softmax over positions). Same values up
    /// to float rounding.
    fn tokens_to_image_factored(&self, q: &Tensor, f: &FirstKeys) -> Result<Tensor, SamError> {
        let s = q.size();
        let (b, t) = (s[0], s[1]);
        let ch = self.internal / NUM_HEADS;
        let l = f.side.src.size()[1];
        let u = f.update;
        let qh = self.heads(&self.q.forward(q)?)?; // (B, H, T, ch)
        let wvg = self.v.weight.f_mul(f.gamma)?;
        let (r1, mu1) = u.per_position()?;
        let inner = f
            .scores(&qh, &self.k.weight, None, &f.side.t2i_ks, &f.side.t2i_kp)?
            .f_view([b, NUM_HEADS, t, l])?;
        let p = inner
            .f_div_scalar((ch as f64).sqrt())?
            .f_softmax(-1, Kind::Float)?;
        // Values: Σ_r p r₁ (src_r(W_vΓ₁)ᵀ + P₁ᵀ_r V₁(W_vΓ₁)ᵀ + b₁(W_vΓ₁)ᵀ − μ₁ (W_vΓ₁)·1)
        // + W_vβ₁ + b_v.
        let pr = p.f_mul(&r1)?; // (B, H, T, L)
        let mut out = head_matmul(&pr, &f.side.t2i_vs.f_transpose(2, 3)?)?;
        add_update_values(&mut out, &pr, u, &wvg, f.b1, &mu1)?;
        self.values_out(out, f.beta)
    }

    /// The token-to-image attention on the image tokens after the second block,
    /// `keys₂ = r₂ ⊙ (keys₁ + P₂ᵀV₂ + b₂ − μ₂)Γ₂ + β₂` with `keys₁` as in
    /// [`Attention::tokens_to_image_factored`] (keys `keys₂ + pos`, values `keys₂`): the same
    /// expansion one level deeper, through the 2 × 56 ranks of both updates and the shared
    /// projections `src·(W_kΓ₂Γ₁)ᵀ`, `pos·W_kᵀ`, `src·(W_vΓ₂Γ₁)ᵀ` of [`ImageSide`]. The constant
    /// `q·(W_kβ₂ + b_k)` is dropped (it cancels in the softmax). Same values up to float
    /// rounding.
    fn tokens_to_image_factored2(
        &self,
        q: &Tensor,
        f: &FirstKeys,
        u2: &KeyUpdate,
        second: &TwoWayBlock,
    ) -> Result<Tensor, SamError> {
        let ch = self.internal / NUM_HEADS;
        let u1 = f.update;
        let (g2, beta2, b2) = (
            &second.norm4.weight,
            &second.norm4.bias,
            &second.i2t.out.bias,
        );
        let (r1, mu1) = u1.per_position()?;
        let (r2, mu2) = u2.per_position()?;
        let beta1_b2 = f.beta.f_add(b2)?;
        let qh = self.heads(&self.q.forward(q)?)?; // (B, H, T, ch)
        let wk2 = self.k.weight.f_mul(g2)?;
        let wk12 = wk2.f_mul(f.gamma)?;
        let mut sc = head_matmul(&qh, &f.side.fin_ks)?;
        add_update_scores(&mut sc, &qh, u1, &wk12, Some(f.b1), &mu1)?;
        let _ = sc.f_mul_(&r1)?;
        let _ = sc.f_add_(&head_dot(&qh, wk2.f_mv(&beta1_b2)?)?)?;
        add_update_scores(&mut sc, &qh, u2, &wk2, None, &mu2)?;
        let _ = sc.f_mul_(&r2)?;
        let _ = sc.f_add_(&head_matmul(&qh, &f.side.fin_kp)?)?;
        let p = sc
            .f_div_scalar((ch as f64).sqrt())?
            .f_softmax(-1, Kind::Float)?; // (B, H, T, L)
        let wv2 = self.v.weight.f_mul(g2)?;
        let wv12 = wv2.f_mul(f.gamma)?;
        let pr2 = p.f_mul(&r2)?;
        let pr12 = pr2.f_mul(&r1)?;
        let mut out = head_matmul(&pr12, &f.side.fin_vs.f_transpose(2, 3)?)?;
        add_update_values(&mut out, &pr12, u1, &wv12, f.b1, &mu1)?;
        add_update_values(&mut out, &pr2, u2, &wv2, &beta1_b2, &mu2)?;
        self.values_out(out, beta2)
    }

    /// The attention output from its per-head values `out` `(B, H, T, ch)` over normalised
    /// image tokens `LN(x)·Γ + β`, computed without their `W_vβ + b_v` (the attention weights
    /// sum to 1 over positions, so it is added once): heads merged, then `out_proj`.
    fn values_out(&self, mut out: Tensor, beta: &Tensor) -> Result<Tensor, SamError> {
        let s = out.size();
        let (b, t) = (s[0], s[2]);
        let _ = out.f_add_(&head_row(self.v.weight.f_mv(beta)?.f_add(&self.v.bias)?)?)?;
        let out = out.f_transpose(1, 2)?.f_reshape([b, t, self.internal])?;
        Ok(self.out.forward(&out)?)
    }

    /// Image queries (`xq` = keys + PE, `(B, L, 256)` or `(1, L, 256)` shared) attending to
    /// the tokens (`k`, `v`: `(B, T, 256)`), with the query and output projections moved to
    /// the token side: `(W_q x + b_q)·k = x·(W_qᵀ k) + b_q·k` and
    /// `W_o Σ_h P_h v_h = Σ_h P_h (W_o,h v_h)`. Same result, ~2× fewer operations.
    ///
    /// Returns the two factors of the result before the output bias: the attention `P`
    /// `(B, H·T, L)` and the projected values `VW` `(B, H·T, 256)`; the output is
    /// `Pᵀ·VW + b_o`, an update of rank ≤ H·T of the image tokens.
    ///
    /// With `first`, the image queries are the first block's output `keys₁ + pos` in factored
    /// form ([`FirstKeys::scores`]) and only the shape of `xq` is read; with `shared_q`, the
    /// image queries are shared by the batch and already projected (`(1, H, ch, L)`).
    fn image_to_tokens_parts(
        &self,
        xq: &Tensor,
        k: &Tensor,
        v: &Tensor,
        first: Option<&FirstKeys>,
        shared_q: Option<&Tensor>,
    ) -> Result<(Tensor, Tensor), SamError> {
        let s = k.size();
        let (b, t) = (s[0], s[1]);
        let ch = self.internal / NUM_HEADS;
        let kh = self.heads(&self.k.forward(k)?)?; // (B, H, T, ch)
        let vh = self.heads(&self.v.forward(v)?)?; // (B, H, T, ch)
        let l = xq.size()[1];
        // Scores laid out (B, H·T, L) so that the softmax over the T tokens of each head runs
        // along a non-innermost axis with the L image positions vectorised.
        let scores = if let Some(f) = first {
            f.scores(
                &kh,
                &self.q.weight,
                Some(&self.q.bias),
                &f.side.i2t_qs,
                &f.side.i2t_qp,
            )?
        } else if let Some(qi) = shared_q {
            // Shared image queries, projected once (W_q x + b_q, (1, H, ch, L)): 16 channels
            // per head and prompt instead of 256.
            head_matmul(&kh, qi)?.f_view([b, NUM_HEADS * t, l])?
        } else {
            // at[b, h·T + t, :] = W_q,hᵀ k_{b,h,t}; c[b, h·T + t] = b_q,h · k_{b,h,t}.
            let wq = Self::per_head(&self.q.weight, self.internal)?.f_unsqueeze(0)?; // (1, H, ch, 256)
            let at = kh.f_matmul(&wq)?.f_reshape([b, NUM_HEADS * t, EMBED_DIM])?;
            let c = kh
                .f_matmul(&self.q.bias.f_view([1, NUM_HEADS, ch, 1])?)?
                .f_reshape([b, NUM_HEADS * t, 1])?;
            at.f_matmul(&xq.f_transpose(1, 2)?)?.f_add(&c)?
        };
        let p = scores
            .f_div_scalar((ch as f64).sqrt())?
            .f_view([b, NUM_HEADS, t, l])?
            .f_softmax(2, Kind::Float)?
            .f_view([b, NUM_HEADS * t, l])?;
        // vw[b, h·T + t, :] = W_o,h v_{b,h,t}.
        let wo = self
            .out
            .weight
            .f_view([EMBED_DIM, NUM_HEADS, ch])?
            .f_permute([1, 2, 0])?
            .f_unsqueeze(0)?; // (1, H, ch, 256)
        let vw = vh.f_matmul(&wo)?.f_reshape([b, NUM_HEADS * t, EMBED_DIM])?;
        Ok((p, vw))
    }
}

impl TwoWayBlock {
    /// The block on a batch of prompts, the image tokens shared (`keys` `(1, L, 256)`, first
    /// block) or, with `first`, the first block's output in factored form ([`FirstKeys`]; the
    /// full `keys` `(B, L, 256)` are then read only for the residual before `norm4`).
    /// `shared_q`: the first block's image queries projected once ([`ImageSide`]).
    ///
    /// Returns the tokens, the new image tokens and how they changed ([`KeyUpdate`]).
    fn forward_factored(
        &self,
        queries: &Tensor,
        keys: &Tensor,
        query_pe: &Tensor,
        key_pe: &Tensor,
        first: Option<&FirstKeys>,
        shared_q: Option<&Tensor>,
    ) -> Result<(Tensor, Tensor, KeyUpdate), SamError> {
        let queries = self.self_attention(queries, query_pe)?;

        let q = queries.f_add(query_pe)?;
        // keys + PE is only needed when the image tokens are not in factored form (the
        // factored attentions read only its shape).
        let k = match first {
            Some(_) => keys.shallow_clone(),
            None => keys.f_add(key_pe)?,
        };
        let attn = match first {
            Some(f) => self.t2i.tokens_to_image_factored(&q, f)?,
            // The image tokens are shared (batch 1): the plain attention broadcasts them.
            None => self.t2i.forward(&q, &k, keys)?,
        };
        let queries = self.token_mlp(&queries, &attn)?;

        let q = queries.f_add(query_pe)?;
        let (p, vw) = self
            .i2t
            .image_to_tokens_parts(&k, &q, &queries, first, shared_q)?;
        let update = p
            .f_transpose(1, 2)?
            .f_matmul(&vw)?
            .f_add(&self.i2t.out.bias)?;
        let (keys, mean, rstd) = self.norm4.forward_stats(&keys.f_add(&update)?)?;
        Ok((queries, keys, KeyUpdate { p, vw, mean, rstd }))
    }
}

/// How a block changed the image tokens: `keys' = norm4(keys + Pᵀ·VW + b_o)`, with the
/// attention `P` `(B, H·T, L)`, values `VW` `(B, H·T, 256)` and norm4's row statistics
/// (`(B, L, 1)` each). Lets projections of the final image tokens be computed through the
/// rank-H·T updates instead of the 256 channels (see [`MaskDecoder::upscale_first`]).
#[derive(Debug)]
struct KeyUpdate {
    p: Tensor,
    vw: Tensor,
    mean: Tensor,
    rstd: Tensor,
}

impl KeyUpdate {
    fn index_select(&self, idx: &Tensor) -> Result<Self, SamError> {
        Ok(Self {
            p: self.p.f_index_select(0, idx)?,
            vw: self.vw.f_index_select(0, idx)?,
            mean: self.mean.f_index_select(0, idx)?,
            rstd: self.rstd.f_index_select(0, idx)?,
        })
    }

    fn narrow(&self, start: i64, n: i64) -> Result<Self, SamError> {
        Ok(Self {
            p: self.p.f_narrow(0, start, n)?,
            vw: self.vw.f_narrow(0, start, n)?,
            mean: self.mean.f_narrow(0, start, n)?,
            rstd: self.rstd.f_narrow(0, start, n)?,
        })
    }

    /// The row statistics as per-position factors of per-head scores: reciprocal standard
    /// deviations and means, `(B, 1, 1, L)` each.
    fn per_position(&self) -> Result<(Tensor, Tensor), SamError> {
        let s = self.mean.size();
        let (b, l) = (s[0], s[1]);
        Ok((
            self.rstd.f_view([b, 1, 1, l])?,
            self.mean.f_view([b, 1, 1, l])?,
        ))
    }
}

/// Weight-only constants of [`MaskDecoder::upscale_first`] (W0 the first transposed
/// convolution as a `(256, 256)` matrix, Γᵢ/βᵢ block i's norm4, bᵢ its image-to-token output
/// bias, b0 the convolution's bias).
#[derive(Debug)]
pub(super) struct Up0Factors {
    /// `Γ₁Γ₂W0`.
    m12: Tensor,
    /// `Γ₂W0`.
    m2: Tensor,
    /// Column sums of `m12` and `m2`.
    c12: Tensor,
    c2: Tensor,
    /// `b₁Γ₁Γ₂W0`, `(β₁ + b₂)Γ₂W0`, `β₂W0 + b0` (b0 repeated over the 2×2 sub-pixels).
    e1: Tensor,
    e2: Tensor,
    e3: Tensor,
}

impl Up0Factors {
    pub(super) fn new(
        layers: &[TwoWayBlock; 2],
        w0: &Tensor,
        b0: &Tensor,
    ) -> Result<Self, SamError> {
        let g1 = layers[0].norm4.weight.f_view([EMBED_DIM, 1])?;
        let g2 = layers[1].norm4.weight.f_view([EMBED_DIM, 1])?;
        let m2 = w0.f_mul(&g2)?.f_contiguous()?;
        let m12 = m2.f_mul(&g1)?.f_contiguous()?;
        let row = |v: &Tensor, m: &Tensor| -> Result<Tensor, SamError> {
            Ok(v.f_view([1, EMBED_DIM])?.f_matmul(m)?.f_view([EMBED_DIM])?)
        };
        let e1 = row(&layers[0].i2t.out.bias, &m12)?;
        let e2 = row(&layers[0].norm4.bias.f_add(&layers[1].i2t.out.bias)?, &m2)?;
        let e3 = row(&layers[1].norm4.bias, w0)?.f_add(&b0.f_repeat([4])?)?;
        Ok(Self {
            c12: m12.f_sum_dim_intlist([0i64].as_slice(), false, Kind::Float)?,
            c2: m2.f_sum_dim_intlist([0i64].as_slice(), false, Kind::Float)?,
            m12,
            m2,
            e1,
            e2,
            e3,
        })
    }
}

/// The prompt-independent tensors of the decoder for one image (embedding, dense prompt and
/// positional encoding), computed once and shared by every prompt batch: projections are
/// `(1, H, ch, L)`.
#[derive(Debug)]
pub(crate) struct ImageSide {
    /// `src` = image embedding + dense prompt, `(1, L, 256)`.
    src: Tensor,
    /// Positional encoding, `(1, L, 256)`.
    pos: Tensor,
    /// First block, image-to-token queries `W_q(src + pos) + b_q`.
    l0_q: Tensor,
    /// Second block, token-to-image: `src·(W_kΓ₁)ᵀ`, `pos·W_kᵀ`, `src·(W_vΓ₁)ᵀ`.
    t2i_ks: Tensor,
    t2i_kp: Tensor,
    t2i_vs: Tensor,
    /// Second block, image-to-token: `src·(W_qΓ₁)ᵀ`, `pos·W_qᵀ`.
    i2t_qs: Tensor,
    i2t_qp: Tensor,
    /// `src·Γ₁Γ₂W0 + b₁Γ₁Γ₂W0` `(1, L, 256)` ([`MaskDecoder::upscale_first`]).
    up: Tensor,
    /// Final attention: `src·(W_kΓ₂Γ₁)ᵀ`, `pos·W_kᵀ`, `src·(W_vΓ₂Γ₁)ᵀ`.
    fin_ks: Tensor,
    fin_kp: Tensor,
    fin_vs: Tensor,
}

/// The image tokens after the first block, in factored form (see
/// [`Attention::tokens_to_image_factored`]).
struct FirstKeys<'a> {
    side: &'a ImageSide,
    update: &'a KeyUpdate,
    /// The first block's norm4 weight Γ₁ and bias β₁, and its image-to-token output bias b₁.
    gamma: &'a Tensor,
    beta: &'a Tensor,
    b1: &'a Tensor,
}

impl FirstKeys<'_> {
    /// `(1, L, 256)·Wᵀ` of a shared image-side tensor → `(1, H, ch, L)`.
    fn per_image(x: &Tensor, w: &Tensor) -> Result<Tensor, SamError> {
        let l = x.size()[1];
        let ch = w.size()[0] / NUM_HEADS;
        Ok(x.f_matmul(&w.f_transpose(0, 1)?)?
            .f_view([1, l, NUM_HEADS, ch])?
            .f_permute([0, 2, 3, 1])?)
    }

    /// Scores `(B, H·T, L)` (before the 1/√ch scale) of per-head token vectors `th`
    /// `(B, H, T, ch)` against the image tokens `keys₁ + pos` projected by `w` (with `bias`,
    /// or without it when `bias` is `None`: a constant over positions), through the factors.
    /// `src_proj`, `pos_proj`: `src·(WΓ₁)ᵀ` and `pos·Wᵀ` as `(1, H, ch, L)` ([`ImageSide`]).
    fn scores(
        &self,
        th: &Tensor,
        w: &Tensor,
        bias: Option<&Tensor>,
        src_proj: &Tensor,
        pos_proj: &Tensor,
    ) -> Result<Tensor, SamError> {
        let s = th.size();
        let (b, t) = (s[0], s[2]);
        let l = self.side.src.size()[1];
        let u = self.update;
        let (rstd, mean) = u.per_position()?;
        let wg = w.f_mul(self.gamma)?;
        let mut inner = head_matmul(th, src_proj)?;
        add_update_scores(&mut inner, th, u, &wg, Some(self.b1), &mean)?;
        let _ = inner.f_mul_(&rstd)?;
        let _ = inner.f_add_(&head_matmul(th, pos_proj)?)?;
        if let Some(bias) = bias {
            let c = w.f_mv(self.beta)?.f_add(bias)?;
            let _ = inner.f_add_(&head_dot(th, c)?)?;
        }
        Ok(inner.f_view([b, NUM_HEADS * t, l])?)
    }
}

/// Adds to the scores `acc` `(B, H, T, L)` of per-head token vectors `th` `(B, H, T, ch)`
/// against image tokens `x` projected by `w` `(internal, 256)` the change made by an update
/// `x' = x + Pᵀ·VW + b` before the normalisation's scale: the update's ranks
/// `Pᵀ·(VW·wᵀ·th)`, the bias `th·(w b)` (when given) and the centring `−μ ⊙ th·(w·1)`
/// (`mean` `(B, 1, 1, L)`, [`KeyUpdate::per_position`]).
fn add_update_scores(
    acc: &mut Tensor,
    th: &Tensor,
    u: &KeyUpdate,
    w: &Tensor,
    b: Option<&Tensor>,
    mean: &Tensor,
) -> Result<(), SamError> {
    let s = th.size();
    let (bs, t, ch) = (s[0], s[2], s[3]);
    let l = u.p.size()[2];
    let r = u.vw.size()[1];
    let ck =
        u.vw.f_matmul(&w.f_transpose(0, 1)?)?
            .f_view([bs, r, NUM_HEADS, ch])?
            .f_permute([0, 2, 1, 3])?; // (B, H, r, ch)
    let cq = ck
        .f_matmul(&th.f_transpose(2, 3)?)? // (B, H, r, T)
        .f_permute([0, 1, 3, 2])?
        .f_reshape([bs, NUM_HEADS * t, r])?;
    let _ = acc.f_add_(&cq.f_bmm(&u.p)?.f_view([bs, NUM_HEADS, t, l])?)?;
    if let Some(b) = b {
        let _ = acc.f_add_(&head_dot(th, w.f_mv(b)?)?)?;
    }
    let _ = acc.f_sub_(&mean.f_mul(&head_dot(th, row_sums(w)?)?)?)?;
    Ok(())
}

/// Adds to the per-head attention output `acc` `(B, H, T, ch)` of weights `p` `(B, H, T, L)`
/// over image tokens `x` projected by `w` `(internal, 256)` the change made by an update
/// `x' = x + Pᵀ·VW + b` before the normalisation's scale (already in `p`): the update's
/// ranks `Σ_l p (Pᵀ·VW·wᵀ)`, the bias `(Σ_l p)·(w b)` and the centring `−(Σ_l p μ)·(w·1)`
/// (`mean` `(B, 1, 1, L)`, [`KeyUpdate::per_position`]).
fn add_update_values(
    acc: &mut Tensor,
    p: &Tensor,
    u: &KeyUpdate,
    w: &Tensor,
    b: &Tensor,
    mean: &Tensor,
) -> Result<(), SamError> {
    let s = p.size();
    let (bs, t, l) = (s[0], s[2], s[3]);
    let r = u.vw.size()[1];
    let ch = w.size()[0] / NUM_HEADS;
    let pp = p
        .f_view([bs, NUM_HEADS * t, l])?
        .f_bmm(&u.p.f_transpose(1, 2)?)?
        .f_view([bs, NUM_HEADS, t, r])?;
    let cv =
        u.vw.f_matmul(&w.f_transpose(0, 1)?)?
            .f_view([bs, r, NUM_HEADS, ch])?
            .f_permute([0, 2, 1, 3])?; // (B, H, r, ch)
    let _ = acc.f_add_(&pp.f_matmul(&cv)?)?;
    let last = [-1i64].as_slice();
    let sp = p.f_sum_dim_intlist(last, true, Kind::Float)?;
    let spm = p.f_mul(mean)?.f_sum_dim_intlist(last, true, Kind::Float)?;
    let _ = acc.f_add_(&sp.f_mul(&head_row(w.f_mv(b)?)?)?)?;
    let _ = acc.f_sub_(&spm.f_mul(&head_row(row_sums(w)?)?)?)?;
    Ok(())
}

/// `w·1`: the sums over the 256 input channels of a `(internal, 256)` weight, `(internal,)`.
fn row_sums(w: &Tensor) -> Result<Tensor, SamError> {
    Ok(w.f_sum_dim_intlist([1i64].as_slice(), false, Kind::Float)?)
}

/// `a` `(B, H, M, K)` times a shared per-head `x` `(1, H, K, N)` as one `H`-batched product
/// `(H, B·M, K) × (H, K, N)` (a broadcast `matmul` would copy `x` B times); `(B, H, M, N)`.
fn head_matmul(a: &Tensor, x: &Tensor) -> Result<Tensor, SamError> {
    let s = a.size();
    let (b, h, m, k) = (s[0], s[1], s[2], s[3]);
    let n = x.size()[3];
    let a2 = a.f_permute([1, 0, 2, 3])?.f_reshape([h, b * m, k])?;
    Ok(a2
        .f_bmm(&x.f_select(0, 0)?)?
        .f_view([h, b, m, n])?
        .f_permute([1, 0, 2, 3])?
        .f_contiguous()?)
}

/// Per-head dot products `th_h · v_h` `(B, H, T, 1)` with a vector `v` `(internal,)`.
fn head_dot(th: &Tensor, v: Tensor) -> Result<Tensor, SamError> {
    let ch = th.size()[3];
    Ok(th.f_matmul(&v.f_view([1, NUM_HEADS, ch, 1])?)?)
}

/// A vector `(internal,)` as per-head rows `(1, H, 1, ch)`.
fn head_row(v: Tensor) -> Result<Tensor, SamError> {
    let ch = v.size()[0] / NUM_HEADS;
    Ok(v.f_view([1, NUM_HEADS, 1, ch])?)
}

impl MaskDecoder {
    /// The prompt-independent image-side tensors of one image ([`ImageSide`]).
    pub(crate) fn image_side(
        &self,
        image_embedding: &Tensor,
        image_pe: &Tensor,
        dense: &Tensor,
    ) -> Result<ImageSide, SamError> {
        let src = image_embedding
            .f_add(dense)?
            .f_flatten(2, -1)?
            .f_permute([0, 2, 1])?
            .f_contiguous()?;
        let pos = image_pe
            .f_flatten(2, -1)?
            .f_permute([0, 2, 1])?
            .f_contiguous()?;
        let l0 = &self.layers[0];
        let l1 = &self.layers[1];
        let g1 = &l0.norm4.weight;
        let g2 = &l1.norm4.weight;
        let fa = &self.final_attn;
        let l = src.size()[1];
        let ch = l0.i2t.internal / NUM_HEADS;
        let l0_q = l0
            .i2t
            .q
            .forward(&src.f_add(&pos)?)?
            .f_view([1, l, NUM_HEADS, ch])?
            .f_permute([0, 2, 3, 1])?
            .f_contiguous()?;
        let proj = |x: &Tensor, w: &Tensor, gamma: bool| -> Result<Tensor, SamError> {
            let w = if gamma {
                w.f_mul(g1)?
            } else {
                w.shallow_clone()
            };
            Ok(FirstKeys::per_image(x, &w)?.f_contiguous()?)
        };
        Ok(ImageSide {
            t2i_ks: proj(&src, &l1.t2i.k.weight, true)?,
            t2i_kp: proj(&pos, &l1.t2i.k.weight, false)?,
            t2i_vs: proj(&src, &l1.t2i.v.weight, true)?,
            i2t_qs: proj(&src, &l1.i2t.q.weight, true)?,
            i2t_qp: proj(&pos, &l1.i2t.q.weight, false)?,
            up: src.f_matmul(&self.up0_fact.m12)?.f_add(&self.up0_fact.e1)?,
            fin_ks: proj(&src, &fa.k.weight.f_mul(g2)?, true)?,
            fin_kp: proj(&pos, &fa.k.weight, false)?,
            fin_vs: proj(&src, &fa.v.weight.f_mul(g2)?, true)?,
            l0_q,
            src,
            pos,
        })
    }

    /// Masks and IoU predictions for a batch of prompts on one image, with masks only for
    /// the prompts of which at least one output has a predicted IoU above `iou_above` (all
    /// when `None`; the IoU head reads the tokens only, so the upscaling of the other prompts
    /// can be skipped).
    ///
    /// * `image_embedding`: `(1, 256, 64, 64)`;
    /// * `image_pe`: `(1, 256, 64, 64)` ([`super::PromptEncoder::dense_pe`]);
    /// * `sparse`: `(B, N, 256)` ([`super::PromptEncoder::embed`]);
    /// * `dense`: `(1, 256, 1, 1)` ([`super::PromptEncoder::no_mask_dense`]);
    /// * `side`: [`MaskDecoder::image_side`] of the same image, computed here when `None`.
    ///
    /// Returns the low-resolution mask logits `(K, M, 256, 256)` of the K kept prompts, the
    /// IoU predictions `(B, M)` of all, and the kept prompt indices; M given by `output`.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn forward_filtered(
        &self,
        image_embedding: &Tensor,
        image_pe: &Tensor,
        sparse: &Tensor,
        dense: &Tensor,
        output: MaskOutput,
        iou_above: Option<f32>,
        side: Option<&ImageSide>,
    ) -> Result<(Tensor, Tensor, Vec<i64>), SamError> {
        let computed;
        let side = match side {
            Some(s) => s,
            None => {
                computed = self.image_side(image_embedding, image_pe, dense)?;
                &computed
            }
        };
        let b = sparse.size()[0];
        if b <= PROMPT_CHUNK {
            return self.forward_chunk(sparse, output, iou_above, side);
        }
        // In chunks of prompts: the same values; every temporary stays small enough to be
        // reused by the allocator instead of being mapped and page-faulted afresh.
        let (mut masks, mut ious, mut kept) = (Vec::new(), Vec::new(), Vec::new());
        let mut start = 0;
        while start < b {
            let n = PROMPT_CHUNK.min(b - start);
            let (m, iou, k) =
                self.forward_chunk(&sparse.f_narrow(0, start, n)?, output, iou_above, side)?;
            masks.push(m);
            ious.push(iou);
            kept.extend(k.into_iter().map(|i| i + start));
            start += n;
        }
        Ok((Tensor::f_cat(&masks, 0)?, Tensor::f_cat(&ious, 0)?, kept))
    }

    fn forward_chunk(
        &self,
        sparse: &Tensor,
        output: MaskOutput,
        iou_above: Option<f32>,
        side: &ImageSide,
    ) -> Result<(Tensor, Tensor, Vec<i64>), SamError> {
        let b = sparse.size()[0];
        let tokens = Tensor::f_cat(
            &[
                self.output_tokens
                    .f_unsqueeze(0)?
                    .f_expand([b, -1, -1], false)?,
                sparse.shallow_clone(),
            ],
            1,
        )?;
        // Image side: (1, 4096, 256) shared by the batch until the first image-to-token
        // attention makes it prompt-dependent.
        let keys = side.src.shallow_clone();
        let key_pe = side.pos.shallow_clone();
        let mut queries = tokens.shallow_clone();
        let mut updates = Vec::with_capacity(2);
        {
            let _s = tracing::trace_span!("sam.decoder.transformer", batch = b).entered();
            let l0 = &self.layers[0];
            let shared_q = (b > 1).then_some(&side.l0_q);
            let (q, k, u0) =
                l0.forward_factored(&queries, &keys, &tokens, &key_pe, None, shared_q)?;
            let first = FirstKeys {
                side,
                update: &u0,
                gamma: &l0.norm4.weight,
                beta: &l0.norm4.bias,
                b1: &l0.i2t.out.bias,
            };
            let (q, k, u1) =
                self.layers[1].forward_factored(&q, &k, &tokens, &key_pe, Some(&first), None)?;
            // The image tokens themselves (`k`) are not read again: the final attention and
            // the upscaling go through the factors.
            drop(k);
            // Only the IoU and mask tokens are read after the final attention.
            let n_out = 1 + NUM_MASK_TOKENS;
            let q = q.f_narrow(1, 0, n_out)?;
            let qpe = q.f_add(&tokens.f_narrow(1, 0, n_out)?)?;
            let attn =
                self.final_attn
                    .tokens_to_image_factored2(&qpe, &first, &u1, &self.layers[1])?;
            queries = self.norm_final.forward(&q.f_add(&attn)?)?;
            updates.push(u0);
            updates.push(u1);
        }
        let (first, count) = output.range();
        let iou_out = queries.f_select(1, 0)?;
        let mut hyper = Vec::with_capacity(count as usize);
        for i in first..first + count {
            let t = queries.f_select(1, 1 + i)?;
            hyper.push(self.hyper[i as usize].forward(&t)?);
        }
        let hyper = Tensor::f_stack(&hyper, 1)?; // (B, M, 32)
        let iou = self.iou_head.forward(&iou_out)?.f_narrow(1, first, count)?;
        let all: Vec<i64> = (0..b).collect();
        drop(keys);
        let (u1, u0) = match (updates.pop(), updates.pop()) {
            (Some(u1), Some(u0)) => (u1, u0),
            _ => return Err(SamError::Input("decoder: missing block outputs".into())),
        };
        let (u0, u1, hyper, kept) = match iou_above {
            None => (u0, u1, hyper, all),
            Some(t) => {
                let best = Vec::<f32>::try_from(
                    iou.f_amax([1i64].as_slice(), false)?
                        .f_to_device(Device::Cpu)?,
                )?;
                let kept: Vec<i64> = all.into_iter().filter(|&i| best[i as usize] > t).collect();
                if kept.len() as i64 == b {
                    (u0, u1, hyper, kept)
                } else {
                    let idx = Tensor::f_from_slice(&kept)?.f_to_device(iou.device())?;
                    (
                        u0.index_select(&idx)?,
                        u1.index_select(&idx)?,
                        hyper.f_index_select(0, &idx)?,
                        kept,
                    )
                }
            }
        };
        if kept.is_empty() {
            let dev = iou.device();
            let side = 4 * EMBED_SIZE;
            return Ok((
                Tensor::f_zeros([0, count, side, side], (Kind::Float, dev))?,
                iou,
                kept,
            ));
        }
        let _s = tracing::trace_span!("sam.decoder.upscale", batch = kept.len()).entered();
        let masks = self.upscale(&side.up, &u0, &u1, &hyper)?;
        Ok((masks, iou, kept))
    }

    /// `output_upscaling` and the hypernetwork product, channels-last: the two stride-2
    /// 2×2 transposed convolutions do not overlap, so each is one matrix product per pixel
    /// (`(B·4096, 256) × (256, 4·64)`, then `(B·16384, 64) × (64, 4·32)`), with the
    /// LayerNorm2d over the 64 channels of each output pixel in between. Returns mask logits
    /// `(B, M, 256, 256)` for `hyper` `(B, M, 32)`.
    fn upscale(
        &self,
        shared: &Tensor,
        u0: &KeyUpdate,
        u1: &KeyUpdate,
        hyper: &Tensor,
    ) -> Result<Tensor, SamError> {
        let b = hyper.size()[0];
        if b <= UPSCALE_CHUNK {
            return self.upscale_chunk(shared, u0, u1, hyper);
        }
        // In chunks of prompts: the same values, a quarter of the peak memory at B = 64.
        let mut parts = Vec::new();
        let mut start = 0;
        while start < b {
            let n = UPSCALE_CHUNK.min(b - start);
            parts.push(self.upscale_chunk(
                shared,
                &u0.narrow(start, n)?,
                &u1.narrow(start, n)?,
                &hyper.f_narrow(0, start, n)?,
            )?);
            start += n;
        }
        Ok(Tensor::f_cat(&parts, 0)?)
    }

    /// The first transposed convolution's product `keys₂·W0 + b0` `(B, L, 256)`, through the
    /// two blocks' low-rank updates of the shared image tokens. With `xᵢ` the input of block
    /// i's norm4 (`x₁ = src + P₁ᵀV₁ + b₁`, `keys₁ = LN(x₁)`, `x₂ = keys₁ + P₂ᵀV₂ + b₂`,
    /// `keys₂ = LN(x₂)`, `LN(x) = r ⊙ (x − μ)Γ + β` with row statistics μ, r):
    ///
    /// `keys₂W0 = r₂ ⊙ (r₁ ⊙ (src·Γ₁Γ₂W0 + b₁Γ₁Γ₂W0 − μ₁c₁₂) + [r₁ ⊙ P₁ᵀ | P₂ᵀ]·[V₁Γ₁Γ₂W0;
    /// V₂Γ₂W0] + (β₁ + b₂)Γ₂W0 − μ₂c₂) + β₂W0` (`c` the column sums of the composed weights).
    ///
    /// `src·Γ₁Γ₂W0` is computed once per batch; per prompt the product runs through the
    /// 2·H·T = 112 update ranks instead of the 256 channels. Same values up to float rounding.
    fn upscale_first(
        &self,
        shared: &Tensor,
        u0: &KeyUpdate,
        u1: &KeyUpdate,
    ) -> Result<Tensor, SamError> {
        let f = &self.up0_fact;
        let a = Tensor::f_cat(
            &[
                u0.p.f_transpose(1, 2)?.f_mul(&u0.rstd)?,
                u1.p.f_transpose(1, 2)?,
            ],
            2,
        )?; // (B, L, 2·H·T)
        let v = Tensor::f_cat(&[u0.vw.f_matmul(&f.m12)?, u1.vw.f_matmul(&f.m2)?], 1)?;
        let mut y = shared.f_sub(&u0.mean.f_mul(&f.c12)?)?;
        let _ = y.f_mul_(&u0.rstd)?;
        let _ = y.f_baddbmm_(&a, &v)?;
        let _ = y.f_add_(&f.e2)?;
        let _ = y.f_sub_(&u1.mean.f_mul(&f.c2)?)?;
        let _ = y.f_mul_(&u1.rstd)?;
        let _ = y.f_add_(&f.e3)?;
        Ok(y)
    }

    fn upscale_chunk(
        &self,
        shared: &Tensor,
        u0: &KeyUpdate,
        u1: &KeyUpdate,
        hyper: &Tensor,
    ) -> Result<Tensor, SamError> {
        let b = hyper.size()[0];
        let m = hyper.size()[1];
        let c4 = EMBED_DIM / 4;
        let c8 = EMBED_DIM / 8;
        let n = EMBED_SIZE;
        let y = self
            .upscale_first(shared, u0, u1)?
            .f_view([b, n * n * 4, c4])?;
        let mut y = y.f_layer_norm(
            [c4],
            Some(&self.up_norm_w),
            Some(&self.up_norm_b),
            LN2D_EPS,
            true,
        )?;
        let _ = y.f_gelu_("none")?;
        // (B, 4096·4, 64) × (64, 4·32) → (B, 65536, 32), pixel order [i, j, di, dj, ei, ej].
        let mut y = y.f_matmul(&self.up1_mat)?.f_view([b, n * n * 16, c8])?;
        let _ = y.f_add_(&self.up1_b)?;
        let _ = y.f_gelu_("none")?;
        let masks = y.f_matmul(&hyper.f_transpose(1, 2)?)?; // (B, 65536, M)
        drop(y);
        Ok(masks
            .f_view([b, n, n, 2, 2, 2, 2, m].as_slice())?
            .f_permute([0, 7, 1, 3, 5, 2, 4, 6])?
            .f_reshape([b, m, 4 * n, 4 * n])?)
    }
}
