//! The seams between stages: area similarity and point matching.

use serde::{Deserialize, Serialize};

use crate::{BoxF, CoreError, Masks, RgbImage};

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
