//! Bit masks stored inside their tight pixel box, and a set of them.

use serde::{Deserialize, Serialize};

use crate::{BoxF, CoreError, Size};

/// An integer pixel box `[x0, x1) × [y0, y1)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
pub struct PixelBox {
    /// Left column (inclusive).
    pub x0: u32,
    /// Top row (inclusive).
    pub y0: u32,
    /// Right column (exclusive).
    pub x1: u32,
    /// Bottom row (exclusive).
    pub y1: u32,
}

impl PixelBox {
    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.x1.saturating_sub(self.x0)
    }
    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.y1.saturating_sub(self.y0)
    }
    /// As a continuous box.
    pub fn to_boxf(&self) -> BoxF {
        BoxF::new(
            self.x0 as f32,
            self.y0 as f32,
            self.x1 as f32,
            self.y1 as f32,
        )
    }
    /// Whether it holds no pixel.
    pub fn is_empty(&self) -> bool {
        self.width() == 0 || self.height() == 0
    }
    /// The smallest box containing both (an empty box is ignored).
    pub fn union(&self, other: &PixelBox) -> PixelBox {
        if self.is_empty() {
            return *other;
        }
        if other.is_empty() {
            return *self;
        }
        PixelBox {
            x0: self.x0.min(other.x0),
            y0: self.y0.min(other.y0),
            x1: self.x1.max(other.x1),
            y1: self.y1.max(other.y1),
        }
    }
}

/// A binary mask over a frame of size [`Mask::frame`], stored only inside its tight bounding
/// box [`Mask::bbox`] (row-major bits of the box). An empty mask has an empty box.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mask {
    frame: Size,
    bbox: PixelBox,
    bits: Vec<bool>,
    pixel_count: u64,
}

/// The half-open bounds `(x0, y0, x1, y1)` of the set entries of a row-major grid `width`
/// wide; `None` when none is set.
fn set_bits_bounds(bits: &[bool], width: usize) -> Option<(usize, usize, usize, usize)> {
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0usize, 0usize);
    for (y, row) in bits.chunks_exact(width.max(1)).enumerate() {
        if let Some(first) = row.iter().position(|&b| b) {
            // `rposition` exists when `position` found one.
            let last = row.iter().rposition(|&b| b).unwrap_or(first);
            x0 = x0.min(first);
            x1 = x1.max(last + 1);
            y0 = y0.min(y);
            y1 = y + 1;
        }
    }
    (x0 != usize::MAX).then_some((x0, y0, x1, y1))
}

impl Mask {
    /// An empty mask over `frame`.
    pub fn empty(frame: Size) -> Self {
        Self {
            frame,
            bbox: PixelBox::default(),
            bits: Vec::new(),
            pixel_count: 0,
        }
    }

    /// From a full-frame row-major buffer of `frame.area()` booleans.
    pub fn from_full(frame: Size, full: &[bool]) -> Result<Self, CoreError> {
        if full.len() != frame.area() {
            return Err(CoreError::BufferSize {
                got: full.len(),
                width: frame.width,
                height: frame.height,
            });
        }
        let w = frame.width as usize;
        let Some((x0, y0, x1, y1)) = set_bits_bounds(full, w) else {
            return Ok(Self::empty(frame));
        };
        let bbox = PixelBox {
            x0: x0 as u32,
            y0: y0 as u32,
            x1: x1 as u32,
            y1: y1 as u32,
        };
        let mut bits = Vec::with_capacity((x1 - x0) * (y1 - y0));
        for y in y0..y1 {
            bits.extend_from_slice(&full[y * w + x0..y * w + x1]);
        }
        let pixel_count = bits.iter().filter(|&&b| b).count() as u64;
        Ok(Self {
            frame,
            bbox,
            bits,
            pixel_count,
        })
    }

    /// From bits of a box (row-major over `bbox`); the box is tightened.
    pub fn from_box_bits(frame: Size, bbox: PixelBox, bits: Vec<bool>) -> Result<Self, CoreError> {
        if bits.len() != bbox.width() as usize * bbox.height() as usize {
            return Err(CoreError::BufferSize {
                got: bits.len(),
                width: bbox.width(),
                height: bbox.height(),
            });
        }
        if bbox.x1 > frame.width || bbox.y1 > frame.height {
            return Err(CoreError::BufferSize {
                got: bits.len(),
                width: frame.width,
                height: frame.height,
            });
        }
        let m = Self {
            frame,
            bbox,
            pixel_count: bits.iter().filter(|&&b| b).count() as u64,
            bits,
        };
        Ok(m.tightened())
    }

