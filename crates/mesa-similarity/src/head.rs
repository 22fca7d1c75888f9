//! The learned patch-activity head (paper §3.3): descriptor + correlation-evidence embedding,
//! self/cross linear-attention layers (LoFTR/ASpan coarse style), per-patch MLP → activity logit.

use serde::{Deserialize, Serialize};
use tch::nn::{self, Module};
use tch::{Kind, Tensor};

use crate::evidence::{correlation_evidence, EVIDENCE_DIM};
use crate::point_matches::POINT_EVIDENCE_DIM;
use crate::SimilarityError;

/// Shape of the head; stored in the model card.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeadConfig {
    /// Backbone descriptor width (XFeat: 64).
    pub descriptor_dim: i64,
    /// Width `d` of the attention layers.
    pub d_model: i64,
    /// Attention heads (must divide `d_model`).
    pub n_heads: i64,
    /// Number of (self + cross) rounds `k`.
    pub n_layers: i64,
    /// Dual-softmax temperature of the evidence.
    pub evidence_temperature: f64,
    /// Whether the correlation evidence is fed to the head (the ablation without it learns nothing).
    pub use_evidence: bool,
    /// Whether per-patch point-match evidence (LighterGlue matches between the two whole
    /// images, [`crate::PointMatchEvidence::patch_channels`]) is fed to the head as well. Cards
    /// written before it existed read as `false`.
    #[serde(default)]
    pub point_evidence: bool,
}

impl Default for HeadConfig {
    fn default() -> Self {
        Self {
            descriptor_dim: 64,
            d_model: 64,
            n_heads: 4,
            n_layers: 2,
            evidence_temperature: 0.1,
            use_evidence: true,
            point_evidence: false,
        }
    }
}

/// Largest accepted [`HeadConfig::descriptor_dim`] and [`HeadConfig::d_model`].
pub const MAX_HEAD_WIDTH: i64 = 1024;
/// Largest accepted [`HeadConfig::n_layers`].
pub const MAX_HEAD_LAYERS: i64 = 16;
/// Accepted range of [`HeadConfig::evidence_temperature`] (the cosines are divided by it before
/// a softmax: below the range they overflow, above it the evidence is flat).
pub const EVIDENCE_TEMPERATURE_RANGE: std::ops::RangeInclusive<f64> = 1e-3..=1e3;

impl HeadConfig {
    /// Checks every field (ranges; `n_heads` divides `d_model`), naming the first bad one as
    /// `head.<field>` ([`SimilarityError::BadParameter`]). A head built from a config that
    /// fails this panics (division by zero, shape errors) on its first forward.
    pub fn validate(&self) -> Result<(), SimilarityError> {
        let bad = |name: &'static str, message: String| {
            Err(SimilarityError::BadParameter { name, message })
        };
        if !(1..=MAX_HEAD_WIDTH).contains(&self.descriptor_dim) {
            return bad(
                "head.descriptor_dim",
                format!("{}: must be in 1..={MAX_HEAD_WIDTH}", self.descriptor_dim),
            );
        }
        // The position encoding needs d/2 ≥ 1.
        if !(2..=MAX_HEAD_WIDTH).contains(&self.d_model) {
            return bad(
                "head.d_model",
                format!("{}: must be in 2..={MAX_HEAD_WIDTH}", self.d_model),
            );
        }
        if !(1..=self.d_model).contains(&self.n_heads) || self.d_model % self.n_heads != 0 {
            return bad(
                "head.n_heads",
                format!(
                    "{}: must be at least 1 and divide head.d_model ({})",
                    self.n_heads, self.d_model
                ),
            );
        }
        if !(0..=MAX_HEAD_LAYERS).contains(&self.n_layers) {
            return bad(
                "head.n_layers",
                format!("{}: must be in 0..={MAX_HEAD_LAYERS}", self.n_layers),
            );
        }
        let t = self.evidence_temperature;
        if !(t.is_finite() && EVIDENCE_TEMPERATURE_RANGE.contains(&t)) {
            return bad(
                "head.evidence_temperature",
                format!(
                    "{t}: must be a finite number in [{}, {}]",
                    EVIDENCE_TEMPERATURE_RANGE.start(),
                    EVIDENCE_TEMPERATURE_RANGE.end()
                ),
            );
        }
        Ok(())
    }
}

