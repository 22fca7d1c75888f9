//! A2PM (Area to Point Matching, from SGAM; docs/a2pm.md): each area match is cropped from the
//! original full-resolution images, a [`PointMatcher`] matches points inside the crops, and the
//! matches are mapped back to the image frames with each crop's `image_from_crop` transform,
//! merged over all areas and de-duplicated.
//!
//! Frames: boxes given to this crate are in each image's own **image** frame (original pixels);
//! point matchers see the **crop** frame.
#![warn(missing_docs)]

mod crop;
pub mod egam;
pub mod geometric;
mod merge;

pub use crop::{cut_crop, plan_crop, AreaCrop, CropConfig, CropMode, DEFAULT_CROP_SIZE};
pub use egam::{egam, AreaVerdict, EgamConfig, EgamResult};
pub use merge::grid_nms;

use mesa_core::{BoxF, CoreError, Correspondence, PointMatcher, RgbImage, Size};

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
    /// Global match collection (docs/a2pm.md): when the matched areas' boxes cover less than this
    /// share of either image ([`cover_ratio`]), the point matcher also matches the two whole
    /// images (original-aspect crops of the full frames at the matcher's input size) and those
    /// matches join the merge. 0 disables it; default [`GLOBAL_COLLECT_BELOW`] (also when a
    /// serialised configuration leaves it out).
    #[serde(default = "default_global_collect_below")]
    pub global_collect_below: f32,
    /// EGAM ([`egam`]): wrong area matches rejected by their epipolar geometry; whenever
    /// `global_collect_below > 0` the whole images are matched too (whatever the cover, as the
    /// reference) and their matches collected where they agree with the kept areas. `None`
    /// disables it.
    #[serde(default)]
    pub egam: Option<EgamConfig>,
}

/// The default global-collection threshold: areas covering < 60 % of an image.
pub const GLOBAL_COLLECT_BELOW: f32 = 0.6;

fn default_global_collect_below() -> f32 {
    GLOBAL_COLLECT_BELOW
}

/// Smallest crop side handed to a point matcher (XFeat's 1/8 grid needs 32 px for 4 cells);
/// an area pair whose crop would be smaller on a side is skipped (`skipped_areas`).
pub const MIN_CROP_SIDE_PX: u32 = 32;

impl Default for A2pmConfig {
    fn default() -> Self {
        Self {
            crop: CropConfig::default(),
            nms_cell_px: 2.0,
            reject_outside_area: false,
            global_collect_below: GLOBAL_COLLECT_BELOW,
            egam: None,
        }
    }
}

