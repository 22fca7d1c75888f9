//! The seams between stages: area similarity and point matching.

use serde::{Deserialize, Serialize};

use crate::{BoxF, CoreError, Masks, RgbImage, Size};

/// Which image of a pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ImageSide {
    /// The first image (image 0).
    First,
    /// The second image (image 1).
    Second,
}

/// A reference to one area of one image of the pair being matched.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AreaImageRef {
    /// Which image.
    pub side: ImageSide,
    /// Node id in that image's Area Graph (a stable key for caches).
    pub node: usize,
    /// The area's box in the graph frame of that image.
    pub box_in_graph: BoxF,
}

/// Scores pairs of areas in [0, 1] (calibrated: a true match near 1, a non-match near 0).
///
/// Implementations hold the image pair they were prepared for and cache per-area features.
pub trait AreaSimilarity {
    /// A short name (`learned`, `coverage`, `descriptor`, …).
    fn name(&self) -> &str;
    /// Scores each `(area in image 0, area in image 1)` pair; one score per pair, in order.
    fn score(&mut self, pairs: &[(AreaImageRef, AreaImageRef)]) -> Result<Vec<f32>, CoreError>;

    /// Tells the backend which pixels each area of image `side` covers, before the first
    /// [`Self::score`]; backends that only read boxes ignore it (the default).
    fn set_area_pixels(
        &mut self,
        side: ImageSide,
        areas: &AreaPixels<'_>,
    ) -> Result<(), CoreError> {
        let _ = (side, areas);
        Ok(())
    }
}

/// Which pixels the areas of one image's Area Graph cover: each node is the union of some of
/// the input masks (a mask node one, a fused node those of its parts), clipped to its box.
#[derive(Debug, Clone, Copy)]
pub struct AreaPixels<'a> {
    /// The input masks, in their own frame.
    pub masks: &'a Masks,
    /// The graph frame the boxes and the queried points live in.
    pub graph_frame: Size,
    /// Every node of the graph.
    pub nodes: &'a [NodeMasks],
}

/// One Area Graph node as [`AreaPixels`] sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeMasks {
    /// Node id (as in [`AreaImageRef::node`]).
    pub node: usize,
    /// The node's box in the graph frame.
    pub box_in_graph: BoxF,
    /// Indices into [`AreaPixels::masks`] of the masks it is made of; empty: the whole box
    /// (the root).
    pub mask_ids: Vec<usize>,
}

impl AreaPixels<'_> {
    /// Whether mask `mask` holds a pixel within `margin_px` (graph-frame pixels, Chebyshev) of
    /// the graph-frame point `p_in_graph`.
    pub fn mask_contains(&self, mask: usize, p_in_graph: [f32; 2], margin_px: f32) -> bool {
        let Some(entry) = self.masks.entries.get(mask) else {
            return false;
        };
        let frame = self.masks.frame;
        if self.graph_frame.width == 0 || self.graph_frame.height == 0 {
            return false;
        }
        let sx = frame.width as f32 / self.graph_frame.width as f32;
        let sy = frame.height as f32 / self.graph_frame.height as f32;
        let (cx, cy) = (p_in_graph[0] * sx, p_in_graph[1] * sy);
        let (rx, ry) = (margin_px * sx, margin_px * sy);
        // A point farther than the margin outside the frame touches no pixel of it.
        let reaches_frame = cx + rx >= 0.0
            && cx - rx < frame.width as f32
            && cy + ry >= 0.0
            && cy - ry < frame.height as f32;
        if !reaches_frame {
            return false;
        }
        let clamp = |v: f32, n: u32| -> Option<u32> {
            if !v.is_finite() || n == 0 {
                return None;
            }
            Some(v.floor().clamp(0.0, (n - 1) as f32) as u32)
        };
        let (Some(x0), Some(x1), Some(y0), Some(y1)) = (
            clamp(cx - rx, frame.width),
            clamp(cx + rx, frame.width),
            clamp(cy - ry, frame.height),
            clamp(cy + ry, frame.height),
        ) else {
            return false;
        };
        let b = entry.mask.bbox();
        if x1 < b.x0 || x0 >= b.x1 || y1 < b.y0 || y0 >= b.y1 {
            return false;
        }
        (y0..=y1).any(|y| (x0..=x1).any(|x| entry.mask.get(x, y)))
    }
}

