//! MobileSAM's image encoder: TinyViT-5M at 1024² (`modeling/tiny_vit_sam.py`, built by
//! `build_sam_vit_t`): a convolutional patch embedding (÷4), one MBConv stage, three stages of
//! windowed attention with a depthwise "local" convolution between attention and MLP, and SAM's
//! neck (1×1 conv, LayerNorm2d, 3×3 conv, LayerNorm2d) to a `(B, 256, 64, 64)` embedding.

use tch::{Kind, Tensor};

use crate::nn::{gelu, ConvBn, LayerNorm, LayerNorm2d, Linear};
use crate::SamError;
use mesa_tch::WeightStore;

/// Side of the square encoder input.
pub const IMAGE_SIZE: i64 = 1024;
/// Side of the square image embedding.
pub const EMBED_SIZE: i64 = 64;
/// Channels of the image embedding.
pub const EMBED_DIM: i64 = 256;

const EMBED_DIMS: [i64; 4] = [64, 128, 160, 320];
const DEPTHS: [usize; 4] = [2, 2, 6, 2];
const NUM_HEADS: [i64; 4] = [2, 4, 5, 10];
const WINDOW_SIZES: [i64; 4] = [7, 7, 14, 7];
const MLP_RATIO: i64 = 4;
const MBCONV_EXPAND: i64 = 4;

/// `MBConv`: 1×1 expand, 3×3 depthwise, 1×1 project, residual, GELU.
#[derive(Debug)]
struct MbConv {
    conv1: ConvBn,
    conv2: ConvBn,
    conv3: ConvBn,
}