    /// From a predicate over frame pixels inside `search` (pixels outside `search` are unset).
    pub fn from_fn(frame: Size, search: PixelBox, mut f: impl FnMut(u32, u32) -> bool) -> Self {
        let search = PixelBox {
            x0: search.x0.min(frame.width),
            y0: search.y0.min(frame.height),
            x1: search.x1.min(frame.width),
            y1: search.y1.min(frame.height),
        };
        let mut bits = Vec::with_capacity(search.width() as usize * search.height() as usize);
        for y in search.y0..search.y1 {
            for x in search.x0..search.x1 {
                bits.push(f(x, y));
            }
        }
        let pixel_count = bits.iter().filter(|&&b| b).count() as u64;
        Self {
            frame,
            bbox: search,
            bits,
            pixel_count,
        }
        .tightened()
    }

    fn tightened(self) -> Self {
        if self.pixel_count == 0 {
            return Self::empty(self.frame);
        }
        let bw = self.bbox.width() as usize;
        let Some((x0, y0, x1, y1)) = set_bits_bounds(&self.bits, bw) else {
            return Self::empty(self.frame);
        };
        if x0 == 0 && y0 == 0 && x1 == bw && y1 == self.bbox.height() as usize {
            return self;
        }
        let mut bits = Vec::with_capacity((x1 - x0) * (y1 - y0));
        for y in y0..y1 {
            bits.extend_from_slice(&self.bits[y * bw + x0..y * bw + x1]);
        }
        let bbox = PixelBox {
            x0: self.bbox.x0 + x0 as u32,
            y0: self.bbox.y0 + y0 as u32,
            x1: self.bbox.x0 + x1 as u32,
            y1: self.bbox.y0 + y1 as u32,
        };
        Self {
            frame: self.frame,
            bbox,
            bits,
            pixel_count: self.pixel_count,
        }
    }

    /// Size of the frame the mask lives in.
    pub fn frame(&self) -> Size {
        self.frame
    }
    /// Tight pixel bounding box (empty for an empty mask).
    pub fn bbox(&self) -> PixelBox {
        self.bbox
    }
    /// Number of set pixels.
    pub fn pixel_count(&self) -> u64 {
        self.pixel_count
    }
    /// Whether no pixel is set.
    pub fn is_empty(&self) -> bool {
        self.pixel_count == 0
    }
    /// Bits of the bounding box, row-major.
    pub fn box_bits(&self) -> &[bool] {
        &self.bits
    }
    /// Whether frame pixel `(x, y)` is set.
    pub fn get(&self, x: u32, y: u32) -> bool {
        let b = &self.bbox;
        if x < b.x0 || x >= b.x1 || y < b.y0 || y >= b.y1 {
            return false;
        }
        self.bits[((y - b.y0) * b.width() + (x - b.x0)) as usize]
    }
    /// The mask as a full-frame row-major buffer.
    pub fn to_full(&self) -> Vec<bool> {
        let mut full = vec![false; self.frame.area()];
        let w = self.frame.width as usize;
        let bw = self.bbox.width() as usize;
        for (dy, row) in self.bits.chunks_exact(bw.max(1)).enumerate() {
            let y = self.bbox.y0 as usize + dy;
            let x0 = self.bbox.x0 as usize;
            full[y * w + x0..y * w + x0 + bw].copy_from_slice(row);
        }
        full
    }
    /// Resized to `to` by nearest neighbour (pixel centres sampled), working only inside the box.
    pub fn resize_nearest(&self, to: Size) -> Mask {
        if to == self.frame {
            return self.clone();
        }
        if self.is_empty() {
            return Mask::empty(to);
        }
        let sx = self.frame.width as f64 / to.width as f64;
        let sy = self.frame.height as f64 / to.height as f64;
        // Target pixels whose centre falls inside the source box.
        let b = self.bbox;
        let tx0 = ((b.x0 as f64 / sx) - 0.5).floor().max(0.0) as u32;
        let ty0 = ((b.y0 as f64 / sy) - 0.5).floor().max(0.0) as u32;
        let tx1 = (((b.x1 as f64 / sx) + 0.5).ceil() as u32).min(to.width);
        let ty1 = (((b.y1 as f64 / sy) + 0.5).ceil() as u32).min(to.height);
        let search = PixelBox {
            x0: tx0,
            y0: ty0,
            x1: tx1,
            y1: ty1,
        };
        Mask::from_fn(to, search, |x, y| {
            let srcx = (((x as f64 + 0.5) * sx) as u32).min(self.frame.width - 1);
            let srcy = (((y as f64 + 0.5) * sy) as u32).min(self.frame.height - 1);
            self.get(srcx, srcy)
        })
    }
    /// The union with another mask of the same frame.
    pub fn union(&self, other: &Mask) -> Mask {
        let search = self.bbox.union(&other.bbox);
        Mask::from_fn(self.frame, search, |x, y| self.get(x, y) || other.get(x, y))
    }
    /// Number of pixels set in both masks.
    pub fn intersection_count(&self, other: &Mask) -> u64 {
        let a = self.bbox;
        let b = other.bbox;
        let (x0, y0, x1, y1) = (
            a.x0.max(b.x0),
            a.y0.max(b.y0),
            a.x1.min(b.x1),
            a.y1.min(b.y1),
        );
        let mut n = 0;
        for y in y0..y1 {
            for x in x0..x1 {
                if self.get(x, y) && other.get(x, y) {
                    n += 1;
                }
            }
        }
        n
    }
}