/// One point correspondence `(x0, y0) ↔ (x1, y1)` with a confidence score.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Correspondence {
    /// x in the first image's frame.
    pub x0: f32,
    /// y in the first image's frame.
    pub y0: f32,
    /// x in the second image's frame.
    pub x1: f32,
    /// y in the second image's frame.
    pub y1: f32,
    /// Confidence (matcher-specific, higher is better).
    pub score: f32,
}

/// Matches points between two crops; coordinates in each crop's own frame.
pub trait PointMatcher {
    /// A short name (`xfeat`, `torchscript:…`).
    fn name(&self) -> &str;
    /// Matches `crop0` against `crop1`.
    fn match_pair(
        &mut self,
        crop0: &RgbImage,
        crop1: &RgbImage,
    ) -> Result<Vec<Correspondence>, CoreError>;
}

/// Segments an image into (possibly overlapping) areas: the built-in segmenter, SAM's automatic
/// mask generator, or any other source of masks.
pub trait Segment {
    /// A short name (`builtin`, `sam`, …).
    fn name(&self) -> &str;
    /// The masks of `image`, in the segmenter's graph frame (`Masks::frame`).
    fn segment_image(&self, image: &RgbImage) -> Result<Masks, CoreError>;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Mask;

    #[test]
    fn mask_contains_scales_points_to_the_mask_frame_and_honours_the_margin() {
        // A 100×50 mask frame under a 200×100 graph frame: mask pixel (10, 5) covers graph
        // [20, 22) × [10, 12).
        let frame = Size::new(100, 50);
        let mut full = vec![false; frame.area()];
        full[5 * 100 + 10] = true;
        let mut masks = Masks::new(frame);
        masks.push(Mask::from_full(frame, &full).unwrap(), None, None);
        let pixels = AreaPixels {
            masks: &masks,
            graph_frame: Size::new(200, 100),
            nodes: &[],
        };
        assert!(pixels.mask_contains(0, [21.0, 11.0], 0.0));
        assert!(pixels.mask_contains(0, [20.0, 10.0], 0.0));
        assert!(!pixels.mask_contains(0, [22.5, 11.0], 0.0));
        // 1.5 graph px to the right of the pixel: in with a 2 px margin, out with 1 px.
        assert!(pixels.mask_contains(0, [23.5, 11.0], 2.0));
        assert!(!pixels.mask_contains(0, [24.5, 11.0], 1.0));
        // Unknown masks, non-finite points and points outside the frame are never inside.
        assert!(!pixels.mask_contains(1, [21.0, 11.0], 0.0));
        assert!(!pixels.mask_contains(0, [f32::NAN, 11.0], 0.0));
        assert!(!pixels.mask_contains(0, [500.0, 11.0], 0.0));
        // A mask on the frame's last column: points beyond the frame do not reach it, a point
        // within the margin of the border does.
        let mut edge = Masks::new(frame);
        let mut full = vec![false; frame.area()];
        full[5 * 100 + 99] = true;
        edge.push(Mask::from_full(frame, &full).unwrap(), None, None);
        let pixels = AreaPixels {
            masks: &edge,
            ..pixels
        };
        assert!(pixels.mask_contains(0, [199.0, 11.0], 0.0));
        assert!(!pixels.mask_contains(0, [260.0, 11.0], 0.0));
        assert!(pixels.mask_contains(0, [201.0, 11.0], 2.0));
        assert!(!pixels.mask_contains(0, [205.0, 11.0], 2.0));
    }
}