impl MbConv {
    fn load(w: &WeightStore, p: &str, dim: i64) -> Result<Self, SamError> {
        let hidden = dim * MBCONV_EXPAND;
        Ok(Self {
            conv1: ConvBn::load(w, &format!("{p}.conv1"), dim, hidden, 1, 1, 0, 1)?,
            conv2: ConvBn::load(w, &format!("{p}.conv2"), hidden, hidden, 3, 1, 1, hidden)?,
            conv3: ConvBn::load(w, &format!("{p}.conv3"), hidden, dim, 1, 1, 0, 1)?,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor, SamError> {
        let y = gelu(&self.conv1.forward(x)?)?;
        let y = gelu(&self.conv2.forward(&y)?)?;
        let y = self.conv3.forward(&y)?;
        gelu(&y.f_add(x)?)
    }
}

/// `PatchMerging`: `(B, C, H, W)` or `(B, H·W, C)` → `(B, H'·W', C')`.
#[derive(Debug)]
struct PatchMerging {
    conv1: ConvBn,
    conv2: ConvBn,
    conv3: ConvBn,
    resolution: i64,
}

impl PatchMerging {
    fn load(
        w: &WeightStore,
        p: &str,
        resolution: i64,
        dim: i64,
        out_dim: i64,
    ) -> Result<Self, SamError> {
        // The reference keeps the resolution for its last merge (out_dim 320, 448 or 576).
        let stride = if matches!(out_dim, 320 | 448 | 576) {
            1
        } else {
            2
        };
        Ok(Self {
            conv1: ConvBn::load(w, &format!("{p}.conv1"), dim, out_dim, 1, 1, 0, 1)?,
            conv2: ConvBn::load(
                w,
                &format!("{p}.conv2"),
                out_dim,
                out_dim,
                3,
                stride,
                1,
                out_dim,
            )?,
            conv3: ConvBn::load(w, &format!("{p}.conv3"), out_dim, out_dim, 1, 1, 0, 1)?,
            resolution,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor, SamError> {
        let x = if x.dim() == 3 {
            let b = x.size()[0];
            x.f_view([b, self.resolution, self.resolution, -1])?
                .f_permute([0, 3, 1, 2])?
        } else {
            x.shallow_clone()
        };
        let y = gelu(&self.conv1.forward(&x)?)?;
        let y = gelu(&self.conv2.forward(&y)?)?;
        let y = self.conv3.forward(&y)?;
        Ok(y.f_flatten(2, -1)?.f_transpose(1, 2)?)
    }
}

/// TinyViT's window `Attention` with its learned relative-offset biases.
#[derive(Debug)]
struct WindowAttention {
    norm: LayerNorm,
    qkv: Linear,
    proj: Linear,
    /// `attention_biases[:, attention_bias_idxs]`: `(heads, N, N)`.
    bias: Tensor,
    heads: i64,
    key_dim: i64,
    scale: f64,
}

impl WindowAttention {
    fn load(w: &WeightStore, p: &str, dim: i64, heads: i64, window: i64) -> Result<Self, SamError> {
        let key_dim = dim / heads;
        // attn_ratio = 1: d = key_dim, qkv width = 3 · key_dim · heads.
        let h = 3 * key_dim * heads;
        let (idxs, n_offsets) = attention_bias_idxs(window);
        let biases = w.get(&format!("{p}.attention_biases"), &[heads, n_offsets])?;
        let n = window * window;
        let idx = Tensor::f_from_slice(&idxs)?.f_to_device(biases.device())?;
        let bias = biases
            .f_index_select(1, &idx)?
            .f_view([heads, n, n])?
            .f_contiguous()?;
        Ok(Self {
            norm: LayerNorm::load(w, &format!("{p}.norm"), dim)?,
            qkv: Linear::load(w, &format!("{p}.qkv"), dim, h)?,
            proj: Linear::load(w, &format!("{p}.proj"), key_dim * heads, dim)?,
            bias,
            heads,
            key_dim,
            scale: (key_dim as f64).powf(-0.5),
        })
    }

    /// `(B, N, C)` → `(B, N, C)`.
    fn forward(&self, x: &Tensor) -> Result<Tensor, SamError> {
        let s = x.size();
        let (b, n) = (s[0], s[1]);
        let x = self.norm.forward(x)?;
        let qkv = self
            .qkv
            .forward(&x)?
            .f_view([b, n, self.heads, 3 * self.key_dim])?;
        let parts = qkv.f_split_with_sizes([self.key_dim, self.key_dim, self.key_dim], 3)?;
        let q = parts[0].f_permute([0, 2, 1, 3])?;
        let k = parts[1].f_permute([0, 2, 1, 3])?;
        let v = parts[2].f_permute([0, 2, 1, 3])?;
        let attn = q
            .f_matmul(&k.f_transpose(-2, -1)?)?
            .f_mul_scalar(self.scale)?
            .f_add(&self.bias)?
            .f_softmax(-1, Kind::Float)?;
        let y =
            attn.f_matmul(&v)?
                .f_transpose(1, 2)?
                .f_reshape([b, n, self.heads * self.key_dim])?;
        Ok(self.proj.forward(&y)?)
    }
}

/// The reference's `attention_bias_idxs` for a `window × window` window (row-major points,
/// offsets numbered in order of first appearance) and the number of distinct offsets.
fn attention_bias_idxs(window: i64) -> (Vec<i64>, i64) {
    let points: Vec<(i64, i64)> = (0..window)
        .flat_map(|i| (0..window).map(move |j| (i, j)))
        .collect();
    let mut offsets: std::collections::HashMap<(i64, i64), i64> = Default::default();
    let mut idxs = Vec::with_capacity(points.len() * points.len());
    for p1 in &points {
        for p2 in &points {
            let off = ((p1.0 - p2.0).abs(), (p1.1 - p2.1).abs());
            let next = offsets.len() as i64;
            idxs.push(*offsets.entry(off).or_insert(next));
        }
    }
    (idxs, offsets.len() as i64)
}

/// `Mlp`: LayerNorm, fc1, GELU, fc2.
#[derive(Debug)]
struct Mlp {
    norm: LayerNorm,
    fc1: Linear,
    fc2: Linear,
}

impl Mlp {
    fn load(w: &WeightStore, p: &str, dim: i64, hidden: i64) -> Result<Self, SamError> {
        Ok(Self {
            norm: LayerNorm::load(w, &format!("{p}.norm"), dim)?,
            fc1: Linear::load(w, &format!("{p}.fc1"), dim, hidden)?,
            fc2: Linear::load(w, &format!("{p}.fc2"), hidden, dim)?,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor, SamError> {
        let y = self.fc1.forward(&self.norm.forward(x)?)?;
        Ok(self.fc2.forward(&gelu(&y)?)?)
    }
}

/// `TinyViTBlock`: windowed attention (zero padding to whole windows, padded tokens attended
/// as in the reference), depthwise 3×3 local convolution, MLP.
#[derive(Debug)]
struct TinyVitBlock {
    attn: WindowAttention,
    local_conv: ConvBn,
    mlp: Mlp,
    resolution: i64,
    window: i64,
    dim: i64,
}

impl TinyVitBlock {
    fn load(
        w: &WeightStore,
        p: &str,
        dim: i64,
        resolution: i64,
        heads: i64,
        window: i64,
    ) -> Result<Self, SamError> {
        Ok(Self {
            attn: WindowAttention::load(w, &format!("{p}.attn"), dim, heads, window)?,
            local_conv: ConvBn::load(w, &format!("{p}.local_conv"), dim, dim, 3, 1, 1, dim)?,
            mlp: Mlp::load(w, &format!("{p}.mlp"), dim, dim * MLP_RATIO)?,
            resolution,
            window,
            dim,
        })
    }

    /// `(B, L, C)` → `(B, L, C)`.
    fn forward(&self, x: &Tensor) -> Result<Tensor, SamError> {
        let (h, ws, c) = (self.resolution, self.window, self.dim);
        let b = x.size()[0];
        let l = h * h;
        let attn = if h == ws {
            self.attn.forward(x)?
        } else {
            let mut y = x.f_view([b, h, h, c])?;
            let pad = (ws - h % ws) % ws;
            if pad > 0 {
                y = y.f_constant_pad_nd([0, 0, 0, pad, 0, pad])?;
            }
            let ph = h + pad;
            let nw = ph / ws;
            let y = y
                .f_view([b, nw, ws, nw, ws, c])?
                .f_transpose(2, 3)?
                .f_reshape([b * nw * nw, ws * ws, c])?;
            let y = self.attn.forward(&y)?;
            let mut y = y
                .f_view([b, nw, nw, ws, ws, c])?
                .f_transpose(2, 3)?
                .f_reshape([b, ph, ph, c])?;
            if pad > 0 {
                y = y.f_narrow(1, 0, h)?.f_narrow(2, 0, h)?.f_contiguous()?;
            }
            y.f_view([b, l, c])?
        };
        let x = x.f_add(&attn)?;
        let y = x.f_transpose(1, 2)?.f_reshape([b, c, h, h])?;
        let y = self.local_conv.forward(&y)?;
        let x = y.f_view([b, c, l])?.f_transpose(1, 2)?;
        let m = self.mlp.forward(&x)?;
        Ok(x.f_add(&m)?)
    }
}

#[derive(Debug)]
enum Stage {
    Conv(Vec<MbConv>),
    Attn(Vec<TinyVitBlock>),
}

/// The TinyViT image encoder of MobileSAM (weights `image_encoder.*`).
#[derive(Debug)]
pub struct TinyVit {
    embed0: ConvBn,
    embed1: ConvBn,
    stages: Vec<(Stage, Option<PatchMerging>)>,
    neck0: Tensor,
    neck1: LayerNorm2d,
    neck2: Tensor,
    neck3: LayerNorm2d,
}

impl TinyVit {
    pub(crate) fn load(w: &WeightStore) -> Result<Self, SamError> {
        let p = "image_encoder";
        let d0 = EMBED_DIMS[0];
        let embed0 = ConvBn::load(w, &format!("{p}.patch_embed.seq.0"), 3, d0 / 2, 3, 2, 1, 1)?;
        let embed1 = ConvBn::load(w, &format!("{p}.patch_embed.seq.2"), d0 / 2, d0, 3, 2, 1, 1)?;
        let patches = IMAGE_SIZE / 4;
        let mut stages = Vec::new();
        for i in 0..4 {
            let dim = EMBED_DIMS[i];
            let res = patches / (1 << if i == 3 { 2 } else { i });
            let sp = format!("{p}.layers.{i}");
            let stage = if i == 0 {
                Stage::Conv(
                    (0..DEPTHS[i])
                        .map(|j| MbConv::load(w, &format!("{sp}.blocks.{j}"), dim))
                        .collect::<Result<_, _>>()?,
                )
            } else {
                Stage::Attn(
                    (0..DEPTHS[i])
                        .map(|j| {
                            TinyVitBlock::load(
                                w,
                                &format!("{sp}.blocks.{j}"),
                                dim,
                                res,
                                NUM_HEADS[i],
                                WINDOW_SIZES[i],
                            )
                        })
                        .collect::<Result<_, _>>()?,
                )
            };
            let down = if i < 3 {
                Some(PatchMerging::load(
                    w,
                    &format!("{sp}.downsample"),
                    res,
                    dim,
                    EMBED_DIMS[i + 1],
                )?)
            } else {
                None
            };
            stages.push((stage, down));
        }
        let last = EMBED_DIMS[3];
        Ok(Self {
            embed0,
            embed1,
            stages,
            neck0: w.get(&format!("{p}.neck.0.weight"), &[EMBED_DIM, last, 1, 1])?,
            neck1: LayerNorm2d::load(w, &format!("{p}.neck.1"), EMBED_DIM)?,
            neck2: w.get(&format!("{p}.neck.2.weight"), &[EMBED_DIM, EMBED_DIM, 3, 3])?,
            neck3: LayerNorm2d::load(w, &format!("{p}.neck.3"), EMBED_DIM)?,
        })
    }

    /// `(B, 3, 1024, 1024)` normalised pixels → `(B, 256, 64, 64)` image embedding.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor, SamError> {
        let s = x.size();
        if s.len() != 4 || s[1] != 3 || s[2] != IMAGE_SIZE || s[3] != IMAGE_SIZE {
            return Err(SamError::Input(format!(
                "the encoder takes (B, 3, {IMAGE_SIZE}, {IMAGE_SIZE}), got {s:?}"
            )));
        }
        let b = s[0];
        let _span = tracing::debug_span!("sam.tinyvit", batch = b).entered();
        let x = x.f_to_kind(Kind::Float)?;
        let mut x = self.embed1.forward(&gelu(&self.embed0.forward(&x)?)?)?;
        for (i, (stage, down)) in self.stages.iter().enumerate() {
            let _s = tracing::trace_span!("sam.tinyvit.stage", i).entered();
            match stage {
                Stage::Conv(blocks) => {
                    for blk in blocks {
                        x = blk.forward(&x)?;
                    }
                }
                Stage::Attn(blocks) => {
                    for blk in blocks {
                        x = blk.forward(&x)?;
                    }
                }
            }
            if let Some(d) = down {
                x = d.forward(&x)?;
            }
        }
        let c = x.size()[2];
        let x = x
            .f_view([b, EMBED_SIZE, EMBED_SIZE, c])?
            .f_permute([0, 3, 1, 2])?;
        let x = x.f_conv2d(&self.neck0, None::<&Tensor>, [1, 1], [0, 0], [1, 1], 1)?;
        let x = self.neck1.forward(&x)?;
        let x = x.f_conv2d(&self.neck2, None::<&Tensor>, [1, 1], [1, 1], [1, 1], 1)?;
        self.neck3.forward(&x)
    }
}

#[cfg(test)]
mod tests {
    use super::attention_bias_idxs;

    #[test]
    fn bias_offsets_count_as_in_the_reference() {
        let (idx, n) = attention_bias_idxs(7);
        assert_eq!(n, 49);
        assert_eq!(idx.len(), 49 * 49);
        assert_eq!(idx[0], 0);
        let (_, n14) = attention_bias_idxs(14);
        assert_eq!(n14, 196);
    }
}
