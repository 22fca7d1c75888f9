//! Area images: grayscale rasters, crops of the graph-frame image at an area's box, resized to
//! the backbone's input (320×320 by default), and the optional spread of the box.

use mesa_core::{BoxF, RgbImage, Size};

/// A grayscale raster with values in [0, 1] (row-major).
#[derive(Debug, Clone, PartialEq)]
pub struct GrayImage {
    /// Size in pixels.
    pub size: Size,
    /// Row-major values in [0, 1].
    pub data: Vec<f32>,
}

impl GrayImage {
    /// The channel mean of an RGB image (XFeat averages the channels the same way).
    pub fn from_rgb(img: &RgbImage) -> Self {
        let data = img
            .as_raw()
            .chunks_exact(3)
            .map(|p| (p[0] as f32 + p[1] as f32 + p[2] as f32) / (3.0 * 255.0))
            .collect();
        Self {
            size: img.size(),
            data,
        }
    }

    /// A constant image.
    pub fn filled(size: Size, value: f32) -> Self {
        Self {
            size,
            data: vec![value; size.area()],
        }
    }

    /// Bilinear sample at continuous `(x, y)` (pixel centres at `i + 0.5`), edge-clamped.
    pub fn sample(&self, x: f32, y: f32) -> f32 {
        let (w, h) = (self.size.width as i64, self.size.height as i64);
        let fx = (x - 0.5).clamp(0.0, (w - 1) as f32);
        let fy = (y - 0.5).clamp(0.0, (h - 1) as f32);
        let (x0, y0) = (fx.floor() as i64, fy.floor() as i64);
        let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
        let (ax, ay) = (fx - x0 as f32, fy - y0 as f32);
        let at = |xx: i64, yy: i64| self.data[(yy * w + xx) as usize];
        let top = at(x0, y0) * (1.0 - ax) + at(x1, y0) * ax;
        let bot = at(x0, y1) * (1.0 - ax) + at(x1, y1) * ax;
        top * (1.0 - ay) + bot * ay
    }

    /// The crop at `box_in_self` resized (anisotropically, like the reference) to
    /// `out × out`; an area-averaging pre-filter of `ceil(scale)` taps per axis avoids aliasing
    /// when shrinking.
    pub fn crop_resized(&self, box_in_self: &BoxF, out: u32) -> GrayImage {
        let sx = box_in_self.width() / out as f32;
        let sy = box_in_self.height() / out as f32;
        let (tx, ty) = (sx.ceil().max(1.0) as u32, sy.ceil().max(1.0) as u32);
        let mut data = Vec::with_capacity((out * out) as usize);
        for v in 0..out {
            for u in 0..out {
                let mut acc = 0.0;
                for j in 0..ty {
                    let y = box_in_self.y0 + (v as f32 + (j as f32 + 0.5) / ty as f32) * sy;
                    for i in 0..tx {
                        let x = box_in_self.x0 + (u as f32 + (i as f32 + 0.5) / tx as f32) * sx;
                        acc += self.sample(x, y);
                    }
                }
                data.push(acc / (tx * ty) as f32);
            }
        }
        GrayImage {
            size: Size::new(out, out),
            data,
        }
    }
}

/// How an area's box becomes the crop of its area image.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AreaImageConfig {
    /// Side of the square area image fed to the backbone (multiple of 32; 320 → 40×40 patches).
    pub area_px: u32,
    /// Box spread factor about its centre before cropping (1.0 = the box itself; the reference's
    /// `expand_area` uses 1.2 after squaring).
    pub spread: f32,
}

impl Default for AreaImageConfig {
    fn default() -> Self {
        Self {
            area_px: 320,
            spread: 1.0,
        }
    }
}

impl AreaImageConfig {
    /// The patch grid side of the backbone's 1/8 features.
    pub fn grid(&self) -> u32 {
        self.area_px / 8
    }

    /// The crop box for `box_in_graph` inside an image of `size`: spread, then shifted and
    /// clipped to fit.
    pub fn crop_box(&self, box_in_graph: &BoxF, size: Size) -> BoxF {
        let b = if (self.spread - 1.0).abs() > f32::EPSILON {
            box_in_graph.scaled_about_centre(self.spread)
        } else {
            *box_in_graph
        };
        b.shift_inside(size).clamp_to(size)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crop_of_a_ramp_is_the_ramp() {
        // value = x / 100 on a 100×50 image; the crop [20, 60) × [10, 30) resized to 8×8 must
        // sample x at 20 + (u + 0.5)·5.
        let size = Size::new(100, 50);
        let data = (0..50)
            .flat_map(|_| (0..100).map(|x| (x as f32 + 0.5) / 100.0))
            .collect();
        let g = GrayImage { size, data };
        let c = g.crop_resized(&BoxF::new(20.0, 10.0, 60.0, 30.0), 8);
        for u in 0..8 {
            let want = (20.0 + (u as f32 + 0.5) * 5.0) / 100.0;
            assert!(
                (c.data[u] - want).abs() < 1e-4,
                "{u}: {} vs {want}",
                c.data[u]
            );
        }
    }
}
