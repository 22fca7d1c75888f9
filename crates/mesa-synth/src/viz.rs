//! Quick-look images: two views side by side, with optional correspondence lines.

use mesa_core::RgbImage;

/// Gap between the two images, pixels.
pub const GAP_PX: u32 = 8;

/// `left` and `right` side by side (top-aligned, `GAP_PX` white pixels between them, black
/// below the shorter one).
pub fn side_by_side(left: &RgbImage, right: &RgbImage) -> RgbImage {
    let w = left.width() + GAP_PX + right.width();
    let h = left.height().max(right.height());
    let mut out = RgbImage::black(w, h);
    for y in 0..h {
        for x in left.width()..left.width() + GAP_PX {
            out.put(x, y, [255, 255, 255]);
        }
    }
    for (img, dx) in [(left, 0), (right, left.width() + GAP_PX)] {
        for y in 0..img.height() {
            for x in 0..img.width() {
                if let Some(p) = img.get(x, y) {
                    out.put(x + dx, y, p);
                }
            }
        }
    }
    out
}

/// Draws a 1-px line from `(x0, y0)` to `(x1, y1)` (clipped to the image).
pub fn draw_line(img: &mut RgbImage, (x0, y0): (f64, f64), (x1, y1): (f64, f64), rgb: [u8; 3]) {
    let steps = (x1 - x0).abs().max((y1 - y0).abs()).ceil().max(1.0) as usize;
    for s in 0..=steps {
        let t = s as f64 / steps as f64;
        let (x, y) = (x0 + (x1 - x0) * t, y0 + (y1 - y0) * t);
        if x >= 0.0 && y >= 0.0 {
            img.put(x as u32, y as u32, rgb);
        }
    }
}

/// A correspondence `((x_left, y_left), (x_right, y_right))` in the image frames of each view.
pub type PointPair = ((f64, f64), (f64, f64));

/// [`side_by_side`] with a line per correspondence `((x_left, y_left), (x_right, y_right))`
/// (image frames of each view), in cycling bright colours.
pub fn side_by_side_with_lines(left: &RgbImage, right: &RgbImage, lines: &[PointPair]) -> RgbImage {
    const COLOURS: [[u8; 3]; 6] = [
        [255, 40, 40],
        [40, 255, 40],
        [60, 120, 255],
        [255, 230, 0],
        [255, 0, 255],
        [0, 255, 255],
    ];
    let mut out = side_by_side(left, right);
    let dx = (left.width() + GAP_PX) as f64;
    for (i, &(a, b)) in lines.iter().enumerate() {
        draw_line(&mut out, a, (b.0 + dx, b.1), COLOURS[i % COLOURS.len()]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn side_by_side_places_both() {
        let mut a = RgbImage::black(4, 3);
        a.put(1, 2, [9, 8, 7]);
        let mut b = RgbImage::black(5, 2);
        b.put(4, 1, [1, 2, 3]);
        let s = side_by_side(&a, &b);
        assert_eq!((s.width(), s.height()), (4 + GAP_PX + 5, 3));
        assert_eq!(s.get(1, 2), Some([9, 8, 7]));
        assert_eq!(s.get(4 + GAP_PX + 4, 1), Some([1, 2, 3]));
        assert_eq!(s.get(4, 0), Some([255, 255, 255]));
        assert_eq!(s.get(4 + GAP_PX + 1, 2), Some([0, 0, 0]));
    }
}
