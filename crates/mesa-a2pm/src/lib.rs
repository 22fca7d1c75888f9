//! A2PM (Area to Point Matching, design §8): each area match is cropped from the original
//! full-resolution images, a [`PointMatcher`] matches points inside the crops, and the matches are
//! mapped back to the image frames with each crop's `image_from_crop` transform, merged over all
//! areas and de-duplicated.
//!
//! Frames: boxes given to this crate are in each image's own **image** frame (original pixels);
//! point matchers see the **crop** frame.
#![warn(missing_docs)]

mod crop;
mod merge;

pub use crop::{cut_crop, plan_crop, AreaCrop, CropConfig, CropMode};
pub use merge::grid_nms;

use mesa_core::{BoxF, CoreError, Correspondence, PointMatcher, RgbImage};

/// Errors of A2PM.
#[derive(Debug, thiserror::Error)]
pub enum A2pmError {
    /// An area box is not finite, inverted, or lies outside its image.
    #[error("area {index}: box {box_in_image:?} is invalid for a {width}x{height} image")]
    InvalidBox {
        /// Index of the area match.
        index: usize,
        /// The offending box (image frame).
        box_in_image: BoxF,
        /// Image width.
        width: u32,
        /// Image height.
        height: u32,
    },
    /// The crop size is zero.
    #[error("crop size {0}x{1} must be positive")]
    ZeroCropSize(u32, u32),
    /// The point matcher failed.
    #[error("point matcher failed on area {index}: {source}")]
    Matcher {
        /// Index of the area match.
        index: usize,
        /// The matcher's error.
        source: CoreError,
    },
}

/// Options of [`match_points_in_areas`].
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct A2pmConfig {
    /// How areas are cropped.
    pub crop: CropConfig,
    /// Cell size (image-0 pixels) of the grid NMS that removes duplicate matches found by
    /// overlapping crops; 0 disables it.
    pub nms_cell_px: f32,
    /// Drop a match whose endpoints fall outside their own area boxes (image frame).
    pub reject_outside_area: bool,
}

impl Default for A2pmConfig {
    fn default() -> Self {
        Self {
            crop: CropConfig::default(),
            nms_cell_px: 2.0,
            reject_outside_area: false,
        }
    }
}

/// Matches of one area pair, in image frames.
#[derive(Debug, Clone)]
pub struct AreaPointMatches {
    /// Index of the area match these belong to.
    pub area_index: usize,
    /// The crops used (image 0, image 1).
    pub crops: (AreaCrop, AreaCrop),
    /// Correspondences in the image frames of image 0 and image 1.
    pub correspondences: Vec<Correspondence>,
}

/// Point matches of all areas.
#[derive(Debug, Clone)]
pub struct PointMatches {
    /// Per area pair, before merging.
    pub per_area: Vec<AreaPointMatches>,
    /// All areas' matches merged and de-duplicated, in image frames.
    pub merged: Vec<Correspondence>,
}

/// Crops every area pair `(box0_in_image, box1_in_image)`, matches points inside with `matcher`,
/// maps them back to image frames and merges them.
pub fn match_points_in_areas(
    image0: &RgbImage,
    image1: &RgbImage,
    area_pairs_in_image: &[(BoxF, BoxF)],
    matcher: &mut dyn PointMatcher,
    config: &A2pmConfig,
) -> Result<PointMatches, A2pmError> {
    let _span = tracing::info_span!("a2pm", areas = area_pairs_in_image.len()).entered();
    let crop_size = config.crop.crop_size;
    if crop_size.width == 0 || crop_size.height == 0 {
        return Err(A2pmError::ZeroCropSize(crop_size.width, crop_size.height));
    }
    let mut per_area = Vec::with_capacity(area_pairs_in_image.len());
    for (index, (box0, box1)) in area_pairs_in_image.iter().enumerate() {
        let crop0 = plan_crop(*box0, image0.size(), &config.crop)
            .ok_or_else(|| invalid(index, *box0, image0))?;
        let crop1 = plan_crop(*box1, image1.size(), &config.crop)
            .ok_or_else(|| invalid(index, *box1, image1))?;
        let pixels0 = cut_crop(image0, &crop0);
        let pixels1 = cut_crop(image1, &crop1);
        let in_crops = matcher
            .match_pair(&pixels0, &pixels1)
            .map_err(|source| A2pmError::Matcher { index, source })?;
        let correspondences = in_crops
            .iter()
            .map(|c| {
                let (x0, y0) = crop0.image_from_crop.apply_f32(c.x0, c.y0);
                let (x1, y1) = crop1.image_from_crop.apply_f32(c.x1, c.y1);
                Correspondence {
                    x0,
                    y0,
                    x1,
                    y1,
                    score: c.score,
                }
            })
            .filter(|c| {
                !config.reject_outside_area
                    || (contains(box0, c.x0, c.y0) && contains(box1, c.x1, c.y1))
            })
            .collect();
        per_area.push(AreaPointMatches {
            area_index: index,
            crops: (crop0, crop1),
            correspondences,
        });
    }
    let all: Vec<Correspondence> = per_area
        .iter()
        .flat_map(|a| a.correspondences.iter().copied())
        .collect();
    let merged = if config.nms_cell_px > 0.0 {
        grid_nms(&all, config.nms_cell_px)
    } else {
        all
    };
    Ok(PointMatches { per_area, merged })
}

