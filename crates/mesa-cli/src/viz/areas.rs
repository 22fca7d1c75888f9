//! The picture of `mesa match --viz`: an overview strip of both images with every match's two
//! boxes drawn thinly and tagged with its number, and under it a grid of panels, one per match:
//! the two matched crops side by side (each fitted into the same slot, aspect kept), framed in
//! the match's colour under a header with its number and similarity. However many matches
//! overlap in the overview, each panel stays readable.

use mesa_core::{BoxF, RgbImage, Size};

use super::{
    crop, dimmed, draw_text, fill_rect, filled, fit_within, paste, text_height, text_width,
    BACKGROUND,
};

/// Space around the picture and between its parts.
const MARGIN: i64 = 12;
/// Space between panels, and between the two overview images.
const GAP: i64 = 12;
/// Each crop is fitted into a slot of this size.
const SLOT: Size = Size::new(224, 168);
/// Background of a slot (shows around a crop that does not fill it).
const SLOT_BACKGROUND: [u8; 3] = [16, 16, 16];
/// Width of a panel's frame.
const FRAME: i64 = 3;
/// Space inside a panel around and between the slots.
const PAD: i64 = 6;
/// Scale of the header's digits.
const HEADER_TEXT_SCALE: i64 = 3;
/// Height of a panel's header (number and similarity).
const HEADER: i64 = 5 * HEADER_TEXT_SCALE + 8;
/// Colour of text on a match's colour.
const INK: [u8; 3] = [16, 16, 16];
/// Panel size.
const PANEL_W: i64 = 2 * FRAME + 3 * PAD + 2 * SLOT.width as i64;
const PANEL_H: i64 = 2 * FRAME + HEADER + 2 * PAD + SLOT.height as i64;
/// Most panels in a row.
const MAX_COLUMNS: usize = 4;
/// The overview's images are at most this tall.
const OVERVIEW_MAX_HEIGHT: f64 = 400.0;
/// The picture is at least two panels wide.
const MIN_WIDTH: i64 = 2 * MARGIN + 2 * PANEL_W + GAP;
/// Thickness of the overview's boxes.
const OVERVIEW_LINE: i64 = 2;
/// Scale of the overview's number tags.
const TAG_TEXT_SCALE: i64 = 3;

/// A distinct colour for match number `i` (0-based), the same in the overview and its panel.
pub fn colour(i: usize) -> [u8; 3] {
    mesa_image::distinct_colour(i)
}

/// Where everything goes.
#[derive(Debug, Clone, PartialEq)]
struct Layout {
    /// The picture's size.
    canvas: Size,
    /// Overview pixels per image pixel (both images).
    overview_scale: f64,
    /// Top-left corners of the two overview images (canvas pixels).
    overview_origins: [(i64, i64); 2],
    /// Sizes of the two overview images.
    overview_sizes: [Size; 2],
    /// Panels per row.
    columns: usize,
    /// Top of the first row of panels.
    grid_top: i64,
}

impl Layout {
    /// The layout for images of `size0` and `size1` and `matches` panels.
    fn new(size0: Size, size1: Size, matches: usize) -> Self {
        let columns = match matches {
            0 => 0,
            n => ((n as f64).sqrt().ceil() as usize).clamp(1, MAX_COLUMNS),
        };
        let rows = matches.div_ceil(columns.max(1)) as i64;
        let grid_width = 2 * MARGIN + columns as i64 * (PANEL_W + GAP) - GAP;
        let width = grid_width.max(MIN_WIDTH);
        let (w0, w1) = (f64::from(size0.width), f64::from(size1.width));
        let tallest = f64::from(size0.height.max(size1.height)).max(1.0);
        let overview_scale = ((width - 2 * MARGIN - GAP) as f64 / (w0 + w1).max(1.0))
            .min(OVERVIEW_MAX_HEIGHT / tallest)
            .min(1.0);
        let small = |s: Size| {
            let side = |v: u32| ((f64::from(v) * overview_scale).round() as u32).max(1);
            Size::new(side(s.width), side(s.height))
        };
        let overview_sizes = [small(size0), small(size1)];
        let [o0, o1] = overview_sizes;
        let strip_width = i64::from(o0.width) + GAP + i64::from(o1.width);
        let left = (width - strip_width) / 2;
        let overview_height = i64::from(o0.height.max(o1.height));
        let grid_top = MARGIN + overview_height + 2 * GAP;
        let height = if rows == 0 {
            2 * MARGIN + overview_height
        } else {
            grid_top + rows * (PANEL_H + GAP) - GAP + MARGIN
        };
        Self {
            canvas: Size::new(width as u32, height as u32),
            overview_scale,
            overview_origins: [(left, MARGIN), (left + i64::from(o0.width) + GAP, MARGIN)],
            overview_sizes,
            columns,
            grid_top,
        }
    }