/// One mask with what its source said about it.
#[derive(Debug, Clone, PartialEq)]
pub struct MaskEntry {
    /// The bits, in the frame of the owning [`Masks`].
    pub mask: Mask,
    /// A quality score (SAM's `predicted_iou`), when given.
    pub score: Option<f32>,
    /// An identifier from the source (file name, label value, record index).
    pub source_id: Option<String>,
}

/// A set of masks over one frame (usually the graph frame).
#[derive(Debug, Clone, PartialEq)]
pub struct Masks {
    /// Frame all masks live in.
    pub frame: Size,
    /// The masks.
    pub entries: Vec<MaskEntry>,
}

impl Masks {
    /// An empty set over `frame`.
    pub fn new(frame: Size) -> Self {
        Self {
            frame,
            entries: Vec::new(),
        }
    }
    /// Number of masks.
    pub fn len(&self) -> usize {
        self.entries.len()
    }
    /// Whether there is no mask.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
    /// Adds a mask (must be of this set's frame).
    pub fn push(&mut self, mask: Mask, score: Option<f32>, source_id: Option<String>) {
        self.entries.push(MaskEntry {
            mask,
            score,
            source_id,
        });
    }
    /// All masks resized (nearest) to `to`.
    pub fn resized(&self, to: Size) -> Masks {
        Masks {
            frame: to,
            entries: self
                .entries
                .iter()
                .map(|e| MaskEntry {
                    mask: e.mask.resize_nearest(to),
                    score: e.score,
                    source_id: e.source_id.clone(),
                })
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn from_full_finds_tight_box() {
        let frame = Size::new(5, 4);
        let mut full = vec![false; 20];
        full[5 + 1] = true; // (1,1)
        full[2 * 5 + 3] = true; // (3,2)
        let m = Mask::from_full(frame, &full).unwrap();
        assert_eq!(
            m.bbox(),
            PixelBox {
                x0: 1,
                y0: 1,
                x1: 4,
                y1: 3
            }
        );
        assert_eq!(m.pixel_count(), 2);
        assert_eq!(m.to_full(), full);
        assert!(m.get(3, 2) && !m.get(2, 2));
    }

    #[test]
    fn wrong_buffer_is_error() {
        assert!(Mask::from_full(Size::new(3, 3), &[true; 8]).is_err());
    }

    #[test]
    fn resize_nearest_doubles() {
        let frame = Size::new(4, 4);
        let m = Mask::from_fn(
            frame,
            PixelBox {
                x0: 0,
                y0: 0,
                x1: 4,
                y1: 4,
            },
            |x, y| x == 1 && y == 2,
        );
        let r = m.resize_nearest(Size::new(8, 8));
        assert_eq!(r.pixel_count(), 4);
        assert_eq!(
            r.bbox(),
            PixelBox {
                x0: 2,
                y0: 4,
                x1: 4,
                y1: 6
            }
        );
    }

    proptest! {
        #[test]
        fn full_round_trip(bits in proptest::collection::vec(any::<bool>(), 48)) {
            let frame = Size::new(8, 6);
            let m = Mask::from_full(frame, &bits).unwrap();
            prop_assert_eq!(m.to_full(), bits.clone());
            prop_assert_eq!(m.pixel_count() as usize, bits.iter().filter(|&&b| b).count());
            let u = m.union(&m);
            prop_assert_eq!(u.to_full(), bits);
        }
    }
}