/// LoFTR's linear attention: `φ(x) = elu(x) + 1`, `out = φ(Q)(φ(K)ᵀV) / (φ(Q)·Σφ(K))`.
///
/// `q`: (B, H, L, D), `k`, `v`: (B, H, S, D) → (B, H, L, D).
pub fn linear_attention(q: &Tensor, k: &Tensor, v: &Tensor) -> Tensor {
    let q = q.elu() + 1.0;
    let k = k.elu() + 1.0;
    let kv = k.transpose(2, 3).matmul(v); // (B, H, D, D)
    let k_sum = k.sum_dim_intlist([2i64].as_slice(), true, Kind::Float); // (B, H, 1, D)
    let z = q.matmul(&k_sum.transpose(2, 3)) + 1e-6; // (B, H, L, 1)
    q.matmul(&kv) / z
}

/// One LoFTR encoder layer (attention message, LayerNorm, 2-layer MLP on `[x, message]`, residual).
#[derive(Debug)]
pub struct AttentionLayer {
    n_heads: i64,
    q: nn::Linear,
    k: nn::Linear,
    v: nn::Linear,
    merge: nn::Linear,
    mlp1: nn::Linear,
    mlp2: nn::Linear,
    norm1: nn::LayerNorm,
    norm2: nn::LayerNorm,
}

impl AttentionLayer {
    /// A layer of width `d` with `n_heads` heads under `path`.
    pub fn new(path: &nn::Path, d: i64, n_heads: i64) -> Self {
        let nb = nn::LinearConfig {
            bias: false,
            ..Default::default()
        };
        Self {
            n_heads,
            q: nn::linear(path / "q", d, d, nb),
            k: nn::linear(path / "k", d, d, nb),
            v: nn::linear(path / "v", d, d, nb),
            merge: nn::linear(path / "merge", d, d, nb),
            mlp1: nn::linear(path / "mlp1", 2 * d, 2 * d, nb),
            mlp2: nn::linear(path / "mlp2", 2 * d, d, nb),
            norm1: nn::layer_norm(path / "norm1", vec![d], Default::default()),
            norm2: nn::layer_norm(path / "norm2", vec![d], Default::default()),
        }
    }

    /// Updates `x` (B, L, d) with attention to `source` (B, S, d); self-attention when equal.
    pub fn forward(&self, x: &Tensor, source: &Tensor) -> Tensor {
        let (b, l, d) = x.size3().expect("attention input is (B, L, d)");
        let s = source.size()[1];
        let h = self.n_heads;
        let dh = d / h;
        let split = |t: Tensor, n: i64| t.view([b, n, h, dh]).transpose(1, 2);
        let q = split(self.q.forward(x), l);
        let k = split(self.k.forward(source), s);
        let v = split(self.v.forward(source), s);
        let msg = linear_attention(&q, &k, &v)
            .transpose(1, 2)
            .contiguous()
            .view([b, l, d]);
        let msg = self.norm1.forward(&self.merge.forward(&msg));
        let msg = self
            .mlp2
            .forward(&self.mlp1.forward(&Tensor::cat(&[x, &msg], 2)).relu());
        x + self.norm2.forward(&msg)
    }
}

/// LoFTR's 2-D sinusoidal position encoding for an `h × w` patch grid, (h·w, d).
pub fn position_encoding(d: i64, h: i64, w: i64) -> Tensor {
    let mut data = vec![0f32; (d * h * w) as usize];
    let quarter = (d / 4).max(1);
    for y in 0..h {
        for x in 0..w {
            let base = ((y * w + x) * d) as usize;
            for i in 0..quarter {
                let div = (-(10000f64.ln()) * (2 * i) as f64 / (d / 2) as f64).exp();
                let (xs, ys) = ((x + 1) as f64 * div, (y + 1) as f64 * div);
                let vals = [xs.sin(), xs.cos(), ys.sin(), ys.cos()];
                for (g, v) in vals.iter().enumerate() {
                    let c = (4 * i + g as i64) as usize;
                    if c < d as usize {
                        data[base + c] = *v as f32;
                    }
                }
            }
        }
    }
    Tensor::from_slice(&data).view([h * w, d])
}