fn contains(b: &BoxF, x: f32, y: f32) -> bool {
    x >= b.x0 && x < b.x1 && y >= b.y0 && y < b.y1
}

fn invalid(index: usize, box_in_image: BoxF, image: &RgbImage) -> A2pmError {
    A2pmError::InvalidBox {
        index,
        box_in_image,
        width: image.width(),
        height: image.height(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mesa_core::Size;

    /// Matches each crop's centre to the other crop's centre.
    struct CentreMatcher;

    impl PointMatcher for CentreMatcher {
        fn name(&self) -> &str {
            "centre"
        }
        fn match_pair(
            &mut self,
            c0: &RgbImage,
            c1: &RgbImage,
        ) -> Result<Vec<Correspondence>, CoreError> {
            let (x0, y0) = (c0.width() as f32 / 2.0, c0.height() as f32 / 2.0);
            let (x1, y1) = (c1.width() as f32 / 2.0, c1.height() as f32 / 2.0);
            Ok(vec![Correspondence {
                x0,
                y0,
                x1,
                y1,
                score: 1.0,
            }])
        }
    }

    #[test]
    fn matches_come_back_in_image_frames() {
        let (img0, img1) = (RgbImage::black(640, 480), RgbImage::black(1280, 960));
        let pairs = [(
            BoxF::new(100.0, 100.0, 200.0, 200.0),
            BoxF::new(400.0, 300.0, 600.0, 500.0),
        )];
        let out = match_points_in_areas(
            &img0,
            &img1,
            &pairs,
            &mut CentreMatcher,
            &A2pmConfig::default(),
        )
        .unwrap();
        let c = out.merged[0];
        // ARPM keeps the box centre (no clipping here): crop centre ↦ area centre.
        assert!(
            (c.x0 - 150.0).abs() < 1e-3 && (c.y0 - 150.0).abs() < 1e-3,
            "{c:?}"
        );
        assert!(
            (c.x1 - 500.0).abs() < 1e-3 && (c.y1 - 400.0).abs() < 1e-3,
            "{c:?}"
        );
    }

    #[test]
    fn zero_crop_size_and_bad_boxes_are_errors() {
        let img = RgbImage::black(64, 48);
        let good = (
            BoxF::new(0.0, 0.0, 10.0, 10.0),
            BoxF::new(0.0, 0.0, 10.0, 10.0),
        );
        let mut cfg = A2pmConfig::default();
        cfg.crop.crop_size = Size::new(0, 640);
        let e = match_points_in_areas(&img, &img, &[good], &mut CentreMatcher, &cfg).unwrap_err();
        assert!(matches!(e, A2pmError::ZeroCropSize(0, 640)), "{e}");
        let bad = (BoxF::new(f32::NAN, 0.0, 10.0, 10.0), good.1);
        let e = match_points_in_areas(
            &img,
            &img,
            &[good, bad],
            &mut CentreMatcher,
            &A2pmConfig::default(),
        )
        .unwrap_err();
        assert!(e.to_string().starts_with("area 1:"), "{e}");
    }
}
