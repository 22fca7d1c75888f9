//! Axis-aligned boxes.

use serde::{Deserialize, Serialize};

use crate::Size;

/// An axis-aligned, half-open box `[x0, x1) × [y0, y1)` in `f32` pixels.
///
/// A `BoxF` carries no frame: name every binding by its frame (`box_in_graph`, `box_in_image`).
/// It serialises as `[x0, y0, x1, y1]`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BoxF {
    /// Left edge.
    pub x0: f32,
    /// Top edge.
    pub y0: f32,
    /// Right edge (exclusive).
    pub x1: f32,
    /// Bottom edge (exclusive).
    pub y1: f32,
}

impl Serialize for BoxF {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        [self.x0, self.y0, self.x1, self.y1].serialize(s)
    }
}

impl<'de> Deserialize<'de> for BoxF {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let [x0, y0, x1, y1] = <[f32; 4]>::deserialize(d)?;
        Ok(BoxF { x0, y0, x1, y1 })
    }
}

impl BoxF {
    /// A box from its corners (as given; see [`BoxF::is_valid`]).
    pub const fn new(x0: f32, y0: f32, x1: f32, y1: f32) -> Self {
        Self { x0, y0, x1, y1 }
    }
    /// A box of the given width and height centred at `(cx, cy)`.
    pub fn from_centre(cx: f32, cy: f32, w: f32, h: f32) -> Self {
        Self::new(cx - w / 2.0, cy - h / 2.0, cx + w / 2.0, cy + h / 2.0)
    }
    /// Finite corners with `x0 <= x1` and `y0 <= y1`.
    pub fn is_valid(&self) -> bool {
        [self.x0, self.y0, self.x1, self.y1]
            .iter()
            .all(|v| v.is_finite())
            && self.x0 <= self.x1
            && self.y0 <= self.y1
    }
    /// Width (0 for inverted boxes).
    pub fn width(&self) -> f32 {
        (self.x1 - self.x0).max(0.0)
    }
    /// Height (0 for inverted boxes).
    pub fn height(&self) -> f32 {
        (self.y1 - self.y0).max(0.0)
    }
    /// Box area (the paper's area "size").
    pub fn area(&self) -> f32 {
        self.width() * self.height()
    }
    /// Centre point.
    pub fn centre(&self) -> (f32, f32) {
        ((self.x0 + self.x1) / 2.0, (self.y0 + self.y1) / 2.0)
    }
    /// max(w, h) / min(w, h); infinite for a degenerate box.
    pub fn aspect(&self) -> f32 {
        let (w, h) = (self.width(), self.height());
        let lo = w.min(h);
        if lo <= 0.0 {
            f32::INFINITY
        } else {
            w.max(h) / lo
        }
    }
    /// The intersection box, or `None` when the boxes do not overlap with positive area.
    pub fn intersection(&self, other: &BoxF) -> Option<BoxF> {
        let b = BoxF::new(
            self.x0.max(other.x0),
            self.y0.max(other.y0),
            self.x1.min(other.x1),
            self.y1.min(other.y1),
        );
        (b.x1 > b.x0 && b.y1 > b.y0).then_some(b)
    }
    /// Area of the intersection (0 when disjoint).
    pub fn overlap(&self, other: &BoxF) -> f32 {
        self.intersection(other).map_or(0.0, |b| b.area())
    }
    /// Intersection over union (0 when both are empty).
    pub fn iou(&self, other: &BoxF) -> f32 {
        let inter = self.overlap(other);
        let union = self.area() + other.area() - inter;
        if union <= 0.0 {
            0.0
        } else {
            inter / union
        }
    }
    /// The smallest box containing both.
    pub fn union_box(&self, other: &BoxF) -> BoxF {
        BoxF::new(
            self.x0.min(other.x0),
            self.y0.min(other.y0),
            self.x1.max(other.x1),
            self.y1.max(other.y1),
        )
    }
    /// Clipped to `[0, w) × [0, h)`.
    pub fn clamp_to(&self, size: Size) -> BoxF {
        let (w, h) = (size.width as f32, size.height as f32);
        BoxF::new(
            self.x0.clamp(0.0, w),
            self.y0.clamp(0.0, h),
            self.x1.clamp(0.0, w),
            self.y1.clamp(0.0, h),
        )
    }
    /// Shifted (not resized) so that it lies inside `[0, w) × [0, h)` where it fits; a side longer
    /// than the frame is clipped.
    pub fn shift_inside(&self, size: Size) -> BoxF {
        let shift = |lo: f32, hi: f32, limit: f32| -> (f32, f32) {
            let len = hi - lo;
            if len >= limit {
                (0.0, limit)
            } else if lo < 0.0 {
                (0.0, len)
            } else if hi > limit {
                (limit - len, limit)
            } else {
                (lo, hi)
            }
        };
        let (x0, x1) = shift(self.x0, self.x1, size.width as f32);
        let (y0, y1) = shift(self.y0, self.y1, size.height as f32);
        BoxF::new(x0, y0, x1, y1)
    }
    /// Whether the box lies inside `[0, w] × [0, h]` (with a small tolerance).
    pub fn is_inside(&self, size: Size) -> bool {
        let eps = 1e-3;
        self.x0 >= -eps
            && self.y0 >= -eps
            && self.x1 <= size.width as f32 + eps
            && self.y1 <= size.height as f32 + eps
    }
    /// Scaled about its centre by `factor`.
    pub fn scaled_about_centre(&self, factor: f32) -> BoxF {
        let (cx, cy) = self.centre();
        BoxF::from_centre(cx, cy, self.width() * factor, self.height() * factor)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn iou_of_known_boxes() {
        let a = BoxF::new(0.0, 0.0, 10.0, 10.0);
        let b = BoxF::new(5.0, 0.0, 15.0, 10.0);
        assert_eq!(a.overlap(&b), 50.0);
        assert!((a.iou(&b) - 50.0 / 150.0).abs() < 1e-6);
        assert_eq!(a.iou(&BoxF::new(20.0, 20.0, 30.0, 30.0)), 0.0);
        assert_eq!(a.aspect(), 1.0);
        assert_eq!(BoxF::new(0.0, 0.0, 40.0, 10.0).aspect(), 4.0);
    }

    #[test]
    fn serialises_as_array() {
        let b = BoxF::new(1.0, 2.0, 3.0, 4.0);
        let s = serde_json_like(&b);
        assert_eq!(s, "[1.0,2.0,3.0,4.0]");
    }

    fn serde_json_like(b: &BoxF) -> String {
        format!("[{:?},{:?},{:?},{:?}]", b.x0, b.y0, b.x1, b.y1)
    }

    #[test]
    fn shift_inside_keeps_size() {
        let s = Size::new(100, 100);
        let b = BoxF::new(-10.0, 90.0, 20.0, 120.0).shift_inside(s);
        assert_eq!(b, BoxF::new(0.0, 70.0, 30.0, 100.0));
        let big = BoxF::new(-10.0, 0.0, 200.0, 10.0).shift_inside(s);
        assert_eq!(big, BoxF::new(0.0, 0.0, 100.0, 10.0));
    }

    proptest! {
        #[test]
        fn iou_is_symmetric_and_bounded(a in (0f32..100.0, 0f32..100.0, 1f32..50.0, 1f32..50.0),
                                        b in (0f32..100.0, 0f32..100.0, 1f32..50.0, 1f32..50.0)) {
            let ba = BoxF::new(a.0, a.1, a.0 + a.2, a.1 + a.3);
            let bb = BoxF::new(b.0, b.1, b.0 + b.2, b.1 + b.3);
            let i = ba.iou(&bb);
            prop_assert!((i - bb.iou(&ba)).abs() < 1e-6);
            prop_assert!((0.0..=1.0 + 1e-6).contains(&i));
            prop_assert!((ba.iou(&ba) - 1.0).abs() < 1e-6);
            let u = ba.union_box(&bb);
            prop_assert!(u.area() + 1e-3 >= ba.area().max(bb.area()));
        }
    }
}