/// The trainable head.
#[derive(Debug)]
pub struct SimilarityHead {
    config: HeadConfig,
    desc_proj: nn::Linear,
    evid1: nn::Linear,
    evid2: nn::Linear,
    /// Embedding of the point-match channels (only with [`HeadConfig::point_evidence`]).
    point_evid: Option<(nn::Linear, nn::Linear)>,
    self_layers: Vec<AttentionLayer>,
    cross_layers: Vec<AttentionLayer>,
    out1: nn::Linear,
    out2: nn::Linear,
}

impl SimilarityHead {
    /// Builds the head's variables under `path`.
    pub fn new(path: &nn::Path, config: HeadConfig) -> Self {
        let d = config.d_model;
        Self {
            config,
            desc_proj: nn::linear(
                path / "desc_proj",
                config.descriptor_dim,
                d,
                Default::default(),
            ),
            evid1: nn::linear(path / "evid1", EVIDENCE_DIM, d, Default::default()),
            evid2: nn::linear(path / "evid2", d, d, Default::default()),
            point_evid: config.point_evidence.then(|| {
                (
                    nn::linear(
                        path / "pevid1",
                        POINT_EVIDENCE_DIM as i64,
                        d,
                        Default::default(),
                    ),
                    nn::linear(path / "pevid2", d, d, Default::default()),
                )
            }),
            self_layers: (0..config.n_layers)
                .map(|i| AttentionLayer::new(&(path / format!("self{i}")), d, config.n_heads))
                .collect(),
            cross_layers: (0..config.n_layers)
                .map(|i| AttentionLayer::new(&(path / format!("cross{i}")), d, config.n_heads))
                .collect(),
            out1: nn::linear(path / "out1", d, d, Default::default()),
            out2: nn::linear(path / "out2", d, 1, Default::default()),
        }
    }

    /// The head's configuration.
    pub fn config(&self) -> &HeadConfig {
        &self.config
    }

    /// Per-patch activity logits of both sides.
    ///
    /// `desc0`: (B, N0, C), `desc1`: (B, N1, C), L2-normalised frozen backbone descriptors on
    /// `grid0 = (h0, w0)`, `grid1` patch grids; `points`: per-patch point-match channels
    /// `(B, N0, 3)`, `(B, N1, 3)` ([`crate::PointMatchEvidence::patch_channels`]), ignored by a
    /// head without [`HeadConfig::point_evidence`], zeros when `None` for one with it.
    pub fn forward(
        &self,
        desc0: &Tensor,
        desc1: &Tensor,
        grid0: (i64, i64),
        grid1: (i64, i64),
        points: Option<(&Tensor, &Tensor)>,
    ) -> (Tensor, Tensor) {
        let d = self.config.d_model;
        let dev = desc0.device();
        let pe0 = position_encoding(d, grid0.0, grid0.1).to_device(dev);
        let pe1 = position_encoding(d, grid1.0, grid1.1).to_device(dev);
        let mut x0 = self.desc_proj.forward(desc0) + pe0;
        let mut x1 = self.desc_proj.forward(desc1) + pe1;
        if self.config.use_evidence {
            let (e0, e1) = correlation_evidence(desc0, desc1, self.config.evidence_temperature);
            x0 += self.evid2.forward(&self.evid1.forward(&e0).relu());
            x1 += self.evid2.forward(&self.evid1.forward(&e1).relu());
        }
        if let Some((p1, p2)) = &self.point_evid {
            let zeros = |t: &Tensor| {
                let s = t.size();
                Tensor::zeros([s[0], s[1], POINT_EVIDENCE_DIM as i64], (Kind::Float, dev))
            };
            let (c0, c1) = match points {
                Some((c0, c1)) => (c0.to_device(dev), c1.to_device(dev)),
                None => (zeros(desc0), zeros(desc1)),
            };
            x0 += p2.forward(&p1.forward(&c0).relu());
            x1 += p2.forward(&p1.forward(&c1).relu());
        }
        for (sl, cl) in self.self_layers.iter().zip(&self.cross_layers) {
            x0 = sl.forward(&x0, &x0);
            x1 = sl.forward(&x1, &x1);
            x0 = cl.forward(&x0, &x1);
            x1 = cl.forward(&x1, &x0);
        }
        let l0 = self
            .out2
            .forward(&self.out1.forward(&x0).relu())
            .squeeze_dim(2);
        let l1 = self
            .out2
            .forward(&self.out1.forward(&x1).relu())
            .squeeze_dim(2);
        (l0, l1)
    }

