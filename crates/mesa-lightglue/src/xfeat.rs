//! XFeat keypoints matched by LighterGlue: the point matcher of `mesa points --matcher
//! lighterglue`, of A2PM (`mesa match --points --matcher xfeat-lighterglue`) and the evidence
//! of the `lighterglue` area similarity.

use std::path::Path;

use mesa_core::{Correspondence, RgbImage, Size};
use mesa_xfeat::{Features, XFeat};
use tch::Device;

use crate::features::{point_matcher_by_match_images, warm_up_with};
use crate::{LightGlueError, LighterGlue};

/// Keypoints per image of [`XFeatLighterGlue`] (the package's `match_lighterglue` default).
pub const DEFAULT_TOP_K: usize = 4096;

/// Matches two XFeat feature sets with LighterGlue; correspondences in mesa-core's continuous
/// image frame ([`mesa_xfeat::to_image_frame`], as `mesa_xfeat::match_mnn_image_frame`), scored
/// by LighterGlue's match confidence.
pub fn match_features_image_frame(
    lighterglue: &LighterGlue,
    f0: &Features,
    f1: &Features,
) -> Result<Vec<Correspondence>, LightGlueError> {
    let mut c = lighterglue.match_features(f0, f1)?;
    mesa_xfeat::to_image_frame(&mut c, f0, f1);
    Ok(c)
}

/// XFeat sparse features + LighterGlue matching (the package's `XFeat.match_lighterglue`).
#[derive(Debug)]
pub struct XFeatLighterGlue {
    xfeat: XFeat,
    lighterglue: LighterGlue,
    /// Keypoints per image.
    pub top_k: usize,
}

impl XFeatLighterGlue {
    /// Both models from their weights files (`None`: the default locations) on `device`.
    pub fn load(
        xfeat_weights: Option<&Path>,
        lighterglue_weights: Option<&Path>,
        device: Device,
    ) -> Result<Self, LightGlueError> {
        let xfeat = XFeat::load(xfeat_weights, device)?;
        Ok(Self::new(
            xfeat,
            LighterGlue::load(lighterglue_weights, device)?,
        ))
    }

    /// A matcher from loaded models, with [`DEFAULT_TOP_K`] keypoints.
    pub fn new(xfeat: XFeat, lighterglue: LighterGlue) -> Self {
        Self {
            xfeat,
            lighterglue,
            top_k: DEFAULT_TOP_K,
        }
    }

    /// The keypoint network.
    pub fn xfeat(&self) -> &XFeat {
        &self.xfeat
    }

    /// The matcher network.
    pub fn lighterglue(&self) -> &LighterGlue {
        &self.lighterglue
    }

    /// Runs both networks once on a textured image of `size` (a fixed pattern, so both find
    /// keypoints), so libtorch's one-time set-up is not charged to the first real pair.
    pub fn warm_up(&self, size: Size) -> Result<(), LightGlueError> {
        warm_up_with(size, |a, b| self.match_images(a, b))
    }

    /// Detects up to [`Self::top_k`] keypoints in each image and matches them; correspondences
    /// in each image's continuous frame.
    pub fn match_images(
        &self,
        image0: &RgbImage,
        image1: &RgbImage,
    ) -> Result<Vec<Correspondence>, LightGlueError> {
        let _span = tracing::info_span!("xfeat_lighterglue", top_k = self.top_k).entered();
        let f0 = self.xfeat.detect_and_compute(image0, self.top_k)?;
        let f1 = self.xfeat.detect_and_compute(image1, self.top_k)?;
        match_features_image_frame(&self.lighterglue, &f0, &f1)
    }
}

point_matcher_by_match_images!(XFeatLighterGlue, "xfeat-lighterglue");
