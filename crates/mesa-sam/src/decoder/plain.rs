//! The mask decoder as the reference computes it (`MaskDecoder.predict_masks`,
//! `TwoWayTransformer`, `TwoWayAttentionBlock` of `segment_anything/modeling`), transcribed
//! line by line: the image embedding repeated per prompt, every attention on the full 256
//! channels of the image tokens, the upscaling as two transposed convolutions with the
//! checkpoint's kernels. Tests only: the oracle the factored algebra ([`super::factored`]) is
//! checked against, on random weights (no checkpoint needed).

use tch::Tensor;

use super::layers::TwoWayBlock;
use super::{MaskDecoder, MaskOutput, NUM_MASK_TOKENS};
use crate::encoder::EMBED_DIM;
use crate::nn::{gelu, LayerNorm2d};
use crate::SamError;
use mesa_tch::WeightStore;

/// `output_upscaling`: `ConvTranspose2d(256, 64, 2, stride=2)`, `LayerNorm2d(64)`, GELU,
/// `ConvTranspose2d(64, 32, 2, stride=2)`, GELU, with the kernels as the checkpoint stores
/// them (`(in, out, 2, 2)`).
struct Upscaling {
    conv0_weight: Tensor,
    conv0_bias: Tensor,
    norm: LayerNorm2d,
    conv1_weight: Tensor,
    conv1_bias: Tensor,
}

impl Upscaling {
    fn load(w: &WeightStore) -> Result<Self, SamError> {
        let p = "mask_decoder.output_upscaling";
        let (c4, c8) = (EMBED_DIM / 4, EMBED_DIM / 8);
        Ok(Self {
            conv0_weight: w.get(&format!("{p}.0.weight"), &[EMBED_DIM, c4, 2, 2])?,
            conv0_bias: w.get(&format!("{p}.0.bias"), &[c4])?,
            norm: LayerNorm2d::load(w, &format!("{p}.1"), c4)?,
            conv1_weight: w.get(&format!("{p}.3.weight"), &[c4, c8, 2, 2])?,
            conv1_bias: w.get(&format!("{p}.3.bias"), &[c8])?,
        })
    }

    /// `(B, 256, 64, 64)` → `(B, 32, 256, 256)`.
    fn forward(&self, x: &Tensor) -> Result<Tensor, SamError> {
        let up = |x: &Tensor, w: &Tensor, b: &Tensor| {
            x.f_conv_transpose2d(w, Some(b), [2, 2], [0, 0], [0, 0], 1, [1, 1])
        };
        let x = up(x, &self.conv0_weight, &self.conv0_bias)?;
        let x = gelu(&self.norm.forward(&x)?)?;
        gelu(&up(&x, &self.conv1_weight, &self.conv1_bias)?)
    }
}

impl TwoWayBlock {
    /// `TwoWayAttentionBlock.forward`: `(queries, keys)` after the block, both with their own
    /// batch (`keys` `(B, L, 256)`).
    fn forward_plain(
        &self,
        queries: &Tensor,
        keys: &Tensor,
        query_pe: &Tensor,
        key_pe: &Tensor,
    ) -> Result<(Tensor, Tensor), SamError> {
        let queries = self.self_attention(queries, query_pe)?;
        let q = queries.f_add(query_pe)?;
        let k = keys.f_add(key_pe)?;
        let attn = self.t2i.forward(&q, &k, keys)?;
        let queries = self.token_mlp(&queries, &attn)?;
        let q = queries.f_add(query_pe)?;
        let k = keys.f_add(key_pe)?;
        let attn = self.i2t.forward(&k, &q, &queries)?;
        let keys = self.norm4.forward(&keys.f_add(&attn)?)?;
        Ok((queries, keys))
    }
}

