//! Area crops: where to cut (ARPM / OAR) and the cutting itself.

use mesa_core::{Affine2, BoxF, RgbImage, Size};
use serde::{Deserialize, Serialize};

/// How an area box becomes a crop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CropMode {
    /// Aspect-ratio-of-point-matcher crop (the paper's ARPM, supp. "Area Image Cropping"): the
    /// box is widened about its centre to the matcher's input aspect, then spread, then shifted
    /// inside the image; resized to exactly the matcher's input size.
    Arpm,
    /// Original-aspect crop (ablation): the spread box keeps its own aspect and is resized to fit
    /// inside the matcher's input size.
    Oar,
}

/// Crop parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CropConfig {
    /// ARPM or OAR.
    pub mode: CropMode,
    /// Spread ratio r_s applied to the (aspect-corrected) box about its centre.
    pub spread: f32,
    /// The point matcher's input size (crop frame size for ARPM; the bound for OAR).
    pub crop_size: Size,
}

/// The default crop size handed to point matchers (MESA's A2PM: 640×640).
pub const DEFAULT_CROP_SIZE: Size = Size::new(640, 640);

impl Default for CropConfig {
    fn default() -> Self {
        Self {
            mode: CropMode::Arpm,
            spread: 1.2,
            crop_size: DEFAULT_CROP_SIZE,
        }
    }
}

/// A planned crop: the pixel region cut from the image and the transforms between frames.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AreaCrop {
    /// The cut region in the image frame (integer-aligned, inside the image).
    pub crop_box_in_image: BoxF,
    /// Size of the crop raster handed to the point matcher.
    pub crop_size: Size,
    /// Image frame → crop frame.
    pub crop_from_image: Affine2,
    /// Crop frame → image frame.
    pub image_from_crop: Affine2,
}

/// Plans the crop of `area_in_image` (image frame of an image of size `image`).
/// Returns `None` for a non-finite, inverted or empty box, or one that misses the image.
pub fn plan_crop(area_in_image: BoxF, image: Size, config: &CropConfig) -> Option<AreaCrop> {
    if !area_in_image.is_valid() || image.width == 0 || image.height == 0 {
        return None;
    }
    let area = area_in_image.clamp_to(image);
    let (w, h) = (area.width(), area.height());
    if w <= 0.0 || h <= 0.0 || config.crop_size.width == 0 || config.crop_size.height == 0 {
        return None;
    }
    let (cx, cy) = area.centre();
    let target = match config.mode {
        CropMode::Arpm => {
            let aspect = config.crop_size.aspect_w_over_h();
            let (wc, hc) = if w / h > aspect {
                (w * config.spread, w * config.spread / aspect)
            } else {
                (h * config.spread * aspect, h * config.spread)
            };
            BoxF::from_centre(cx, cy, wc, hc)
        }
        CropMode::Oar => BoxF::from_centre(cx, cy, w * config.spread, h * config.spread),
    };
    let placed = target.shift_inside(image);
    // Integer-aligned region inside the image.
    let x0 = placed.x0.floor().max(0.0);
    let y0 = placed.y0.floor().max(0.0);
    let x1 = placed.x1.ceil().min(image.width as f32).max(x0 + 1.0);
    let y1 = placed.y1.ceil().min(image.height as f32).max(y0 + 1.0);
    let crop_box_in_image = BoxF::new(x0, y0, x1, y1);
    let crop_size = match config.mode {
        CropMode::Arpm => config.crop_size,
        CropMode::Oar => {
            let s = (config.crop_size.width as f32 / crop_box_in_image.width())
                .min(config.crop_size.height as f32 / crop_box_in_image.height());
            Size::new(
                ((crop_box_in_image.width() * s).round() as u32).max(1),
                ((crop_box_in_image.height() * s).round() as u32).max(1),
            )
        }
    };
    let crop_from_image = Affine2::crop_from(crop_box_in_image, crop_size);
    let image_from_crop = crop_from_image.inverse().ok()?;
    Some(AreaCrop {
        crop_box_in_image,
        crop_size,
        crop_from_image,
        image_from_crop,
    })
}

