//! Pictures for `--viz`: [`area_matches`] (`mesa match`: one readable panel per area match under
//! an overview of both images) and [`point_matches`] (`mesa points`: a line per point match).
//! Drawn with mesa-image's helpers ([`mesa_image::resize_bilinear`],
//! [`mesa_image::draw_rect_outline`], [`mesa_image::distinct_colour`], [`mesa_image::put_clipped`])
//! and the few primitives below (digits, filled rectangles, pasting, crops, lines). Every
//! picture is a pure function of its inputs.

mod areas;
mod points;

pub use areas::area_matches;
pub use points::point_matches;

use mesa_core::{BoxF, RgbImage, Size};

/// Background of the pictures.
const BACKGROUND: [u8; 3] = [32, 32, 32];

/// 3×5 glyphs (rows top to bottom, 3 bits each, MSB left) of `0`–`9` and `.`.
const GLYPHS: [(u8, [u8; 5]); 11] = [
    (b'0', [0b111, 0b101, 0b101, 0b101, 0b111]),
    (b'1', [0b010, 0b110, 0b010, 0b010, 0b111]),
    (b'2', [0b111, 0b001, 0b111, 0b100, 0b111]),
    (b'3', [0b111, 0b001, 0b111, 0b001, 0b111]),
    (b'4', [0b101, 0b101, 0b111, 0b001, 0b001]),
    (b'5', [0b111, 0b100, 0b111, 0b001, 0b111]),
    (b'6', [0b111, 0b100, 0b111, 0b101, 0b111]),
    (b'7', [0b111, 0b001, 0b010, 0b010, 0b010]),
    (b'8', [0b111, 0b101, 0b111, 0b101, 0b111]),
    (b'9', [0b111, 0b101, 0b111, 0b001, 0b111]),
    (b'.', [0b000, 0b000, 0b000, 0b000, 0b010]),
];

/// Width in pixels of `text` drawn by [`draw_text`] at `scale`.
fn text_width(text: &str, scale: i64) -> i64 {
    (text.len() as i64 * 4 - 1).max(0) * scale
}

/// Height in pixels of text drawn by [`draw_text`] at `scale`.
fn text_height(scale: i64) -> i64 {
    5 * scale
}

/// Draws `text` (digits and `.`; any other character leaves a blank) with its top-left corner at
/// `(x, y)`, each glyph pixel a `scale`×`scale` square, clipped to `canvas`.
fn draw_text(canvas: &mut RgbImage, text: &str, (x, y): (i64, i64), scale: i64, colour: [u8; 3]) {
    for (k, ch) in text.bytes().enumerate() {
        let Some((_, rows)) = GLYPHS.iter().find(|(c, _)| *c == ch) else {
            continue;
        };
        let left = x + k as i64 * 4 * scale;
        for (row, bits) in rows.iter().enumerate() {
            for col in 0..3 {
                if bits & (0b100 >> col) != 0 {
                    let top_left = (left + col * scale, y + row as i64 * scale);
                    fill_rect(canvas, top_left, (scale, scale), colour);
                }
            }
        }
    }
}

/// Fills the `w`×`h` rectangle whose top-left pixel is `(x, y)`, clipped to `canvas`.
fn fill_rect(canvas: &mut RgbImage, (x, y): (i64, i64), (w, h): (i64, i64), colour: [u8; 3]) {
    for yy in y..y + h {
        for xx in x..x + w {
            mesa_image::put_clipped(canvas, xx, yy, colour);
        }
    }
}

/// A `width`×`height` image of one colour.
fn filled(width: u32, height: u32, colour: [u8; 3]) -> RgbImage {
    let mut image = RgbImage::black(width, height);
    for p in image.as_raw_mut().chunks_exact_mut(3) {
        p.copy_from_slice(&colour);
    }
    image
}

/// Copies `image` onto `canvas` with its top-left pixel at `(x, y)`, clipped to `canvas`.
fn paste(canvas: &mut RgbImage, image: &RgbImage, (x, y): (i64, i64)) {
    for sy in 0..image.height() {
        for sx in 0..image.width() {
            if let Some(p) = image.get(sx, sy) {
                mesa_image::put_clipped(canvas, x + i64::from(sx), y + i64::from(sy), p);
            }
        }
    }
}

/// `image` with every pixel darkened towards grey, so that drawings over it stand out.
fn dimmed(image: &RgbImage) -> RgbImage {
    let mut out = image.clone();
    for v in out.as_raw_mut() {
        *v = *v / 2 + 40;
    }
    out
}