    /// Top-left corner of panel `i`.
    fn panel_origin(&self, i: usize) -> (i64, i64) {
        let (col, row) = (i % self.columns.max(1), i / self.columns.max(1));
        (
            MARGIN + col as i64 * (PANEL_W + GAP),
            self.grid_top + row as i64 * (PANEL_H + GAP),
        )
    }

    /// `box_in_image` of image `side` (0 or 1, of size `image`) in canvas pixels, clamped to the
    /// image: its corner pixels (inclusive); `None` when nothing of it lies inside the image or a
    /// corner is not finite.
    fn overview_box(
        &self,
        side: usize,
        image: Size,
        box_in_image: &BoxF,
    ) -> Option<((i64, i64), (i64, i64))> {
        let b = box_in_image;
        if ![b.x0, b.y0, b.x1, b.y1].iter().all(|v| v.is_finite()) {
            return None;
        }
        let (w, h) = (f64::from(image.width), f64::from(image.height));
        let (x0, x1) = (f64::from(b.x0).clamp(0.0, w), f64::from(b.x1).clamp(0.0, w));
        let (y0, y1) = (f64::from(b.y0).clamp(0.0, h), f64::from(b.y1).clamp(0.0, h));
        if x1 <= x0 || y1 <= y0 {
            return None;
        }
        let (ox, oy) = self.overview_origins[side];
        let s = self.overview_scale;
        let at = |v: f64, o: i64| o + (v * s).round() as i64;
        let (p0, p1) = ((at(x0, ox), at(y0, oy)), (at(x1, ox) - 1, at(y1, oy) - 1));
        // A box thinner than a pixel of the overview is still drawn, one pixel wide.
        Some((p0, (p1.0.max(p0.0), p1.1.max(p0.1))))
    }
}

/// The picture of `matches` between `image0` and `image1` (see the module docs).
pub fn area_matches(
    image0: &RgbImage,
    image1: &RgbImage,
    matches: &[mesa::ImageAreaMatch],
) -> RgbImage {
    let layout = Layout::new(image0.size(), image1.size(), matches.len());
    let mut canvas = filled(layout.canvas.width, layout.canvas.height, BACKGROUND);
    draw_overview(&mut canvas, &layout, [image0, image1], matches);
    for (i, m) in matches.iter().enumerate() {
        draw_panel(&mut canvas, &layout, i, [image0, image1], m);
    }
    canvas
}

/// Both images, dimmed, with every match's boxes; the number tags go on top of all boxes.
fn draw_overview(
    canvas: &mut RgbImage,
    layout: &Layout,
    images: [&RgbImage; 2],
    matches: &[mesa::ImageAreaMatch],
) {
    for (side, image) in images.into_iter().enumerate() {
        let small = mesa_image::resize_bilinear(&dimmed(image), layout.overview_sizes[side]);
        paste(canvas, &small, layout.overview_origins[side]);
    }
    let boxes = |m: &mesa::ImageAreaMatch| [(0, m.box0), (1, m.box1)];
    let sizes = [images[0].size(), images[1].size()];
    for (i, m) in matches.iter().enumerate() {
        for (side, b) in boxes(m) {
            if let Some((p0, p1)) = layout.overview_box(side, sizes[side], &b) {
                mesa_image::draw_rect_outline(canvas, p0, p1, colour(i), OVERVIEW_LINE);
            }
        }
    }
    for (i, m) in matches.iter().enumerate() {
        for (side, b) in boxes(m) {
            if let Some((p0, _)) = layout.overview_box(side, sizes[side], &b) {
                draw_tag(canvas, layout, side, p0, i);
            }
        }
    }
}

/// Match `i`'s number on its colour at the box corner `corner`, moved inside overview image
/// `side` when the corner lies outside it.
fn draw_tag(canvas: &mut RgbImage, layout: &Layout, side: usize, corner: (i64, i64), i: usize) {
    let label = (i + 1).to_string();
    let (w, h) = (
        text_width(&label, TAG_TEXT_SCALE) + 4,
        text_height(TAG_TEXT_SCALE) + 4,
    );
    let (ox, oy) = layout.overview_origins[side];
    let size = layout.overview_sizes[side];
    let x = corner.0.min(ox + i64::from(size.width) - w).max(ox);
    let y = corner.1.min(oy + i64::from(size.height) - h).max(oy);
    fill_rect(canvas, (x, y), (w, h), colour(i));
    draw_text(canvas, &label, (x + 2, y + 2), TAG_TEXT_SCALE, INK);
}

