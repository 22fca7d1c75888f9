//! What the keypoint extractors hand LightGlue, whichever extractor it is: keypoints,
//! descriptors and the image's size ([`KeypointFeatures`], for XFeat's and ALIKED's features),
//! and what the two extractor + LightGlue matchers share: the warm-up and the
//! [`mesa_core::PointMatcher`] implementation.

use mesa_core::{Correspondence, RgbImage, Size};
use tch::Tensor;

use crate::{warm_up_image, LightGlue, LightGlueError};

/// One image's features as LightGlue takes them.
pub trait KeypointFeatures {
    /// Keypoints `(x, y)` in input-image pixels, as the extractor gives them.
    fn keypoints(&self) -> &[[f32; 2]];
    /// Their descriptors, `(N, D)`.
    fn descriptors(&self) -> &Tensor;
    /// The size of the image the keypoints were detected in.
    fn image_size(&self) -> Size;
}

/// [`KeypointFeatures`] for feature types with the fields `keypoints`, `descriptors` and
/// `image_size` (XFeat's and ALIKED's).
macro_rules! keypoint_features_of_fields {
    ($($ty:ty),+) => {$(
        impl KeypointFeatures for $ty {
            fn keypoints(&self) -> &[[f32; 2]] {
                &self.keypoints
            }
            fn descriptors(&self) -> &Tensor {
                &self.descriptors
            }
            fn image_size(&self) -> Size {
                self.image_size
            }
        }
    )+};
}

keypoint_features_of_fields!(mesa_xfeat::Features, mesa_aliked::AlikedFeatures);

impl LightGlue {
    /// Matches the features of two images ([`LightGlue::match_keypoints`]) and returns the
    /// matches as correspondences in the extractor's keypoint convention (not yet mesa-core's
    /// continuous image frame), scored by the match confidence.
    pub fn match_features<F: KeypointFeatures>(
        &self,
        f0: &F,
        f1: &F,
    ) -> Result<Vec<Correspondence>, LightGlueError> {
        let m = self.match_keypoints(
            f0.keypoints(),
            f0.descriptors(),
            f0.image_size(),
            f1.keypoints(),
            f1.descriptors(),
            f1.image_size(),
        )?;
        m.correspondences(f0.keypoints(), f1.keypoints())
    }
}

/// Warms a matcher up: `match_images` once on the [`warm_up_image`] of `size` with itself, so
/// libtorch's one-time set-up is not charged to the first real pair.
pub(crate) fn warm_up_with(
    size: Size,
    match_images: impl FnOnce(&RgbImage, &RgbImage) -> Result<Vec<Correspondence>, LightGlueError>,
) -> Result<(), LightGlueError> {
    let image = warm_up_image(size)?;
    match_images(&image, &image).map(|_| ())
}

/// [`mesa_core::PointMatcher`] for a matcher type with an inherent
/// `match_images(&self, &RgbImage, &RgbImage) -> Result<Vec<Correspondence>, LightGlueError>`,
/// under `name` (also the backend its errors name).
macro_rules! point_matcher_by_match_images {
    ($ty:ty, $name:literal) => {
        impl mesa_core::PointMatcher for $ty {
            fn name(&self) -> &str {
                $name
            }

            fn match_pair(
                &mut self,
                crop0: &mesa_core::RgbImage,
                crop1: &mesa_core::RgbImage,
            ) -> Result<Vec<mesa_core::Correspondence>, mesa_core::CoreError> {
                self.match_images(crop0, crop1)
                    .map_err(|e| mesa_core::CoreError::backend($name, e))
            }
        }
    };
}
pub(crate) use point_matcher_by_match_images;