/// The pixels of `image` inside `box_in_image` (image frame), the box clamped to the image
/// (outward to whole pixels); `None` when nothing of it lies inside or a corner is not finite.
fn crop(image: &RgbImage, box_in_image: &BoxF) -> Option<RgbImage> {
    let b = box_in_image;
    if ![b.x0, b.y0, b.x1, b.y1].iter().all(|v| v.is_finite()) {
        return None;
    }
    let (w, h) = (image.width() as f32, image.height() as f32);
    let x0 = b.x0.floor().clamp(0.0, w) as u32;
    let y0 = b.y0.floor().clamp(0.0, h) as u32;
    let x1 = b.x1.ceil().clamp(0.0, w) as u32;
    let y1 = b.y1.ceil().clamp(0.0, h) as u32;
    if x1 <= x0 || y1 <= y0 {
        return None;
    }
    let mut out = RgbImage::black(x1 - x0, y1 - y0);
    for y in y0..y1 {
        for x in x0..x1 {
            if let Some(p) = image.get(x, y) {
                out.put(x - x0, y - y0, p);
            }
        }
    }
    Some(out)
}

/// The largest size with the aspect ratio of `size` that fits in `bounds` (each side ≥ 1).
fn fit_within(size: Size, bounds: Size) -> Size {
    let scale = (bounds.width as f64 / size.width.max(1) as f64)
        .min(bounds.height as f64 / size.height.max(1) as f64);
    let side = |v: u32, max: u32| ((v as f64 * scale).round() as u32).clamp(1, max.max(1));
    Size::new(
        side(size.width, bounds.width),
        side(size.height, bounds.height),
    )
}

/// `image` scaled by `factor` (each side ≥ 1 pixel).
fn scaled(image: &RgbImage, factor: f64) -> RgbImage {
    let side = |v: u32| ((v as f64 * factor).round() as u32).max(1);
    mesa_image::resize_bilinear(image, Size::new(side(image.width()), side(image.height())))
}

pub(crate) use mesa_image::draw_line;

#[cfg(test)]
mod tests {
    use super::*;

    fn lit(image: &RgbImage, colour: [u8; 3]) -> usize {
        image
            .as_raw()
            .chunks_exact(3)
            .filter(|p| *p == colour)
            .count()
    }

    #[test]
    fn text_is_drawn_glyph_by_glyph_and_clipped() {
        let mut img = RgbImage::black(40, 12);
        let c = [255, 255, 255];
        draw_text(&mut img, "1.0", (1, 1), 2, c);
        assert_eq!(text_width("1.0", 2), 22);
        // `1`: 8 pixels, `.`: 1, `0`: 12 — each a 2×2 square.
        assert_eq!(lit(&img, c), (8 + 1 + 12) * 4);
        assert_eq!(img.get(3, 1), Some(c), "top of the 1");
        assert_eq!(img.get(1, 1), Some([0, 0, 0]));
        draw_text(&mut img, "88?", (30, 8), 2, c);
        assert_eq!(text_width("", 3), 0);
    }

    #[test]
    fn crops_are_clamped_to_the_image() {
        let mut img = RgbImage::black(10, 8);
        img.put(9, 7, [1, 2, 3]);
        let c = crop(&img, &BoxF::new(6.5, 5.0, 40.0, 40.0)).unwrap();
        assert_eq!(c.size(), Size::new(4, 3));
        assert_eq!(c.get(3, 2), Some([1, 2, 3]));
        assert!(
            crop(&img, &BoxF::new(20.0, 0.0, 30.0, 5.0)).is_none(),
            "outside"
        );
        assert!(
            crop(&img, &BoxF::new(3.0, 3.0, 3.0, 6.0)).is_none(),
            "zero width"
        );
        assert!(
            crop(&img, &BoxF::new(5.0, 5.0, 2.0, 2.0)).is_none(),
            "inverted"
        );
        assert!(crop(&img, &BoxF::new(f32::NAN, 0.0, 4.0, 4.0)).is_none());
        let whole = crop(&img, &BoxF::new(-5.0, -5.0, 50.0, 50.0)).unwrap();
        assert_eq!(whole, img);
    }

    #[test]
    fn fitting_keeps_the_aspect_ratio() {
        assert_eq!(
            fit_within(Size::new(400, 100), Size::new(200, 150)),
            Size::new(200, 50)
        );
        assert_eq!(
            fit_within(Size::new(10, 40), Size::new(200, 160)),
            Size::new(40, 160)
        );
        assert_eq!(
            fit_within(Size::new(10_000, 1), Size::new(200, 160)),
            Size::new(200, 1)
        );
    }

    #[test]
    fn lines_join_their_ends_and_skip_what_is_outside() {
        let mut img = RgbImage::black(20, 10);
        let c = [9, 9, 9];
        draw_line(&mut img, (1.0, 1.0), (18.0, 8.0), c);
        assert_eq!(img.get(1, 1), Some(c));
        assert_eq!(img.get(18, 8), Some(c));
        assert_eq!(lit(&img, c), 18, "one pixel per column");
        draw_line(&mut img, (-1e9, 5.0), (1e9, 5.0), [7, 7, 7]);
        assert_eq!(lit(&img, [7, 7, 7]), 20);
        draw_line(&mut img, (f64::NAN, 0.0), (3.0, 3.0), [5, 5, 5]);
        assert_eq!(lit(&img, [5, 5, 5]), 0);
    }
}
