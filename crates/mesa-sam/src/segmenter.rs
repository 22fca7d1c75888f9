//! SAM as the pipeline's segmenter: [`SamSegmenter`] implements [`mesa_core::Segment`].

use std::path::Path;

use mesa_core::{CoreError, Masks, RgbImage, Segment, Size};
use tch::Device;

use crate::{
    to_masks, AmgOptions, AutomaticMaskGenerator, MobileSam, ProgressFn, SamError, SamMask,
};

/// MobileSAM's automatic mask generator giving masks in a graph frame.
///
/// SAM sees the image at its own resolution: the encoder's resize takes the original pixels'
/// longer side to 1024 (as the reference does), and the masks are made in the original frame
/// (stability scores, boxes and NMS as the reference computes them), then resized (nearest)
/// to the graph frame; masks that vanish at that resolution are dropped. The prompt strategy
/// is the options' [`crate::SamMode`] (fast by default).
#[derive(Debug)]
pub struct SamSegmenter {
    model: MobileSam,
    options: AmgOptions,
    graph_frame: Size,
}

impl SamSegmenter {
    /// Loads MobileSAM from `weights` (`None`: the default location) on `device`, and makes
    /// the process keep freed memory for reuse ([`crate::retain_freed_memory`]).
    pub fn load(
        weights: Option<&Path>,
        device: Device,
        options: AmgOptions,
        graph_frame: Size,
    ) -> Result<Self, SamError> {
        crate::retain_freed_memory();
        Ok(Self::new(
            MobileSam::load(weights, device)?,
            options,
            graph_frame,
        ))
    }

    /// A segmenter over a loaded model.
    pub fn new(model: MobileSam, options: AmgOptions, graph_frame: Size) -> Self {
        Self {
            model,
            options,
            graph_frame,
        }
    }

    /// The generator's options.
    pub fn options(&self) -> &AmgOptions {
        &self.options
    }

    /// The model.
    pub fn model(&self) -> &MobileSam {
        &self.model
    }

    /// The graph frame the masks are given in.
    pub fn graph_frame(&self) -> Size {
        self.graph_frame
    }

    /// SAM's records for `image`, in the image's own frame (what [`SamSegmenter::segment`]
    /// maps to the graph frame).
    pub fn generate(&self, image: &RgbImage) -> Result<Vec<SamMask>, SamError> {
        AutomaticMaskGenerator::new(&self.model, self.options.clone()).generate(image)
    }

    /// The masks of `image` in the graph frame (ordered as the generator returns them).
    pub fn segment(&self, image: &RgbImage) -> Result<Masks, SamError> {
        self.segment_with_progress(image, None)
    }

    /// [`SamSegmenter::segment`] calling `progress` after every decoder batch.
    pub fn segment_with_progress(
        &self,
        image: &RgbImage,
        progress: Option<&ProgressFn<'_>>,
    ) -> Result<Masks, SamError> {
        let _span = tracing::info_span!(
            "sam_segment",
            w = image.width(),
            h = image.height(),
            mode = %self.options.mode
        )
        .entered();
        let mut generator = AutomaticMaskGenerator::new(&self.model, self.options.clone());
        if let Some(f) = progress {
            generator = generator.with_progress(f);
        }
        let records = generator.generate(image)?;
        let mut masks = to_masks(&records, image.size()).resized(self.graph_frame);
        // A sliver can vanish at graph-frame resolution; the Area Graph wants no empty areas.
        masks.entries.retain(|e| !e.mask.is_empty());
        Ok(masks)
    }
}

impl Segment for SamSegmenter {
    fn name(&self) -> &str {
        "sam"
    }
    fn segment_image(&self, image: &RgbImage) -> Result<Masks, CoreError> {
        self.segment(image)
            .map_err(|e| CoreError::backend("sam", e))
    }
}
