//! The picture of `mesa points --viz`: both images side by side (scaled to one height, dimmed),
//! a line per point match from its point in image 0 to its point in image 1, coloured by the
//! match's score rank (red: lowest, green: highest; the best drawn last, on top). At most
//! [`MAX_LINES`] matches are drawn, evenly spread over the list, so the picture stays readable.

use mesa_core::{Correspondence, RgbImage};

use super::{dimmed, draw_line, fill_rect, filled, paste, scaled, BACKGROUND};

/// Most lines drawn.
pub const MAX_LINES: usize = 500;
/// Height of both images in the picture (at most; smaller images are not enlarged past the
/// taller one's height).
const MAX_HEIGHT: u32 = 720;
/// Space between the two images.
const GAP: i64 = 8;
/// Side of the square at each end of a line.
const DOT: i64 = 3;

/// The indices of at most `max` of `n` items, evenly spread, in order.
fn spread(n: usize, max: usize) -> Vec<usize> {
    if n <= max {
        return (0..n).collect();
    }
    (0..max).map(|k| k * n / max).collect()
}

/// The colour of score rank `t` in [0, 1]: red (0) through yellow to green (1).
fn rank_colour(t: f64) -> [u8; 3] {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    mesa_image::hsv_to_rgb(2.0 * t, 0.9, 1.0).map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8)
}

/// The picture of `matches` (image frames: pixel `i` covers `[i, i + 1)`) between `image0` and
/// `image1` (see the module docs).
pub fn point_matches(image0: &RgbImage, image1: &RgbImage, matches: &[Correspondence]) -> RgbImage {
    let height = image0.height().max(image1.height()).clamp(1, MAX_HEIGHT);
    let scale0 = f64::from(height) / f64::from(image0.height().max(1));
    let scale1 = f64::from(height) / f64::from(image1.height().max(1));
    let (left, right) = (
        scaled(&dimmed(image0), scale0),
        scaled(&dimmed(image1), scale1),
    );
    let dx = i64::from(left.width()) + GAP;
    let width = dx + i64::from(right.width());
    let tallest = left.height().max(right.height());
    let mut canvas = filled(width as u32, tallest, BACKGROUND);
    paste(&mut canvas, &left, (0, 0));
    paste(&mut canvas, &right, (dx, 0));

    let mut drawn: Vec<&Correspondence> = spread(matches.len(), MAX_LINES)
        .into_iter()
        .map(|k| &matches[k])
        .collect();
    drawn.sort_by(|a, b| a.score.total_cmp(&b.score));
    let last = drawn.len().saturating_sub(1).max(1) as f64;
    for (rank, m) in drawn.iter().enumerate() {
        let c = rank_colour(rank as f64 / last);
        let a = (f64::from(m.x0) * scale0, f64::from(m.y0) * scale0);
        let b = (
            dx as f64 + f64::from(m.x1) * scale1,
            f64::from(m.y1) * scale1,
        );
        draw_line(&mut canvas, a, b, c);
        for (x, y) in [a, b] {
            let inside = (0.0..width as f64).contains(&x) && (0.0..f64::from(tallest)).contains(&y);
            if inside {
                let corner = (x.floor() as i64 - DOT / 2, y.floor() as i64 - DOT / 2);
                fill_rect(&mut canvas, corner, (DOT, DOT), c);
            }
        }
    }
    canvas
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Correspondences from `[x0, y0, x1, y1, score]` rows.
    fn rows(rows: &[[f32; 5]]) -> Vec<Correspondence> {
        rows.iter()
            .map(|&[x0, y0, x1, y1, score]| Correspondence {
                x0,
                y0,
                x1,
                y1,
                score,
            })
            .collect()
    }

    #[test]
    fn subsampling_is_even_and_bounded() {
        assert_eq!(spread(3, 5), vec![0, 1, 2]);
        assert_eq!(spread(10, 5), vec![0, 2, 4, 6, 8]);
        let s = spread(100_000, MAX_LINES);
        assert_eq!(s.len(), MAX_LINES);
        assert!(s.windows(2).all(|w| w[0] < w[1]));
        assert!(*s.last().unwrap() < 100_000);
    }

    #[test]
    fn lines_join_the_two_points_in_score_colours() {
        let (a, b) = (filled(100, 50, [200, 200, 200]), filled(80, 100, [0, 0, 0]));
        let matches = rows(&[[10.5, 10.5, 20.5, 80.5, 0.9], [90.5, 40.5, 70.5, 10.5, 0.1]]);
        let pic = point_matches(&a, &b, &matches);
        // Both scaled to the taller height (100): image 0 doubled, then the gap, then image 1.
        assert_eq!((pic.width(), pic.height()), (200 + 8 + 80, 100));
        let (best, worst) = (rank_colour(1.0), rank_colour(0.0));
        assert_eq!(best, [25, 255, 25]);
        assert_eq!(pic.get(21, 21), Some(best), "image-0 end of the best match");
        assert_eq!(pic.get(208 + 20, 80), Some(best), "image-1 end");
        assert_eq!(
            pic.get(181, 81),
            Some(worst),
            "image-0 end of the worst match"
        );
        // Dimmed photos: 200 → 140, 0 → 40.
        assert_eq!(pic.get(150, 5), Some([140, 140, 140]));
        assert_eq!(pic.get(280, 99), Some([40, 40, 40]));
        assert_eq!(pic, point_matches(&a, &b, &matches), "deterministic");
    }

    #[test]
    fn no_matches_and_wild_coordinates_do_not_panic() {
        let (a, b) = (filled(30, 20, [9, 9, 9]), filled(30, 20, [9, 9, 9]));
        let pic = point_matches(&a, &b, &[]);
        assert_eq!((pic.width(), pic.height()), (68, 20));
        let wild = rows(&[
            [f32::NAN, 0.0, 1.0, 1.0, 0.5],
            [-1e30, 1e30, 5.0, 5.0, f32::NAN],
            [1.0, 1.0, 1e9, -1e9, f32::INFINITY],
        ]);
        let pic = point_matches(&a, &b, &wild);
        assert_eq!((pic.width(), pic.height()), (68, 20));
    }
}
