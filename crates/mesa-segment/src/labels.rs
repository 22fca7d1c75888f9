//! Where each label of a label raster lies: its bounding box and pixel count, the step from a
//! raster of component (or object) ids to one mask per id.

use mesa_core::PixelBox;

/// The pixels of one label of a label raster.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LabelExtent {
    /// The tight box of its pixels; empty ([`PixelBox::is_empty`]) when it has none.
    pub bbox: PixelBox,
    /// How many pixels carry the label.
    pub pixels: u64,
}

/// The extent of every label `0..=max` of the row-major raster `labels`, `width` pixels a row,
/// indexed by label (empty for an empty raster).
pub fn label_extents(labels: &[u32], width: usize) -> Vec<LabelExtent> {
    let n = labels.iter().map(|&l| l as usize + 1).max().unwrap_or(0);
    let none = LabelExtent {
        bbox: PixelBox {
            x0: u32::MAX,
            y0: u32::MAX,
            x1: 0,
            y1: 0,
        },
        pixels: 0,
    };
    let mut extents = vec![none; n];
    if width == 0 {
        return extents;
    }
    for (y, row) in labels.chunks_exact(width).enumerate() {
        for (x, &l) in row.iter().enumerate() {
            let e = &mut extents[l as usize];
            let (x, y) = (x as u32, y as u32);
            e.bbox.x0 = e.bbox.x0.min(x);
            e.bbox.y0 = e.bbox.y0.min(y);
            e.bbox.x1 = e.bbox.x1.max(x + 1);
            e.bbox.y1 = e.bbox.y1.max(y + 1);
            e.pixels += 1;
        }
    }
    extents
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boxes_and_counts_per_label() {
        // 4 × 2: label 0 at the corners, 1 in the middle columns, 3 at (3, 0); 2 absent.
        let labels = [0, 1, 1, 3, 0, 1, 1, 0];
        let e = label_extents(&labels, 4);
        assert_eq!(e.len(), 4);
        let b = |x0, y0, x1, y1| PixelBox { x0, y0, x1, y1 };
        assert_eq!(e[0].bbox, b(0, 0, 4, 2));
        assert_eq!(e[0].pixels, 3);
        assert_eq!(e[1].bbox, b(1, 0, 3, 2));
        assert_eq!(e[1].pixels, 4);
        assert!(e[2].bbox.is_empty() && e[2].pixels == 0);
        assert_eq!(e[3].bbox, b(3, 0, 4, 1));
        assert!(label_extents(&[], 4).is_empty());
    }
}