impl MaskDecoder {
    /// `MaskDecoder.forward` (`predict_masks`, then the `output` slice): low-resolution mask
    /// logits `(B, M, 256, 256)` and IoU predictions `(B, M)` for `sparse` `(B, N, 256)`, with
    /// the arguments of [`MaskDecoder::forward_filtered`].
    fn forward_plain(
        &self,
        upscaling: &Upscaling,
        image_embedding: &Tensor,
        image_pe: &Tensor,
        sparse: &Tensor,
        dense: &Tensor,
        output: MaskOutput,
    ) -> Result<(Tensor, Tensor), SamError> {
        let b = sparse.size()[0];
        let output_tokens = self
            .output_tokens
            .f_unsqueeze(0)?
            .f_expand([b, -1, -1], false)?;
        let tokens = Tensor::f_cat(&[&output_tokens, sparse], 1)?;
        let src = image_embedding
            .f_repeat_interleave_self_int(b, 0, None)?
            .f_add(dense)?;
        let pos_src = image_pe.f_repeat_interleave_self_int(b, 0, None)?;
        let s = src.size();
        let (c, h, w) = (s[1], s[2], s[3]);

        // TwoWayTransformer.forward
        let image_embedding = src.f_flatten(2, -1)?.f_permute([0, 2, 1])?;
        let image_pe = pos_src.f_flatten(2, -1)?.f_permute([0, 2, 1])?;
        let mut queries = tokens.shallow_clone();
        let mut keys = image_embedding;
        for layer in &self.layers {
            (queries, keys) = layer.forward_plain(&queries, &keys, &tokens, &image_pe)?;
        }
        let q = queries.f_add(&tokens)?;
        let k = keys.f_add(&image_pe)?;
        let attn = self.final_attn.forward(&q, &k, &keys)?;
        let hs = self.norm_final.forward(&queries.f_add(&attn)?)?;

        let iou_token_out = hs.f_select(1, 0)?;
        let mask_tokens_out = hs.f_narrow(1, 1, NUM_MASK_TOKENS)?;
        let src = keys.f_transpose(1, 2)?.f_reshape([b, c, h, w])?;
        let upscaled = upscaling.forward(&src)?;
        let hyper_in = (0..NUM_MASK_TOKENS)
            .map(|i| self.hyper[i as usize].forward(&mask_tokens_out.f_select(1, i)?))
            .collect::<Result<Vec<_>, _>>()?;
        let hyper_in = Tensor::f_stack(&hyper_in, 1)?;
        let u = upscaled.size();
        let masks = hyper_in
            .f_matmul(&upscaled.f_view([b, u[1], u[2] * u[3]])?)?
            .f_view([b, -1, u[2], u[3]])?;
        let iou_pred = self.iou_head.forward(&iou_token_out)?;
        let (first, count) = output.range();
        Ok((
            masks.f_narrow(1, first, count)?,
            iou_pred.f_narrow(1, first, count)?,
        ))
    }
}

mod tests {
    use super::*;
    use crate::decoder::PromptEncoder;
    use crate::encoder::EMBED_SIZE;
    use tch::{Device, Kind};

    /// Random tensors named and shaped as MobileSAM's prompt encoder and mask decoder
    /// weights, scaled as a trained network's are (linear weights `N(0, 1/in)`, norm weights
    /// near 1), so that every activation stays of order 1.
    #[derive(Default)]
    struct RandomWeights(Vec<(String, Tensor)>);

    impl RandomWeights {
        fn tensor(&mut self, name: &str, shape: &[i64], mean: f64, std: f64) {
            let t = Tensor::randn(shape, (Kind::Float, Device::Cpu)) * std + mean;
            self.0.push((name.to_string(), t));
        }

        fn linear(&mut self, p: &str, cin: i64, cout: i64) {
            self.tensor(
                &format!("{p}.weight"),
                &[cout, cin],
                0.0,
                (cin as f64).powf(-0.5),
            );
            self.tensor(&format!("{p}.bias"), &[cout], 0.0, 0.1);
        }

        fn norm(&mut self, p: &str, dim: i64) {
            self.tensor(&format!("{p}.weight"), &[dim], 1.0, 0.2);
            self.tensor(&format!("{p}.bias"), &[dim], 0.0, 0.1);
        }

        fn attention(&mut self, p: &str, downsample: i64) {
            let internal = EMBED_DIM / downsample;
            for n in ["q_proj", "k_proj", "v_proj"] {
                self.linear(&format!("{p}.{n}"), EMBED_DIM, internal);
            }
            self.linear(&format!("{p}.out_proj"), internal, EMBED_DIM);
        }

        fn mlp3(&mut self, p: &str, hidden: i64, cout: i64) {
            self.linear(&format!("{p}.layers.0"), EMBED_DIM, hidden);
            self.linear(&format!("{p}.layers.1"), hidden, hidden);
            self.linear(&format!("{p}.layers.2"), hidden, cout);
        }

