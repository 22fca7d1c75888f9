//! The layers of LighterGlue, as kornia's `kornia.feature.lightglue` (0.9.0) computes them, with
//! weights by state-dict name.
//!
//! Shapes carry kornia's batch dimension (always 1 here) and its head dimension (one head for
//! LighterGlue), so that every op runs on tensors of the same shapes as in PyTorch.

use tch::{Kind, Tensor};

use crate::LightGlueError;
use mesa_tch::nn::Linear;
use mesa_tch::WeightStore;

/// Dimension of the XFeat descriptors LighterGlue takes (`input_dim`).
pub const INPUT_DIM: i64 = 64;
/// Width of LighterGlue's transformer (`descriptor_dim`).
pub const DESCRIPTOR_DIM: i64 = 96;
/// Number of LighterGlue's transformer layers (`n_layers`).
pub const N_LAYERS: usize = 6;
/// Number of LighterGlue's attention heads (`num_heads`).
pub const NUM_HEADS: i64 = 1;
/// Epsilon of `nn.LayerNorm`.
const LAYER_NORM_EPS: f64 = 1e-5;

/// The shape of a LightGlue network, read from its checkpoint ([`Arch::from_weights`]):
/// LighterGlue for XFeat is 64 → 96, 6 layers, 1 head; LightGlue for ALIKED 128 → 256,
/// 9 layers, 4 heads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Arch {
    /// Dimension of the input descriptors (`input_dim`).
    pub input_dim: i64,
    /// Width of the transformer (`descriptor_dim`).
    pub descriptor_dim: i64,
    /// Number of transformer layers (`n_layers`).
    pub n_layers: usize,
    /// Number of attention heads (`num_heads`).
    pub num_heads: i64,
}

impl Arch {
    /// LighterGlue's shape.
    pub const LIGHTERGLUE: Arch = Arch {
        input_dim: INPUT_DIM,
        descriptor_dim: DESCRIPTOR_DIM,
        n_layers: N_LAYERS,
        num_heads: NUM_HEADS,
    };

    /// Per-head width.
    pub fn head_dim(&self) -> i64 {
        self.descriptor_dim / self.num_heads
    }

    /// The shape of the network whose weights `ws` holds: the width from the first
    /// self-attention's `Wqkv` (`3d × d`), the input dimension from `input_proj` (identity
    /// when absent), the head width from the positional encoding (`Wr`: `head_dim/2 × 2`), the
    /// layer count from the `transformers.{i}` entries.
    pub fn from_weights(ws: &WeightStore) -> Result<Self, LightGlueError> {
        let shape = |name: &str| -> Result<Vec<i64>, LightGlueError> {
            ws.shape(name)
                .ok_or_else(|| LightGlueError::Weights(ws.missing(name)))
        };
        let qkv = shape("transformers.0.self_attn.Wqkv.weight")?;
        let wr = shape("posenc.Wr.weight")?;
        let bad = |what: String| LightGlueError::Weights(ws.malformed(&what));
        if qkv.len() != 2 || qkv[0] != 3 * qkv[1] || qkv[1] < 1 {
            return Err(bad(format!(
                "transformers.0.self_attn.Wqkv.weight has shape {qkv:?}, not (3d, d)"
            )));
        }
        let d = qkv[1];
        if wr.len() != 2 || wr[1] != 2 || wr[0] < 1 || d % (2 * wr[0]) != 0 {
            return Err(bad(format!("posenc.Wr.weight has shape {wr:?}, not (head_dim / 2, 2) with head_dim dividing {d}")));
        }
        let head_dim = 2 * wr[0];
        let input_dim = match ws.shape("input_proj.weight") {
            Some(s) if s.len() == 2 && s[0] == d => s[1],
            Some(s) => {
                return Err(bad(format!(
                    "input_proj.weight has shape {s:?}, not ({d}, input_dim)"
                )))
            }
            None => d,
        };
        let n_layers = (0..)
            .take_while(|i| ws.contains(&format!("transformers.{i}.self_attn.Wqkv.weight")))
            .count();
        Ok(Self {
            input_dim,
            descriptor_dim: d,
            n_layers,
            num_heads: d / head_dim,
        })
    }
}

/// How attention is evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum AttentionPath {
    /// kornia off CUDA (or with `flash = False`): self-attention through
    /// `scaled_dot_product_attention` in f32, cross-attention by explicit einsum + softmax.
    Exact,
    /// kornia's `flash` path on CUDA: q, k, v cast to f16 for `scaled_dot_product_attention`,
    /// the result cast back to f32, in both blocks.
    HalfSdpa,
}

