//! [`MobileSam`]: the three networks with their weights, and `SamPredictor`-style inference.

use std::path::Path;

use mesa_core::RgbImage;
use tch::{Device, Kind, Tensor};

use crate::decoder::{check_embedding, ImageSide, MaskDecoder, MaskOutput, PromptEncoder};
use crate::encoder::TinyVit;
use crate::preprocess::{postprocess_masks, preprocess, InputFrame, ResizeMode};
use crate::weights::{open_store, resolve_weights_path};
use crate::SamError;

/// SAM's mask threshold on logits.
pub const MASK_THRESHOLD: f64 = 0.0;

/// An image encoded once, ready for any number of prompts.
#[derive(Debug)]
pub struct ImageEmbedding {
    /// `(1, 256, 64, 64)` on the model's device.
    pub embedding: Tensor,
    /// Original and resized size.
    pub frame: InputFrame,
}

/// The label of a point prompt.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PointLabel {
    /// A point on the object (label 1).
    Foreground,
    /// A point off the object (label 0).
    Background,
}

impl PointLabel {
    fn value(self) -> i64 {
        match self {
            PointLabel::Foreground => 1,
            PointLabel::Background => 0,
        }
    }
}

/// A prompt in original-image pixels (`(x, y)`, pixel centres at integer + 0.5 as in SAM).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Prompt {
    /// Points with labels.
    pub points: Vec<([f64; 2], PointLabel)>,
    /// A box `[x0, y0, x1, y1]`.
    pub bbox: Option<[f64; 4]>,
}

impl Prompt {
    /// One foreground point.
    pub fn point(x: f64, y: f64) -> Self {
        Self {
            points: vec![([x, y], PointLabel::Foreground)],
            bbox: None,
        }
    }
    /// One box.
    pub fn boxed(b: [f64; 4]) -> Self {
        Self {
            points: Vec::new(),
            bbox: Some(b),
        }
    }
}

/// Masks predicted for one or more prompts.
#[derive(Debug)]
pub struct Prediction {
    /// Mask logits in the original image frame, `(B, M, H, W)`; a mask is `logits > 0`.
    pub logits: Tensor,
    /// Predicted IoU of each mask, `(B, M)`.
    pub iou: Tensor,
    /// Low-resolution logits `(B, M, 256, 256)`.
    pub low_res: Tensor,
}

/// MobileSAM (TinyViT image encoder, prompt encoder, mask decoder) with its pretrained weights.
#[derive(Debug)]
pub struct MobileSam {
    encoder: TinyVit,
    prompt: PromptEncoder,
    decoder: MaskDecoder,
    device: Device,
    resize: ResizeMode,
}

impl MobileSam {
    /// Loads the weights from `weights` or the default location (see
    /// [`resolve_weights_path`]) onto `device`.
    pub fn load(weights: Option<&Path>, device: Device) -> Result<Self, SamError> {
        let path = resolve_weights_path(weights);
        let _span = tracing::info_span!("sam.load", path = %path.display()).entered();
        let _guard = tch::no_grad_guard();
        let store = open_store(&path, device)?;
        Ok(Self {
            encoder: TinyVit::load(&store)?,
            prompt: PromptEncoder::load(&store)?,
            decoder: MaskDecoder::load(&store)?,
            device,
            resize: ResizeMode::Pil,
        })
    }

    /// Chooses how images are resized to 1024 (default [`ResizeMode::Pil`], as the reference).
    pub fn with_resize(mut self, mode: ResizeMode) -> Self {
        self.resize = mode;
        self
    }

    /// The device the networks run on.
    pub fn device(&self) -> Device {
        self.device
    }

    /// The image encoder.
    pub fn encoder(&self) -> &TinyVit {
        &self.encoder
    }

    /// The prompt encoder.
    pub fn prompt_encoder(&self) -> &PromptEncoder {
        &self.prompt
    }

    /// Encodes an RGB image (`SamPredictor.set_image`).
    pub fn encode(&self, image: &RgbImage) -> Result<ImageEmbedding, SamError> {
        self.encode_raw(
            image.as_raw(),
            image.width() as usize,
            image.height() as usize,
        )
    }

    /// Encodes an interleaved RGB8 raster of `width × height` pixels.
    pub fn encode_raw(
        &self,
        rgb: &[u8],
        width: usize,
        height: usize,
    ) -> Result<ImageEmbedding, SamError> {
        let _span = tracing::info_span!("sam.encode", width, height).entered();
        let _guard = tch::no_grad_guard();
        let (x, frame) = {
            let _s = tracing::debug_span!("sam.preprocess").entered();
            preprocess(rgb, width, height, self.resize, self.device)?
        };
        let embedding = self.encoder.forward(&x)?;
        Ok(ImageEmbedding { embedding, frame })
    }