/// Panel `i`: frame and header in the match's colour, the two crops in their slots.
fn draw_panel(
    canvas: &mut RgbImage,
    layout: &Layout,
    i: usize,
    images: [&RgbImage; 2],
    m: &mesa::ImageAreaMatch,
) {
    let c = colour(i);
    let (x, y) = layout.panel_origin(i);
    mesa_image::draw_rect_outline(canvas, (x, y), (x + PANEL_W - 1, y + PANEL_H - 1), c, FRAME);
    fill_rect(
        canvas,
        (x + FRAME, y + FRAME),
        (PANEL_W - 2 * FRAME, HEADER),
        c,
    );
    let text_y = y + FRAME + (HEADER - text_height(HEADER_TEXT_SCALE)) / 2;
    draw_text(
        canvas,
        &(i + 1).to_string(),
        (x + FRAME + PAD, text_y),
        HEADER_TEXT_SCALE,
        INK,
    );
    if m.similarity.is_finite() {
        let sim = format!("{:.2}", m.similarity);
        let sim_x = x + PANEL_W - FRAME - PAD - text_width(&sim, HEADER_TEXT_SCALE);
        draw_text(canvas, &sim, (sim_x, text_y), HEADER_TEXT_SCALE, INK);
    }
    let slot_y = y + FRAME + HEADER + PAD;
    for (side, b) in [m.box0, m.box1].iter().enumerate() {
        let slot_x = x + FRAME + PAD + side as i64 * (SLOT.width as i64 + PAD);
        let slot = (SLOT.width as i64, SLOT.height as i64);
        fill_rect(canvas, (slot_x, slot_y), slot, SLOT_BACKGROUND);
        if let Some(piece) = crop(images[side], b) {
            let fitted = fit_within(piece.size(), SLOT);
            let piece = mesa_image::resize_bilinear(&piece, fitted);
            let dx = (SLOT.width - fitted.width) as i64 / 2;
            let dy = (SLOT.height - fitted.height) as i64 / 2;
            paste(canvas, &piece, (slot_x + dx, slot_y + dy));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn area_match(box0: BoxF, box1: BoxF, similarity: f32) -> mesa::ImageAreaMatch {
        mesa::ImageAreaMatch {
            box0,
            box1,
            energy: 0.0,
            similarity,
            directions: mesa::Directions::Both,
        }
    }

    /// Centre of slot `side` of panel `i`.
    fn slot_centre(layout: &Layout, i: usize, side: i64) -> (u32, u32) {
        let (x, y) = layout.panel_origin(i);
        let sx = x + FRAME + PAD + side * (SLOT.width as i64 + PAD) + SLOT.width as i64 / 2;
        let sy = y + FRAME + HEADER + PAD + SLOT.height as i64 / 2;
        (sx as u32, sy as u32)
    }

    #[test]
    fn one_framed_panel_per_match_with_both_crops() {
        let (red, blue) = ([200, 30, 30], [30, 30, 200]);
        let (img0, img1) = (filled(640, 480, red), filled(640, 480, blue));
        // Ten heavily overlapping matches.
        let matches: Vec<_> = (0..10)
            .map(|k| {
                let o = k as f32 * 8.0;
                area_match(
                    BoxF::new(100.0 + o, 80.0, 400.0 + o, 300.0),
                    BoxF::new(120.0, 60.0 + o, 380.0, 320.0 + o),
                    0.5 + k as f32 * 0.04,
                )
            })
            .collect();
        let pic = area_matches(&img0, &img1, &matches);
        let layout = Layout::new(img0.size(), img1.size(), matches.len());
        assert_eq!(layout.columns, 4, "ten panels in rows of four");
        let width = 2 * MARGIN + 4 * PANEL_W + 3 * GAP;
        let height = layout.grid_top + 3 * (PANEL_H + GAP) - GAP + MARGIN;
        assert_eq!(pic.size(), Size::new(width as u32, height as u32));
        // Overview: 640×480 images scaled to the overview's height.
        let s = OVERVIEW_MAX_HEIGHT / 480.0;
        let small = Size::new((640.0 * s).round() as u32, OVERVIEW_MAX_HEIGHT as u32);
        assert_eq!(layout.overview_sizes, [small; 2]);
        for i in 0..matches.len() {
            let (x, y) = layout.panel_origin(i);
            let (x, y) = (x as u32, y as u32);
            let c = colour(i);
            assert_eq!(pic.get(x, y), Some(c), "panel {i}: frame corner");
            let (xr, yb) = (x + PANEL_W as u32 - 1, y + PANEL_H as u32 - 1);
            assert_eq!(pic.get(xr, yb), Some(c), "panel {i}: far frame corner");
            let (hx, hy) = (x + PANEL_W as u32 / 2, y + FRAME as u32 + 1);
            assert_eq!(pic.get(hx, hy), Some(c), "panel {i}: header");
            let (cx, cy) = slot_centre(&layout, i, 0);
            assert_eq!(pic.get(cx, cy), Some(red), "panel {i}: crop of image 0");
            let (cx, cy) = slot_centre(&layout, i, 1);
            assert_eq!(pic.get(cx, cy), Some(blue), "panel {i}: crop of image 1");
        }
        // Panels do not overlap: the gap right of panel 0 is background.
        let (x, y) = layout.panel_origin(0);
        let gap = ((x + PANEL_W + GAP / 2) as u32, (y + PANEL_H / 2) as u32);
        assert_eq!(pic.get(gap.0, gap.1), Some(BACKGROUND));
        // Overview: the left edge of the first match's box in image 0 (x 100), in its colour.
        let (ox, oy) = layout.overview_origins[0];
        let edge = (
            (ox + (100.0 * s).round() as i64) as u32 + 1,
            (oy + 150) as u32,
        );
        assert_eq!(pic.get(edge.0, edge.1), Some(colour(0)));
        assert_eq!(pic, area_matches(&img0, &img1, &matches), "deterministic");
    }

    #[test]
    fn no_matches_is_the_overview_alone() {
        let (img0, img1) = (filled(64, 48, [1, 2, 3]), filled(32, 64, [4, 5, 6]));
        let pic = area_matches(&img0, &img1, &[]);
        assert_eq!(
            pic.size(),
            Size::new(MIN_WIDTH as u32, (2 * MARGIN + 64) as u32)
        );
        let layout = Layout::new(img0.size(), img1.size(), 0);
        assert_eq!(
            layout.overview_sizes,
            [img0.size(), img1.size()],
            "not enlarged"
        );
    }

    #[test]
    fn boxes_outside_the_image_or_empty_are_clamped_or_left_blank() {
        let (img0, img1) = (
            filled(100, 80, [200, 200, 0]),
            filled(100, 80, [0, 200, 200]),
        );
        let matches = [
            // Partly outside both images: clamped, the crop is what lies inside.
            area_match(
                BoxF::new(-50.0, -50.0, 50.0, 40.0),
                BoxF::new(60.0, 40.0, 500.0, 500.0),
                0.9,
            ),
            // Wholly outside, zero-size, inverted, not finite: blank slots.
            area_match(
                BoxF::new(300.0, 300.0, 400.0, 400.0),
                BoxF::new(10.0, 10.0, 10.0, 50.0),
                f32::NAN,
            ),
            area_match(
                BoxF::new(50.0, 50.0, 10.0, 10.0),
                BoxF::new(f32::NAN, 0.0, f32::INFINITY, 5.0),
                0.1,
            ),
            area_match(
                BoxF::new(-1e30, -1e30, 1e30, 1e30),
                BoxF::new(0.0, 0.0, 0.2, 0.2),
                0.1,
            ),
        ];
        let pic = area_matches(&img0, &img1, &matches);
        let layout = Layout::new(img0.size(), img1.size(), matches.len());
        let at = |i: usize, side: i64| {
            let (x, y) = slot_centre(&layout, i, side);
            pic.get(x, y)
        };
        assert_eq!(at(0, 0), Some([200, 200, 0]));
        assert_eq!(at(0, 1), Some([0, 200, 200]));
        for (i, side) in [(1, 0), (1, 1), (2, 0), (2, 1)] {
            assert_eq!(
                at(i, side),
                Some(SLOT_BACKGROUND),
                "match {i}, image {side}"
            );
        }
        // A box over everything is the whole image; a sub-pixel box is one pixel, enlarged.
        assert_eq!(at(3, 0), Some([200, 200, 0]));
        assert_eq!(at(3, 1), Some([0, 200, 200]));
    }
}
