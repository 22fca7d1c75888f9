//! Drawing on pictures, clipped to the image.

use mesa_core::RgbImage;

/// Sets pixel `(x, y)` to `colour` when it lies inside `image`; does nothing otherwise.
pub fn put_clipped(image: &mut RgbImage, x: i64, y: i64, colour: [u8; 3]) {
    if (0..i64::from(image.width())).contains(&x) && (0..i64::from(image.height())).contains(&y) {
        image.put(x as u32, y as u32, colour);
    }
}

/// Draws the outline of the rectangle with corner pixels `(x0, y0)` and `(x1, y1)` (both
/// inclusive), `thickness` pixels wide inwards, clipped to `image`.
pub fn draw_rect_outline(
    image: &mut RgbImage,
    (x0, y0): (i64, i64),
    (x1, y1): (i64, i64),
    colour: [u8; 3],
    thickness: i64,
) {
    for t in 0..thickness {
        for x in x0..=x1 {
            put_clipped(image, x, y0 + t, colour);
            put_clipped(image, x, y1 - t, colour);
        }
        for y in y0..=y1 {
            put_clipped(image, x0 + t, y, colour);
            put_clipped(image, x1 - t, y, colour);
        }
    }
}

/// Draws a 1-pixel line from `a` to `b` (`(x, y)`, pixel centres at integers: each point of
/// the line is rounded to the nearest pixel), clipped to `image`. Ends far outside the image are
/// clamped to a margin around it first (so they cost no steps); a line with a NaN or infinite
/// end is not drawn.
pub fn draw_line(image: &mut RgbImage, a: (f64, f64), b: (f64, f64), colour: [u8; 3]) {
    if ![a.0, a.1, b.0, b.1].iter().all(|v| v.is_finite()) {
        return;
    }
    let limit = f64::from(image.width().max(image.height())) * 4.0 + 16.0;
    let clamp = |p: (f64, f64)| (p.0.clamp(-limit, limit), p.1.clamp(-limit, limit));
    let (a, b) = (clamp(a), clamp(b));
    let steps = (b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil().max(1.0) as i64;
    for i in 0..=steps {
        let t = i as f64 / steps as f64;
        let x = a.0 + t * (b.0 - a.0);
        let y = a.1 + t * (b.1 - a.1);
        put_clipped(image, x.round() as i64, y.round() as i64, colour);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outline_is_drawn_and_clipped() {
        let mut img = RgbImage::black(10, 8);
        let c = [255, 0, 0];
        draw_rect_outline(&mut img, (2, 1), (6, 5), c, 1);
        assert_eq!(img.get(2, 1), Some(c));
        assert_eq!(img.get(6, 5), Some(c));
        assert_eq!(img.get(4, 3), Some([0, 0, 0]));
        // Partly outside: no panic, inside part drawn.
        draw_rect_outline(&mut img, (-3, -3), (20, 3), c, 2);
        assert_eq!(img.get(0, 3), Some(c));
        assert_eq!(
            img.get(9, 2),
            Some(c),
            "second row of a 2-pixel bottom edge"
        );
        assert_eq!(
            img.get(9, 4),
            Some([0, 0, 0]),
            "below the clipped rectangle"
        );
        let lit = img.as_raw().chunks_exact(3).filter(|p| *p == c).count();
        assert!(lit > 20, "{lit}");
    }

    #[test]
    fn lines_are_drawn_clipped_and_bad_ends_skipped() {
        let mut img = RgbImage::black(20, 10);
        let c = [9, 8, 7];
        draw_line(&mut img, (1.0, 1.0), (18.0, 8.0), c);
        assert_eq!(img.get(1, 1), Some(c));
        assert_eq!(img.get(18, 8), Some(c));
        assert_eq!(img.get(18, 1), Some([0, 0, 0]));
        // Far-away ends: clamped, the visible part drawn across the image.
        draw_line(&mut img, (-1e9, 5.0), (1e9, 5.0), [7, 7, 7]);
        assert!((0..20).all(|x| img.get(x, 5) == Some([7, 7, 7])));
        let before = img.clone();
        draw_line(&mut img, (f64::NAN, 0.0), (3.0, 3.0), [5, 5, 5]);
        assert_eq!(img, before);
    }
}