    /// Masks for one prompt (`SamPredictor.predict` with `return_logits=True`): three masks
    /// with `multimask`, else the single-mask output.
    pub fn predict(
        &self,
        image: &ImageEmbedding,
        prompt: &Prompt,
        multimask: bool,
    ) -> Result<Prediction, SamError> {
        let _span = tracing::debug_span!("sam.predict").entered();
        let _guard = tch::no_grad_guard();
        let frame = &image.frame;
        let points = if prompt.points.is_empty() {
            None
        } else {
            let mut c = Vec::with_capacity(prompt.points.len() * 2);
            let mut l = Vec::with_capacity(prompt.points.len());
            for (p, lab) in &prompt.points {
                check_finite(p)?;
                let (x, y) = frame.apply_coords(p[0], p[1]);
                c.extend([x as f32, y as f32]);
                l.push(lab.value());
            }
            let n = l.len() as i64;
            Some((
                Tensor::f_from_slice(&c)?
                    .f_view([1, n, 2])?
                    .f_to_device(self.device)?,
                Tensor::f_from_slice(&l)?
                    .f_view([1, n])?
                    .f_to_device(self.device)?,
            ))
        };
        let boxes = match prompt.bbox {
            Some(b) => {
                check_finite(&b)?;
                let (x0, y0) = frame.apply_coords(b[0], b[1]);
                let (x1, y1) = frame.apply_coords(b[2], b[3]);
                Some(
                    Tensor::f_from_slice(&[x0 as f32, y0 as f32, x1 as f32, y1 as f32])?
                        .f_view([1, 4])?
                        .f_to_device(self.device)?,
                )
            }
            None => None,
        };
        let out = if multimask {
            MaskOutput::Multi
        } else {
            MaskOutput::Single
        };
        let (low_res, iou) = self.decode(
            image,
            points.as_ref().map(|(c, l)| (c, l)),
            boxes.as_ref(),
            out,
        )?;
        let logits = postprocess_masks(&low_res, frame)?;
        Ok(Prediction {
            logits,
            iou,
            low_res,
        })
    }

    /// The decoder on a batch of prompts already in the encoder's input frame (1024²):
    /// `points` `(B, N, 2)` with labels `(B, N)`, `boxes` `(B, 4)`. Returns low-resolution
    /// logits `(B, M, 256, 256)` and predicted IoUs `(B, M)` (`predict_torch` before
    /// postprocessing).
    pub fn decode(
        &self,
        image: &ImageEmbedding,
        points: Option<(&Tensor, &Tensor)>,
        boxes: Option<&Tensor>,
        output: MaskOutput,
    ) -> Result<(Tensor, Tensor), SamError> {
        let (low_res, iou, _) =
            self.decode_filtered_with(image, None, points, boxes, output, None)?;
        Ok((low_res, iou))
    }

    /// As [`MobileSam::decode`] with masks only for the prompts having an output of predicted
    /// IoU above `iou_above`: returns those masks `(K, M, 256, 256)`, the IoUs `(B, M)` of all
    /// prompts, and the K kept prompt indices (the automatic generator's first filter, applied
    /// before the costly upscaling).
    pub fn decode_filtered(
        &self,
        image: &ImageEmbedding,
        points: Option<(&Tensor, &Tensor)>,
        boxes: Option<&Tensor>,
        output: MaskOutput,
        iou_above: f32,
    ) -> Result<(Tensor, Tensor, Vec<i64>), SamError> {
        self.decode_filtered_with(image, None, points, boxes, output, Some(iou_above))
    }

    /// The decoder's prompt-independent tensors of `image`, to share between
    /// [`MobileSam::decode_filtered_with`] calls on the same image.
    pub(crate) fn decoder_side(&self, image: &ImageEmbedding) -> Result<ImageSide, SamError> {
        let _guard = tch::no_grad_guard();
        check_embedding(&image.embedding, self.device)?;
        let dense = self.prompt.no_mask_dense()?;
        self.decoder
            .image_side(&image.embedding, self.prompt.dense_pe(), &dense)
    }

    /// [`MobileSam::decode_filtered`] (masks for all prompts when `iou_above` is `None`) with
    /// the image side computed beforehand ([`MobileSam::decoder_side`] of the same `image`)
    /// or, when `None`, here.
    pub(crate) fn decode_filtered_with(
        &self,
        image: &ImageEmbedding,
        side: Option<&ImageSide>,
        points: Option<(&Tensor, &Tensor)>,
        boxes: Option<&Tensor>,
        output: MaskOutput,
        iou_above: Option<f32>,
    ) -> Result<(Tensor, Tensor, Vec<i64>), SamError> {
        let _guard = tch::no_grad_guard();
        check_embedding(&image.embedding, self.device)?;
        let sparse = self.prompt.embed(points, boxes)?;
        let dense = self.prompt.no_mask_dense()?;
        self.decoder.forward_filtered(
            &image.embedding,
            self.prompt.dense_pe(),
            &sparse,
            &dense,
            output,
            iou_above,
            side,
        )
    }

    /// Low-resolution logits → logits in the original frame of `image` (`postprocess_masks`).
    pub fn postprocess(
        &self,
        image: &ImageEmbedding,
        low_res: &Tensor,
    ) -> Result<Tensor, SamError> {
        let _guard = tch::no_grad_guard();
        postprocess_masks(low_res, &image.frame)
    }

    /// A point batch `(B, 1, 2)` with foreground labels `(B, 1)` from `(x, y)` in the input
    /// frame, on the model's device.
    pub(crate) fn point_batch(&self, pts: &[[f64; 2]]) -> Result<(Tensor, Tensor), SamError> {
        let n = pts.len() as i64;
        let flat: Vec<f64> = pts.iter().flat_map(|p| [p[0], p[1]]).collect();
        let c = Tensor::f_from_slice(&flat)?
            .f_view([n, 1, 2])?
            .f_to_device(self.device)?;
        let l = Tensor::f_ones([n, 1], (Kind::Int64, self.device))?;
        Ok((c, l))
    }
}

fn check_finite(v: &[f64]) -> Result<(), SamError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(SamError::Input(format!(
            "prompt coordinates {v:?} are not finite"
        )))
    }
}