/// `nn.Sequential(Linear(2d, 2d), LayerNorm(2d), GELU(), Linear(2d, d))`.
#[derive(Debug)]
struct Ffn {
    lin0: Linear,
    norm_weight: Tensor,
    norm_bias: Tensor,
    lin3: Linear,
}

impl Ffn {
    fn load(ws: &WeightStore, name: &str, dim: i64) -> Result<Self, LightGlueError> {
        Ok(Self {
            lin0: Linear::load(ws, &format!("{name}.0"), 2 * dim, 2 * dim)?,
            norm_weight: ws.get(&format!("{name}.1.weight"), &[2 * dim])?,
            norm_bias: ws.get(&format!("{name}.1.bias"), &[2 * dim])?,
            lin3: Linear::load(ws, &format!("{name}.3"), 2 * dim, dim)?,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor, LightGlueError> {
        let h = self.lin0.forward(x)?;
        let d = h.size().last().copied().unwrap_or(0);
        let h = h.f_layer_norm(
            [d],
            Some(&self.norm_weight),
            Some(&self.norm_bias),
            LAYER_NORM_EPS,
            true,
        )?;
        let h = h.f_gelu("none")?;
        Ok(self.lin3.forward(&h)?)
    }
}

/// Rotary embedding of a set of keypoints: `cos` and `sin` of the learnable Fourier features,
/// each repeated twice along the last dimension, `(1, 1, N, head_dim)` (kornia's `encoding[0]`
/// and `encoding[1]`).
#[derive(Debug)]
pub(crate) struct Rotary {
    pub(crate) cos: Tensor,
    pub(crate) sin: Tensor,
}

impl Rotary {
    /// Keeps the points `keep` (indices into the current set).
    pub(crate) fn select(&self, keep: &Tensor) -> Result<Self, LightGlueError> {
        Ok(Self {
            cos: self.cos.f_index_select(-2, keep)?,
            sin: self.sin.f_index_select(-2, keep)?,
        })
    }

    /// `apply_cached_rotary_emb`: `t · cos + rotate_half(t) · sin`.
    fn apply(&self, t: &Tensor) -> Result<Tensor, LightGlueError> {
        let rotated = rotate_half(t)?;
        Ok(t.f_mul(&self.cos)?.f_add(&rotated.f_mul(&self.sin)?)?)
    }
}

/// kornia's `rotate_half`: pairs `(x1, x2)` of the last dimension become `(−x2, x1)`.
pub(crate) fn rotate_half(x: &Tensor) -> Result<Tensor, LightGlueError> {
    let x = x.f_unflatten(-1, [-1, 2])?;
    let x1 = x.f_select(-1, 0)?;
    let x2 = x.f_select(-1, 1)?;
    Ok(Tensor::f_stack(&[x2.f_neg()?, x1], -1)?.f_flatten(-2, -1)?)
}

/// `LearnableFourierPositionalEncoding` (no bias, `Wr: 2 → head_dim / 2`).
#[derive(Debug)]
pub(crate) struct PositionalEncoding {
    wr: Tensor,
}

impl PositionalEncoding {
    fn load(ws: &WeightStore, arch: Arch) -> Result<Self, LightGlueError> {
        Ok(Self {
            wr: ws.get("posenc.Wr.weight", &[arch.head_dim() / 2, 2])?,
        })
    }

    /// Encodes normalised keypoints `(1, N, 2)`.
    pub(crate) fn forward(&self, kpts: &Tensor) -> Result<Rotary, LightGlueError> {
        let projected = kpts.f_linear::<Tensor>(&self.wr, None)?;
        let expand = |t: Tensor| -> Result<Tensor, LightGlueError> {
            Ok(t.f_unsqueeze(1)?
                .f_repeat_interleave_self_int(2, -1, None)?)
        };
        Ok(Rotary {
            cos: expand(projected.f_cos()?)?,
            sin: expand(projected.f_sin()?)?,
        })
    }
}

/// `scaled_dot_product_attention(q, k, v)` with kornia's precision choice.
fn sdpa(q: &Tensor, k: &Tensor, v: &Tensor, path: AttentionPath) -> Result<Tensor, LightGlueError> {
    let run = |q: &Tensor, k: &Tensor, v: &Tensor| {
        Tensor::f_scaled_dot_product_attention::<Tensor>(
            q,
            k,
            v,
            None,
            0.0,
            false,
            None::<f64>,
            false,
        )
    };
    match path {
        AttentionPath::Exact => Ok(run(
            &q.f_contiguous()?,
            &k.f_contiguous()?,
            &v.f_contiguous()?,
        )?),
        AttentionPath::HalfSdpa => {
            let half = |t: &Tensor| -> Result<Tensor, LightGlueError> {
                Ok(t.f_to_kind(Kind::Half)?.f_contiguous()?)
            };
            let out = run(&half(q)?, &half(k)?, &half(v)?)?;
            Ok(out.f_to_kind(q.kind())?)
        }
    }
}

/// `SelfBlock`: attention of a set onto itself with rotary position embedding, then the FFN
/// on `[x, message]`, added to `x`.
#[derive(Debug)]
struct SelfBlock {
    heads: i64,
    wqkv: Linear,
    out_proj: Linear,
    ffn: Ffn,
}

impl SelfBlock {
    fn load(ws: &WeightStore, name: &str, arch: Arch) -> Result<Self, LightGlueError> {
        let d = arch.descriptor_dim;
        Ok(Self {
            heads: arch.num_heads,
            wqkv: Linear::load(ws, &format!("{name}.Wqkv"), d, 3 * d)?,
            out_proj: Linear::load(ws, &format!("{name}.out_proj"), d, d)?,
            ffn: Ffn::load(ws, &format!("{name}.ffn"), d)?,
        })
    }

    fn forward(
        &self,
        x: &Tensor,
        encoding: &Rotary,
        path: AttentionPath,
    ) -> Result<Tensor, LightGlueError> {
        // (1, N, 3d) → (1, N, H, d/H, 3) → (1, H, N, d/H, 3)
        let qkv = self
            .wqkv
            .forward(x)?
            .f_unflatten(-1, [self.heads, -1, 3])?
            .f_transpose(1, 2)?;
        let q = encoding.apply(&qkv.f_select(-1, 0)?)?;
        let k = encoding.apply(&qkv.f_select(-1, 1)?)?;
        let v = qkv.f_select(-1, 2)?;
        let context = sdpa(&q, &k, &v, path)?;
        let message = self
            .out_proj
            .forward(&context.f_transpose(1, 2)?.f_flatten(-2, -1)?)?;
        let ffn = self.ffn.forward(&Tensor::f_cat(&[x, &message], -1)?)?;
        Ok(x.f_add(&ffn)?)
    }
}

/// `CrossBlock`: bidirectional cross-attention with one shared query/key projection.
#[derive(Debug)]
struct CrossBlock {
    heads: i64,
    head_dim: i64,
    to_qk: Linear,
    to_v: Linear,
    to_out: Linear,
    ffn: Ffn,
}

impl CrossBlock {
    fn load(ws: &WeightStore, name: &str, arch: Arch) -> Result<Self, LightGlueError> {
        let d = arch.descriptor_dim;
        Ok(Self {
            heads: arch.num_heads,
            head_dim: arch.head_dim(),
            to_qk: Linear::load(ws, &format!("{name}.to_qk"), d, d)?,
            to_v: Linear::load(ws, &format!("{name}.to_v"), d, d)?,
            to_out: Linear::load(ws, &format!("{name}.to_out"), d, d)?,
            ffn: Ffn::load(ws, &format!("{name}.ffn"), d)?,
        })
    }

    fn forward(
        &self,
        x0: &Tensor,
        x1: &Tensor,
        path: AttentionPath,
    ) -> Result<(Tensor, Tensor), LightGlueError> {
        let heads = |t: Tensor| -> Result<Tensor, LightGlueError> {
            Ok(t.f_unflatten(-1, [self.heads, -1])?.f_transpose(1, 2)?)
        };
        let qk0 = heads(self.to_qk.forward(x0)?)?;
        let qk1 = heads(self.to_qk.forward(x1)?)?;
        let v0 = heads(self.to_v.forward(x0)?)?;
        let v1 = heads(self.to_v.forward(x1)?)?;
        let (m0, m1) = match path {
            AttentionPath::HalfSdpa => (sdpa(&qk0, &qk1, &v1, path)?, sdpa(&qk1, &qk0, &v0, path)?),
            AttentionPath::Exact => {
                // kornia: scale = dim_head ** -0.5, each side multiplied by scale ** 0.5.
                let s = (self.head_dim as f64).powf(-0.5).powf(0.5);
                let qk0 = qk0.f_mul_scalar(s)?;
                let qk1 = qk1.f_mul_scalar(s)?;
                let sim = Tensor::f_einsum("bhid, bhjd -> bhij", &[&qk0, &qk1], None::<i64>)?;
                let attn01 = sim.f_softmax(-1, None::<Kind>)?;
                let attn10 = sim
                    .f_transpose(-2, -1)?
                    .f_contiguous()?
                    .f_softmax(-1, None::<Kind>)?;
                let m0 = Tensor::f_einsum("bhij, bhjd -> bhid", &[&attn01, &v1], None::<i64>)?;
                let m1 = Tensor::f_einsum(
                    "bhji, bhjd -> bhid",
                    &[&attn10.f_transpose(-2, -1)?, &v0],
                    None::<i64>,
                )?;
                (m0, m1)
            }
        };
        let m0 = self
            .to_out
            .forward(&m0.f_transpose(1, 2)?.f_flatten(-2, -1)?)?;
        let m1 = self
            .to_out
            .forward(&m1.f_transpose(1, 2)?.f_flatten(-2, -1)?)?;
        let y0 = x0.f_add(&self.ffn.forward(&Tensor::f_cat(&[x0, &m0], -1)?)?)?;
        let y1 = x1.f_add(&self.ffn.forward(&Tensor::f_cat(&[x1, &m1], -1)?)?)?;
        Ok((y0, y1))
    }
}

/// `TransformerLayer`: self-attention on each image, then cross-attention between them.
#[derive(Debug)]
pub(crate) struct TransformerLayer {
    self_attn: SelfBlock,
    cross_attn: CrossBlock,
}

impl TransformerLayer {
    fn load(ws: &WeightStore, i: usize, arch: Arch) -> Result<Self, LightGlueError> {
        Ok(Self {
            self_attn: SelfBlock::load(ws, &format!("transformers.{i}.self_attn"), arch)?,
            cross_attn: CrossBlock::load(ws, &format!("transformers.{i}.cross_attn"), arch)?,
        })
    }

    pub(crate) fn forward(
        &self,
        desc0: &Tensor,
        desc1: &Tensor,
        enc0: &Rotary,
        enc1: &Rotary,
        path: AttentionPath,
    ) -> Result<(Tensor, Tensor), LightGlueError> {
        let desc0 = self.self_attn.forward(desc0, enc0, path)?;
        let desc1 = self.self_attn.forward(desc1, enc1, path)?;
        self.cross_attn.forward(&desc0, &desc1, path)
    }
}

/// `MatchAssignment`: projection + scaled similarity, and a matchability logit per point.
#[derive(Debug)]
pub(crate) struct MatchAssignment {
    dim: i64,
    matchability: Linear,
    final_proj: Linear,
}

impl MatchAssignment {
    fn load(ws: &WeightStore, i: usize, arch: Arch) -> Result<Self, LightGlueError> {
        let d = arch.descriptor_dim;
        Ok(Self {
            dim: d,
            matchability: Linear::load(ws, &format!("log_assignment.{i}.matchability"), d, 1)?,
            final_proj: Linear::load(ws, &format!("log_assignment.{i}.final_proj"), d, d)?,
        })
    }

    /// Similarity `(1, M, N)` and matchability logits `(1, M, 1)`, `(1, N, 1)`.
    pub(crate) fn sim_and_logits(
        &self,
        desc0: &Tensor,
        desc1: &Tensor,
    ) -> Result<(Tensor, Tensor, Tensor), LightGlueError> {
        let scale = (self.dim as f64).powf(0.25);
        let mdesc0 = self.final_proj.forward(desc0)?.f_div_scalar(scale)?;
        let mdesc1 = self.final_proj.forward(desc1)?.f_div_scalar(scale)?;
        let sim = Tensor::f_einsum("bmd,bnd->bmn", &[&mdesc0, &mdesc1], None::<i64>)?;
        let z0 = self.matchability.forward(desc0)?;
        let z1 = self.matchability.forward(desc1)?;
        Ok((sim, z0, z1))
    }

    /// `get_matchability`: `sigmoid(matchability(desc))`, `(1, N)`.
    pub(crate) fn matchability(&self, desc: &Tensor) -> Result<Tensor, LightGlueError> {
        Ok(self
            .matchability
            .forward(desc)?
            .f_sigmoid()?
            .f_squeeze_dim(-1)?)
    }
}

/// `TokenConfidence`: `sigmoid(Linear(d, 1))` per point (early stopping, and points it keeps
/// from pruning).
#[derive(Debug)]
pub(crate) struct TokenConfidence {
    token: Linear,
}

impl TokenConfidence {
    fn load(ws: &WeightStore, i: usize, arch: Arch) -> Result<Self, LightGlueError> {
        Ok(Self {
            token: Linear::load(
                ws,
                &format!("token_confidence.{i}.token.0"),
                arch.descriptor_dim,
                1,
            )?,
        })
    }

    /// Confidence of each point, `(1, N)`.
    pub(crate) fn forward(&self, desc: &Tensor) -> Result<Tensor, LightGlueError> {
        Ok(self.token.forward(desc)?.f_sigmoid()?.f_squeeze_dim(-1)?)
    }
}

/// Every weight of the network.
#[derive(Debug)]
pub(crate) struct Network {
    pub(crate) arch: Arch,
    /// `None`: `nn.Identity` (input and transformer widths equal).
    pub(crate) input_proj: Option<Linear>,
    pub(crate) posenc: PositionalEncoding,
    pub(crate) transformers: Vec<TransformerLayer>,
    pub(crate) log_assignment: Vec<MatchAssignment>,
    pub(crate) token_confidence: Vec<TokenConfidence>,
}

impl Network {
    /// Reads every tensor by name, with shape checks, for the shape the weights have.
    pub(crate) fn load(ws: &WeightStore) -> Result<Self, LightGlueError> {
        let arch = Arch::from_weights(ws)?;
        let n = arch.n_layers;
        let input_proj = if ws.contains("input_proj.weight") {
            Some(Linear::load(
                ws,
                "input_proj",
                arch.input_dim,
                arch.descriptor_dim,
            )?)
        } else {
            None
        };
        Ok(Self {
            arch,
            input_proj,
            posenc: PositionalEncoding::load(ws, arch)?,
            transformers: (0..n)
                .map(|i| TransformerLayer::load(ws, i, arch))
                .collect::<Result<_, _>>()?,
            log_assignment: (0..n)
                .map(|i| MatchAssignment::load(ws, i, arch))
                .collect::<Result<_, _>>()?,
            token_confidence: (0..n.saturating_sub(1))
                .map(|i| TokenConfidence::load(ws, i, arch))
                .collect::<Result<_, _>>()?,
        })
    }

    /// `input_proj` (identity when the widths are equal).
    pub(crate) fn project(&self, desc: &Tensor) -> Result<Tensor, LightGlueError> {
        match &self.input_proj {
            Some(p) => Ok(p.forward(desc)?),
            None => Ok(desc.shallow_clone()),
        }
    }
}

/// kornia's `confidence_threshold(i)` for a network of `n_layers`:
/// `clamp(0.8 + 0.1·exp(−4 i / n_layers), 0, 1)`, stored as f32 like its
/// `confidence_thresholds` buffer.
pub fn confidence_threshold(layer: usize, n_layers: usize) -> f32 {
    let t = 0.8 + 0.1 * (-4.0 * layer as f64 / n_layers as f64).exp();
    t.clamp(0.0, 1.0) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotate_half_rotates_pairs() {
        let x = Tensor::from_slice(&[1f32, 2., 3., 4., 5., 6.]).reshape([1, 1, 1, 6]);
        let r = Vec::<f32>::try_from(rotate_half(&x).unwrap().reshape([-1])).unwrap();
        assert_eq!(r, [-2., 1., -4., 3., -6., 5.]);
    }

    #[test]
    fn confidence_thresholds_as_kornia() {
        // kornia's buffer for n_layers = 6.
        let want = [0.9, 0.8513, 0.8264, 0.8135, 0.8069, 0.8036];
        for (i, w) in want.iter().enumerate() {
            assert!((confidence_threshold(i, N_LAYERS) - w).abs() < 1e-4, "{i}");
        }
        // LightGlue for ALIKED: 9 layers.
        let want9 = [0.9, 0.86412, 0.84111, 0.82636, 0.81690];
        for (i, w) in want9.iter().enumerate() {
            assert!((confidence_threshold(i, 9) - w).abs() < 1e-4, "{i}");
        }
    }
}