    /// Activity maps σ⁰, σ¹ (B, N) and raw similarity `mean(σ⁰)·mean(σ¹)` (B), with optional
    /// point-match channels ([`Self::forward`]).
    pub fn activity(
        &self,
        desc0: &Tensor,
        desc1: &Tensor,
        grid0: (i64, i64),
        grid1: (i64, i64),
        points: Option<(&Tensor, &Tensor)>,
    ) -> (Tensor, Tensor, Tensor) {
        let (l0, l1) = self.forward(desc0, desc1, grid0, grid1, points);
        let s0 = l0.sigmoid();
        let s1 = l1.sigmoid();
        let sim = s0.mean_dim([1i64].as_slice(), false, Kind::Float)
            * s1.mean_dim([1i64].as_slice(), false, Kind::Float);
        (s0, s1, sim)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    fn rand_desc(b: i64, n: i64, c: i64) -> Tensor {
        let t = Tensor::randn([b, n, c], (Kind::Float, Device::Cpu));
        let n = t.norm_scalaropt_dim(2, [2i64].as_slice(), true);
        t / n
    }

    #[test]
    fn linear_attention_shapes_and_normalisation() {
        tch::manual_seed(0);
        let q = Tensor::randn([2, 4, 7, 8], (Kind::Float, Device::Cpu));
        let k = Tensor::randn([2, 4, 5, 8], (Kind::Float, Device::Cpu));
        // With constant values the attention-weighted average must return that constant.
        let v = Tensor::ones([2, 4, 5, 8], (Kind::Float, Device::Cpu)) * 3.0;
        let out = linear_attention(&q, &k, &v);
        assert_eq!(out.size(), vec![2, 4, 7, 8]);
        let err = (out - 3.0).abs().max().double_value(&[]);
        assert!(err < 1e-4, "{err}");
    }

    #[test]
    fn attention_layer_and_head_shapes() {
        tch::manual_seed(1);
        let vs = nn::VarStore::new(Device::Cpu);
        let layer = AttentionLayer::new(&(vs.root() / "l"), 16, 4);
        let x = Tensor::randn([3, 10, 16], (Kind::Float, Device::Cpu));
        let s = Tensor::randn([3, 6, 16], (Kind::Float, Device::Cpu));
        assert_eq!(layer.forward(&x, &s).size(), vec![3, 10, 16]);
        assert_eq!(layer.forward(&x, &x).size(), vec![3, 10, 16]);

        let cfg = HeadConfig {
            d_model: 16,
            n_heads: 4,
            ..Default::default()
        };
        let head = SimilarityHead::new(&vs.root(), cfg);
        let d0 = rand_desc(2, 12, 64);
        let d1 = rand_desc(2, 20, 64);
        let (s0, s1, sim) = head.activity(&d0, &d1, (3, 4), (4, 5), None);
        assert_eq!(s0.size(), vec![2, 12]);
        assert_eq!(s1.size(), vec![2, 20]);
        assert_eq!(sim.size(), vec![2]);
        let v: Vec<f32> = Vec::try_from(sim).unwrap();
        assert!(v.iter().all(|x| (0.0..=1.0).contains(x)));
    }

    #[test]
    fn batched_head_equals_one_by_one() {
        tch::manual_seed(2);
        let vs = nn::VarStore::new(Device::Cpu);
        let head = SimilarityHead::new(
            &vs.root(),
            HeadConfig {
                d_model: 16,
                n_heads: 2,
                ..Default::default()
            },
        );
        let d0 = rand_desc(3, 16, 64);
        let d1 = rand_desc(3, 16, 64);
        let (_, _, batched) = head.activity(&d0, &d1, (4, 4), (4, 4), None);
        for i in 0..3 {
            let (_, _, one) = head.activity(
                &d0.narrow(0, i, 1),
                &d1.narrow(0, i, 1),
                (4, 4),
                (4, 4),
                None,
            );
            let diff = (one.double_value(&[0]) - batched.double_value(&[i])).abs();
            assert!(diff < 1e-5, "{diff}");
        }
    }

    #[test]
    fn head_config_validation_names_the_field() {
        HeadConfig::default().validate().unwrap();
        let with = |change: &dyn Fn(&mut HeadConfig)| {
            let mut c = HeadConfig::default();
            change(&mut c);
            c
        };
        let cases = [
            (with(&|c| c.n_heads = 0), "head.n_heads"),
            (with(&|c| c.n_heads = 5), "head.n_heads"),
            (with(&|c| c.n_heads = -1), "head.n_heads"),
            (with(&|c| c.d_model = 31), "head.n_heads"),
            (with(&|c| c.d_model = 0), "head.d_model"),
            (
                with(&|c| {
                    c.d_model = 1;
                    c.n_heads = 1;
                }),
                "head.d_model",
            ),
            (with(&|c| c.d_model = 1 << 20), "head.d_model"),
            (with(&|c| c.descriptor_dim = 0), "head.descriptor_dim"),
            (with(&|c| c.n_layers = -1), "head.n_layers"),
            (with(&|c| c.n_layers = 1000), "head.n_layers"),
            (
                with(&|c| c.evidence_temperature = 0.0),
                "head.evidence_temperature",
            ),
            (
                with(&|c| c.evidence_temperature = f64::NAN),
                "head.evidence_temperature",
            ),
            (
                with(&|c| c.evidence_temperature = -0.1),
                "head.evidence_temperature",
            ),
        ];
        for (cfg, field) in cases {
            match cfg.validate() {
                Err(SimilarityError::BadParameter { name, .. }) => {
                    assert_eq!(name, field, "{cfg:?}")
                }
                other => panic!("{cfg:?}: expected BadParameter({field}), got {other:?}"),
            }
        }
    }

    /// Over a grid of small shapes, `validate` refuses exactly the shapes whose `n_heads` does
    /// not divide `d_model` (or `d_model` < 2), and every shape it accepts runs a forward pass.
    #[test]
    fn validated_shapes_run_and_only_bad_divisions_are_refused() {
        tch::manual_seed(3);
        for d_model in 0..=12 {
            for n_heads in 0..=6 {
                for n_layers in 0..=1 {
                    let cfg = HeadConfig {
                        descriptor_dim: 8,
                        d_model,
                        n_heads,
                        n_layers,
                        ..Default::default()
                    };
                    let runnable = d_model >= 2 && n_heads >= 1 && d_model % n_heads == 0;
                    assert_eq!(cfg.validate().is_ok(), runnable, "{cfg:?}");
                    if runnable {
                        let vs = nn::VarStore::new(Device::Cpu);
                        let head = SimilarityHead::new(&vs.root(), cfg);
                        let d = rand_desc(1, 4, 8);
                        let (_, _, sim) = head.activity(&d, &d, (2, 2), (2, 2), None);
                        let v = sim.double_value(&[0]);
                        assert!(v.is_finite(), "{cfg:?}: {v}");
                    }
                }
            }
        }
    }

    #[test]
    fn position_encoding_shape_and_distinct_rows() {
        let pe = position_encoding(16, 3, 4);
        assert_eq!(pe.size(), vec![12, 16]);
        let d = (pe.get(0) - pe.get(5))
            .abs()
            .sum(Kind::Float)
            .double_value(&[]);
        assert!(d > 1e-3);
    }
}