/// Share of an image of size `image` covered by the union of `boxes` (image frame), on a grid of
/// `cell_px` cells (a cell counts when its centre lies in a box). 0 for an empty image.
pub fn cover_ratio(boxes: &[BoxF], image: Size, cell_px: f32) -> f32 {
    let cell = if cell_px > 0.0 { cell_px } else { 1.0 };
    let cols = (image.width as f32 / cell).ceil() as usize;
    let rows = (image.height as f32 / cell).ceil() as usize;
    if cols == 0 || rows == 0 {
        return 0.0;
    }
    let mut covered = vec![false; cols * rows];
    for b in boxes.iter().filter(|b| b.is_valid()) {
        // Cells whose centre (c + 0.5)·cell lies in [x0, x1).
        let first = |lo: f32| ((lo / cell - 0.5).ceil().max(0.0)) as usize;
        let end = |hi: f32, n: usize| (((hi / cell - 0.5).ceil()).max(0.0) as usize).min(n);
        for r in first(b.y0)..end(b.y1, rows) {
            for c in first(b.x0)..end(b.x1, cols) {
                covered[r * cols + c] = true;
            }
        }
    }
    covered.iter().filter(|&&v| v).count() as f32 / covered.len() as f32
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
    /// Share of image 0 and of image 1 covered by the matched area boxes ([`cover_ratio`]).
    pub cover: (f32, f32),
    /// Whole-image matches (image frames) when the whole images were matched; without EGAM all
    /// of them join the merge, with EGAM the `collected` ones.
    pub global: Option<Vec<Correspondence>>,
    /// Area matches (indices into the input pairs) EGAM rejected as geometrically inconsistent.
    pub rejected_areas: Vec<usize>,
    /// Area matches (indices into the input pairs) EGAM could not judge (no area had matches
    /// enough for a geometry, or the area has none): their matches pass.
    pub unjudged_areas: Vec<usize>,
    /// Whole-image matches EGAM collected (0 without EGAM).
    pub collected: usize,
    /// Area matches (indices into the input pairs) not matched because a crop would be under
    /// [`MIN_CROP_SIDE_PX`] on a side (areas of extreme aspect ratio); the others still are.
    pub skipped_areas: Vec<usize>,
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
    let mut skipped_areas = Vec::new();
    for (index, (box0, box1)) in area_pairs_in_image.iter().enumerate() {
        let crop0 = plan_crop(*box0, image0.size(), &config.crop)
            .ok_or_else(|| invalid(index, *box0, image0))?;
        let crop1 = plan_crop(*box1, image1.size(), &config.crop)
            .ok_or_else(|| invalid(index, *box1, image1))?;
        if too_small(&crop0) || too_small(&crop1) {
            tracing::info!(
                area = index,
                "crop under {MIN_CROP_SIDE_PX} px on a side: skipped"
            );
            skipped_areas.push(index);
            continue;
        }
        let correspondences = match_crops(image0, image1, &crop0, &crop1, matcher, index)?
            .into_iter()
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
    let boxes0: Vec<BoxF> = area_pairs_in_image.iter().map(|p| p.0).collect();
    let boxes1: Vec<BoxF> = area_pairs_in_image.iter().map(|p| p.1).collect();
    let cover = (
        cover_ratio(&boxes0, image0.size(), COVER_CELL_PX),
        cover_ratio(&boxes1, image1.size(), COVER_CELL_PX),
    );
    // The areas cover too little of an image: without EGAM the whole images are matched then.
    let areas_cover_little = cover.0.min(cover.1) < config.global_collect_below;
    let global =
        if config.global_collect_below > 0.0 && (config.egam.is_some() || areas_cover_little) {
            let _span =
                tracing::info_span!("a2pm_global", cover0 = cover.0, cover1 = cover.1).entered();
            let whole = CropConfig {
                mode: CropMode::Oar,
                spread: 1.0,
                crop_size,
            };
            let index = area_pairs_in_image.len();
            let crop0 = plan_crop(image0.size().full_box(), image0.size(), &whole)
                .ok_or_else(|| invalid(index, image0.size().full_box(), image0))?;
            let crop1 = plan_crop(image1.size().full_box(), image1.size(), &whole)
                .ok_or_else(|| invalid(index, image1.size().full_box(), image1))?;
            if too_small(&crop0) || too_small(&crop1) {
                tracing::info!(
                    "whole-image crop under {MIN_CROP_SIDE_PX} px on a side: no global collection"
                );
                None
            } else {
                Some(match_crops(image0, image1, &crop0, &crop1, matcher, index)?)
            }
        } else {
            None
        };
    let mut rejected_areas = Vec::new();
    let mut unjudged_areas = Vec::new();
    let mut collected = 0;
    let all: Vec<Correspondence> = match &config.egam {
        Some(egam_config) => {
            let areas: Vec<&[Correspondence]> = per_area
                .iter()
                .map(|a| a.correspondences.as_slice())
                .collect();
            let scale = egam::threshold_scale(image0.size(), image1.size());
            let result = egam::egam(
                &areas,
                global.as_deref().unwrap_or(&[]),
                scale,
                areas_cover_little,
                egam_config,
            );
            for (a, verdict) in per_area.iter().zip(&result.verdicts) {
                match verdict {
                    AreaVerdict::Rejected => rejected_areas.push(a.area_index),
                    AreaVerdict::Unjudged => unjudged_areas.push(a.area_index),
                    AreaVerdict::Kept => {}
                }
            }
            collected = result.collected;
            result.matches
        }
        None => per_area
            .iter()
            .flat_map(|a| a.correspondences.iter().copied())
            .chain(global.iter().flatten().copied())
            .collect(),
    };
    let merged = if config.nms_cell_px > 0.0 {
        grid_nms(&all, config.nms_cell_px)
    } else {
        all
    };
    Ok(PointMatches {
        per_area,
        cover,
        global,
        rejected_areas,
        unjudged_areas,
        collected,
        skipped_areas,
        merged,
    })
}

/// Cuts both crops, runs the matcher on them and maps its crop-frame correspondences to the
/// image frames with each crop's `image_from_crop`.
fn match_crops(
    image0: &RgbImage,
    image1: &RgbImage,
    crop0: &AreaCrop,
    crop1: &AreaCrop,
    matcher: &mut dyn PointMatcher,
    index: usize,
) -> Result<Vec<Correspondence>, A2pmError> {
    let in_crops = matcher
        .match_pair(&cut_crop(image0, crop0), &cut_crop(image1, crop1))
        .map_err(|source| A2pmError::Matcher { index, source })?;
    Ok(in_crops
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
        .collect())
}

/// Cell size of the cover ratio that decides global collection.
const COVER_CELL_PX: f32 = 4.0;

/// Whether a crop is under [`MIN_CROP_SIDE_PX`] on a side.
fn too_small(c: &AreaCrop) -> bool {
    c.crop_size.width.min(c.crop_size.height) < MIN_CROP_SIDE_PX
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
        let no_global = A2pmConfig {
            global_collect_below: 0.0,
            ..A2pmConfig::default()
        };
        let out =
            match_points_in_areas(&img0, &img1, &pairs, &mut CentreMatcher, &no_global).unwrap();
        assert_eq!(out.merged.len(), 1);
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

    #[test]
    fn cover_ratio_matches_exact_areas_of_disjoint_and_overlapping_boxes() {
        let size = Size::new(100, 80);
        let a = BoxF::new(0.0, 0.0, 40.0, 40.0);
        let b = BoxF::new(20.0, 20.0, 60.0, 60.0);
        assert_eq!(cover_ratio(&[], size, 4.0), 0.0);
        assert!((cover_ratio(&[a], size, 1.0) - 1600.0 / 8000.0).abs() < 1e-6);
        // Union = 1600 + 1600 − 400.
        assert!((cover_ratio(&[a, b], size, 1.0) - 2800.0 / 8000.0).abs() < 1e-6);
        assert!((cover_ratio(&[a, b], size, 4.0) - 2800.0 / 8000.0).abs() < 0.02);
        assert_eq!(cover_ratio(&[size.full_box()], size, 4.0), 1.0);
        let bad = BoxF::new(f32::NAN, 0.0, 10.0, 10.0);
        assert_eq!(cover_ratio(&[bad], size, 4.0), 0.0);
    }

    #[test]
    fn global_collection_runs_only_when_areas_cover_too_little() {
        let img = RgbImage::black(400, 300);
        let small = (
            BoxF::new(0.0, 0.0, 100.0, 100.0),
            BoxF::new(0.0, 0.0, 100.0, 100.0),
        );
        let big = (img.size().full_box(), img.size().full_box());
        // The default threshold is GLOBAL_COLLECT_BELOW.
        let cfg = A2pmConfig {
            nms_cell_px: 0.0,
            ..A2pmConfig::default()
        };
        assert_eq!(cfg.global_collect_below, GLOBAL_COLLECT_BELOW);
        let out = match_points_in_areas(&img, &img, &[small], &mut CentreMatcher, &cfg).unwrap();
        let g = out
            .global
            .as_ref()
            .expect("small areas trigger global collection");
        // The whole-image crop's centre maps to the image centre.
        assert!(
            (g[0].x0 - 200.0).abs() < 1e-3 && (g[0].y1 - 150.0).abs() < 1e-3,
            "{g:?}"
        );
        assert_eq!(out.merged.len(), 2);
        assert!(out.cover.0 < 0.1);
        let out = match_points_in_areas(&img, &img, &[big], &mut CentreMatcher, &cfg).unwrap();
        assert!(out.global.is_none());
        assert_eq!(out.merged.len(), 1);
        let off = A2pmConfig {
            nms_cell_px: 0.0,
            global_collect_below: 0.0,
            ..A2pmConfig::default()
        };
        let out = match_points_in_areas(&img, &img, &[small], &mut CentreMatcher, &off).unwrap();
        assert!(out.global.is_none());
    }

    /// Matches only crops of at least 32 px a side, like XFeat (errors otherwise).
    struct NeedsSize;

    impl PointMatcher for NeedsSize {
        fn name(&self) -> &str {
            "needs-size"
        }
        fn match_pair(
            &mut self,
            c0: &RgbImage,
            c1: &RgbImage,
        ) -> Result<Vec<Correspondence>, CoreError> {
            if [c0.width(), c0.height(), c1.width(), c1.height()]
                .iter()
                .any(|&s| s < 32)
            {
                return Err(CoreError::backend("needs-size", "crop under 32 px"));
            }
            CentreMatcher.match_pair(c0, c1)
        }
    }

    #[test]
    fn areas_of_extreme_aspect_are_skipped_and_the_others_kept() {
        // Image 0 is a 40:1 strip: no crop of it can be 32 px high once fitted to the crop size.
        let strip = RgbImage::black(1600, 40);
        let img = RgbImage::black(640, 480);
        let pairs = [
            (
                BoxF::new(0.0, 0.0, 1600.0, 40.0),
                BoxF::new(100.0, 100.0, 200.0, 200.0),
            ),
            (
                BoxF::new(100.0, 5.0, 140.0, 35.0),
                BoxF::new(100.0, 100.0, 200.0, 200.0),
            ),
        ];
        // Aspect-preserving crops (OAR); global collection on, which for the strip is skipped too.
        let config = A2pmConfig {
            crop: CropConfig {
                mode: CropMode::Oar,
                ..CropConfig::default()
            },
            global_collect_below: 1.0,
            ..A2pmConfig::default()
        };
        let out = match_points_in_areas(&strip, &img, &pairs, &mut NeedsSize, &config).unwrap();
        assert_eq!(out.skipped_areas, vec![0]);
        assert_eq!(out.per_area.len(), 1);
        assert_eq!(out.per_area[0].area_index, 1);
        assert_eq!(out.merged.len(), 1);
        assert!(out.global.is_none());
    }
}