/// Cuts the planned region from `image` and resizes it (bilinear, pixel-centre aligned, so it is
/// consistent with [`AreaCrop::crop_from_image`]) to [`AreaCrop::crop_size`].
pub fn cut_crop(image: &RgbImage, crop: &AreaCrop) -> RgbImage {
    let b = crop.crop_box_in_image.clamp_to(image.size());
    let (x0, y0) = (b.x0 as u32, b.y0 as u32);
    let (cw, ch) = ((b.width() as u32).max(1), (b.height() as u32).max(1));
    let (cw, ch) = (
        cw.min(image.width() - x0.min(image.width() - 1)),
        ch.min(image.height() - y0.min(image.height() - 1)),
    );
    let mut region = Vec::with_capacity(3 * cw as usize * ch as usize);
    let row = 3 * image.width() as usize;
    for y in y0..y0 + ch {
        let start = y as usize * row + 3 * x0 as usize;
        region.extend_from_slice(&image.as_raw()[start..start + 3 * cw as usize]);
    }
    let region = RgbImage::from_raw(cw, ch, region)
        .expect("the region holds 3·cw·ch bytes: ch rows of cw pixels");
    mesa_image::resize_bilinear(&region, crop.crop_size)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn arpm_wide_box_gets_matcher_aspect_and_spread() {
        let cfg = CropConfig {
            mode: CropMode::Arpm,
            spread: 1.2,
            crop_size: Size::new(640, 480),
        };
        let crop = plan_crop(
            BoxF::new(400.0, 400.0, 600.0, 450.0),
            Size::new(1280, 960),
            &cfg,
        )
        .unwrap();
        // w/h = 4 > 4/3 → Wc = 240, Hc = 180 about the centre (500, 425).
        assert_eq!(
            crop.crop_box_in_image,
            BoxF::new(380.0, 335.0, 620.0, 515.0)
        );
        assert_eq!(crop.crop_size, Size::new(640, 480));
    }

    #[test]
    fn arpm_shifts_inside_image() {
        let cfg = CropConfig::default();
        let crop = plan_crop(BoxF::new(0.0, 0.0, 100.0, 100.0), Size::new(640, 480), &cfg).unwrap();
        assert_eq!(crop.crop_box_in_image, BoxF::new(0.0, 0.0, 120.0, 120.0));
    }

    #[test]
    fn oversized_crop_is_clipped_to_image() {
        let cfg = CropConfig::default();
        let crop = plan_crop(BoxF::new(0.0, 0.0, 640.0, 400.0), Size::new(640, 480), &cfg).unwrap();
        assert_eq!(crop.crop_box_in_image, BoxF::new(0.0, 0.0, 640.0, 480.0));
    }

    #[test]
    fn invalid_boxes_are_rejected() {
        let cfg = CropConfig::default();
        assert!(plan_crop(BoxF::new(f32::NAN, 0.0, 1.0, 1.0), Size::new(10, 10), &cfg).is_none());
        assert!(plan_crop(BoxF::new(5.0, 5.0, 1.0, 1.0), Size::new(10, 10), &cfg).is_none());
        assert!(plan_crop(BoxF::new(20.0, 20.0, 30.0, 30.0), Size::new(10, 10), &cfg).is_none());
    }

    #[test]
    fn cut_crop_samples_the_right_pixels() {
        // A horizontal ramp: pixel value = x. A crop at scale 1 must copy the columns exactly.
        let (w, h) = (64u32, 48u32);
        let mut img = RgbImage::black(w, h);
        for y in 0..h {
            for x in 0..w {
                img.put(x, y, [x as u8, y as u8, 0]);
            }
        }
        let crop = AreaCrop {
            crop_box_in_image: BoxF::new(10.0, 5.0, 42.0, 37.0),
            crop_size: Size::new(32, 32),
            crop_from_image: Affine2::crop_from(
                BoxF::new(10.0, 5.0, 42.0, 37.0),
                Size::new(32, 32),
            ),
            image_from_crop: Affine2::new(1.0, 1.0, 10.0, 5.0),
        };
        let c = cut_crop(&img, &crop);
        assert_eq!(c.get(0, 0), Some([10, 5, 0]));
        assert_eq!(c.get(31, 31), Some([41, 36, 0]));
        // Downscaled by 2: crop pixel (i) centre maps to image x = 10 + 2i + 1 → mean of 2 columns.
        let crop2 = plan_crop(
            BoxF::new(0.0, 0.0, 64.0, 48.0),
            Size::new(64, 48),
            &CropConfig {
                mode: CropMode::Oar,
                spread: 1.0,
                crop_size: Size::new(32, 32),
            },
        )
        .unwrap();
        assert_eq!(crop2.crop_size, Size::new(32, 24));
        let c2 = cut_crop(&img, &crop2);
        let v = c2.get(5, 5).unwrap()[0] as f32;
        let (ix, _) = crop2.image_from_crop.apply_f32(5.5, 5.5);
        assert!(
            (v - (ix - 0.5)).abs() <= 1.0,
            "value {v} vs image x centre {ix}"
        );
    }

    proptest! {
        #[test]
        fn crop_contains_area_and_maps_back(x in 0f32..600.0, y in 0f32..440.0, w in 20f32..300.0, h in 20f32..300.0,
                                            arpm in any::<bool>()) {
            let image = Size::new(640, 480);
            let area = BoxF::new(x, y, (x + w).min(640.0), (y + h).min(480.0));
            let cfg = CropConfig { mode: if arpm { CropMode::Arpm } else { CropMode::Oar }, ..CropConfig::default() };
            let crop = plan_crop(area, image, &cfg).unwrap();
            let c = crop.crop_box_in_image;
            prop_assert!(c.is_inside(image));
            // The area lies inside its crop.
            prop_assert!(c.x0 <= area.x0 + 1e-3 && c.y0 <= area.y0 + 1e-3 && c.x1 + 1e-3 >= area.x1 && c.y1 + 1e-3 >= area.y1);
            let (u, v) = crop.crop_from_image.apply_f32(area.x0, area.y0);
            let (x2, y2) = crop.image_from_crop.apply_f32(u, v);
            prop_assert!((x2 - area.x0).abs() < 1e-2 && (y2 - area.y0).abs() < 1e-2);
            prop_assert!(crop.crop_size.width <= cfg.crop_size.width && crop.crop_size.height <= cfg.crop_size.height);
        }
    }
}