        fn mobile_sam_decoder() -> Self {
            let d = EMBED_DIM;
            let mut w = Self::default();
            let pe = "prompt_encoder";
            w.tensor(
                &format!("{pe}.pe_layer.positional_encoding_gaussian_matrix"),
                &[2, d / 2],
                0.0,
                1.0,
            );
            for i in 0..4 {
                w.tensor(
                    &format!("{pe}.point_embeddings.{i}.weight"),
                    &[1, d],
                    0.0,
                    1.0,
                );
            }
            w.tensor(&format!("{pe}.not_a_point_embed.weight"), &[1, d], 0.0, 1.0);
            w.tensor(&format!("{pe}.no_mask_embed.weight"), &[1, d], 0.0, 1.0);
            let m = "mask_decoder";
            w.tensor(&format!("{m}.iou_token.weight"), &[1, d], 0.0, 1.0);
            let mask_tokens = [NUM_MASK_TOKENS, d];
            w.tensor(&format!("{m}.mask_tokens.weight"), &mask_tokens, 0.0, 1.0);
            let t = format!("{m}.transformer");
            for i in 0..2 {
                let l = format!("{t}.layers.{i}");
                w.attention(&format!("{l}.self_attn"), 1);
                w.norm(&format!("{l}.norm1"), d);
                w.attention(&format!("{l}.cross_attn_token_to_image"), 2);
                w.norm(&format!("{l}.norm2"), d);
                w.linear(&format!("{l}.mlp.lin1"), d, 2048);
                w.linear(&format!("{l}.mlp.lin2"), 2048, d);
                w.norm(&format!("{l}.norm3"), d);
                w.norm(&format!("{l}.norm4"), d);
                w.attention(&format!("{l}.cross_attn_image_to_token"), 2);
            }
            w.attention(&format!("{t}.final_attn_token_to_image"), 2);
            w.norm(&format!("{t}.norm_final_attn"), d);
            let u = format!("{m}.output_upscaling");
            let (c4, c8) = (d / 4, d / 8);
            let (s0, s1) = ((d as f64).powf(-0.5), (c4 as f64).powf(-0.5));
            w.tensor(&format!("{u}.0.weight"), &[d, c4, 2, 2], 0.0, s0);
            w.tensor(&format!("{u}.0.bias"), &[c4], 0.0, 0.1);
            w.norm(&format!("{u}.1"), c4);
            w.tensor(&format!("{u}.3.weight"), &[c4, c8, 2, 2], 0.0, s1);
            w.tensor(&format!("{u}.3.bias"), &[c8], 0.0, 0.1);
            for i in 0..NUM_MASK_TOKENS {
                w.mlp3(&format!("{m}.output_hypernetworks_mlps.{i}"), d, c8);
            }
            w.mlp3(&format!("{m}.iou_prediction_head"), 256, NUM_MASK_TOKENS);
            w
        }

        fn store(self) -> WeightStore {
            WeightStore::from_tensors("MobileSAM", "random".into(), self.0, Device::Cpu)
        }
    }

    /// Prompt batches in the encoder's input frame (1024² pixels): foreground, background and padding
    /// points (6 prompts: more than one transformer chunk and one upscaling chunk), boxes,
    /// points with boxes, and a single point (the batch-1 path).
    fn prompt_batches(prompt: &PromptEncoder) -> Vec<(&'static str, Tensor)> {
        let pts = |xy: &[f32], n: i64| Tensor::from_slice(xy).view([-1, n, 2]);
        let labels = |l: &[i64], n: i64| Tensor::from_slice(l).view([-1, n]);
        let boxes = |b: &[f32]| Tensor::from_slice(b).view([-1, 4]);
        let points_xy = [
            100., 200., 700., 650., //
            512., 512., 30., 990., //
            900., 80., 880., 120., //
            0., 0., 1023., 1023., //
            333.3, 666.6, 340.1, 600.2, //
            64.5, 800., 1000., 10., //
        ];
        let points_labels = [1, 0, 1, 1, 1, -1, 0, 1, 1, 0, 0, 1];
        let box_xyxy = [
            100., 150., 600., 700., 0., 0., 1024., 1024., 700., 20., 760., 90.,
        ];
        let embed = |p: Option<(&Tensor, &Tensor)>, b: Option<&Tensor>| prompt.embed(p, b).unwrap();
        let (c6, l6) = (pts(&points_xy, 2), labels(&points_labels, 2));
        let (c2, l2) = (pts(&points_xy[..4], 1), labels(&[1, 0], 1));
        let b2 = boxes(&box_xyxy[..8]);
        let (c1, l1) = (pts(&[412., 305.], 1), labels(&[1], 1));
        vec![
            ("points", embed(Some((&c6, &l6)), None)),
            ("boxes", embed(None, Some(&boxes(&box_xyxy)))),
            ("points and boxes", embed(Some((&c2, &l2)), Some(&b2))),
            ("one point", embed(Some((&c1, &l1)), None)),
        ]
    }

    fn max_abs_diff(a: &Tensor, b: &Tensor) -> f64 {
        assert_eq!(a.size(), b.size());
        (a - b).abs().max().double_value(&[])
    }

    /// The factored decoder (`forward_filtered`, as `MobileSam::decode` and the automatic
    /// generator run it) gives the plain reference form's mask logits and IoU predictions
    /// on random weights, for point, box and mixed prompts, every output choice, and with the
    /// IoU filter.
    ///
    /// Tolerance: both sides compute the same f32 function in a different order (low-rank
    /// updates, projections moved across products, dropped softmax constants), so they differ
    /// by accumulated rounding only; measured ≤ 6e-6 on mask logits of spread (standard
    /// deviation) ~1 and ≤ 5e-7 on IoU predictions. `TOL` = 1e-4 leaves > 15× margin, while
    /// a wrong term in the algebra moves the outputs by 1e-2 or more (checked by perturbing
    /// one factor: the second block's norm4 bias swapped for the first's gives 0.68 on the
    /// logits).
    #[test]
    fn factored_decoder_matches_the_plain_form_on_random_weights() {
        const TOL: f64 = 1e-4;
        let _guard = tch::no_grad_guard();
        tch::manual_seed(0x5a11);
        let store = RandomWeights::mobile_sam_decoder().store();
        let prompt = PromptEncoder::load(&store).unwrap();
        let decoder = MaskDecoder::load(&store).unwrap();
        let upscaling = Upscaling::load(&store).unwrap();
        let n = EMBED_SIZE;
        let embedding = Tensor::randn([1, EMBED_DIM, n, n], (Kind::Float, Device::Cpu));
        let pe = prompt.dense_pe();
        let dense = prompt.no_mask_dense().unwrap();
        let side = decoder.image_side(&embedding, pe, &dense).unwrap();
        for (what, sparse) in prompt_batches(&prompt) {
            let b = sparse.size()[0];
            let (want_masks, want_iou) = decoder
                .forward_plain(&upscaling, &embedding, pe, &sparse, &dense, MaskOutput::All)
                .unwrap();
            assert_eq!(want_masks.size(), [b, NUM_MASK_TOKENS, 4 * n, 4 * n]);
            // Not a vacuous comparison: logits and IoUs spread far beyond the tolerance.
            let spread = want_masks.std(true).double_value(&[]);
            eprintln!("{what}: {b} prompts, mask logits spread {spread:.3}");
            assert!(spread > 1e3 * TOL, "{what}: mask logits spread {spread}");
            assert!(want_iou.std(true).double_value(&[]) > 1e3 * TOL);
            for output in [MaskOutput::All, MaskOutput::Multi, MaskOutput::Single] {
                let (first, count) = output.range();
                let want_m = want_masks.narrow(1, first, count);
                let want_i = want_iou.narrow(1, first, count);
                let (masks, iou, kept) = decoder
                    .forward_filtered(&embedding, pe, &sparse, &dense, output, None, None)
                    .unwrap();
                assert_eq!(kept, (0..b).collect::<Vec<_>>());
                let (dm, di) = (max_abs_diff(&masks, &want_m), max_abs_diff(&iou, &want_i));
                eprintln!("{what}, {output:?}: max |Δ| mask logits {dm:.2e}, IoU {di:.2e}");
                assert!(dm <= TOL, "{what}, {output:?}: mask logits differ by {dm}");
                assert!(
                    di <= TOL,
                    "{what}, {output:?}: IoU predictions differ by {di}"
                );
            }
            // The IoU filter with the shared image side: the prompts whose best IoU is above
            // the median keep their masks, the same as the plain form's.
            let want_i = want_iou.narrow(1, 1, 3);
            let best = Vec::<f32>::try_from(want_i.amax([1i64].as_slice(), false)).unwrap();
            let mut sorted = best.clone();
            sorted.sort_by(f32::total_cmp);
            let threshold = sorted[sorted.len() / 2] - 1e-3;
            let (masks, iou, kept) = decoder
                .forward_filtered(
                    &embedding,
                    pe,
                    &sparse,
                    &dense,
                    MaskOutput::Multi,
                    Some(threshold),
                    Some(&side),
                )
                .unwrap();
            let iou_best = Vec::<f32>::try_from(iou.amax([1i64].as_slice(), false)).unwrap();
            let want_kept: Vec<i64> = (0..b)
                .filter(|&i| iou_best[i as usize] > threshold)
                .collect();
            assert!(
                !kept.is_empty() && kept == want_kept,
                "{what}: kept {kept:?}"
            );
            assert!(max_abs_diff(&iou, &want_i) <= TOL);
            let idx = Tensor::from_slice(&kept);
            let want_m = want_masks.narrow(1, 1, 3).index_select(0, &idx);
            let dm = max_abs_diff(&masks, &want_m);
            assert!(dm <= TOL, "{what}, filtered: mask logits differ by {dm}");
        }
    }
}
