//! The segmenter on images drawn here: flat rectangles are recovered; results are deterministic.

use mesa_core::{Mask, PixelBox, RgbImage, Size};
use mesa_segment::{Segmenter, SegmenterConfig};

/// Deterministic noise in [-amp, amp].
fn noise(x: u32, y: u32, c: u32, amp: i32) -> i32 {
    let mut h = x.wrapping_mul(73856093) ^ y.wrapping_mul(19349663) ^ c.wrapping_mul(83492791);
    h ^= h >> 13;
    h = h.wrapping_mul(0x5bd1e995);
    h ^= h >> 15;
    (h % (2 * amp as u32 + 1)) as i32 - amp
}

/// 640×480 with flat-coloured rectangles (plus mild noise) on a grey background.
fn rectangles() -> (RgbImage, Vec<(PixelBox, [u8; 3])>) {
    let rects = vec![
        (
            PixelBox {
                x0: 40,
                y0: 40,
                x1: 240,
                y1: 200,
            },
            [200u8, 40, 40],
        ),
        (
            PixelBox {
                x0: 300,
                y0: 60,
                x1: 600,
                y1: 160,
            },
            [40, 180, 60],
        ),
        (
            PixelBox {
                x0: 80,
                y0: 260,
                x1: 180,
                y1: 440,
            },
            [30, 60, 200],
        ),
        (
            PixelBox {
                x0: 260,
                y0: 240,
                x1: 560,
                y1: 420,
            },
            [220, 200, 40],
        ),
        // Nested: a small square inside the yellow one.
        (
            PixelBox {
                x0: 360,
                y0: 290,
                x1: 440,
                y1: 370,
            },
            [120, 20, 140],
        ),
    ];
    let mut img = RgbImage::black(640, 480);
    for y in 0..480 {
        for x in 0..640 {
            let mut c = [128u8, 128, 128];
            for (b, col) in &rects {
                if x >= b.x0 && x < b.x1 && y >= b.y0 && y < b.y1 {
                    c = *col;
                }
            }
            let px =
                [0, 1, 2].map(|k| (c[k] as i32 + noise(x, y, k as u32, 6)).clamp(0, 255) as u8);
            img.put(x, y, px);
        }
    }
    (img, rects)
}

#[test]
fn flat_rectangles_are_recovered() {
    let (img, rects) = rectangles();
    let frame = Size::new(640, 480);
    let masks = Segmenter::new(SegmenterConfig::default())
        .segment(&img)
        .unwrap();
    assert_eq!(masks.frame, frame);
    assert!(masks.len() >= rects.len(), "{} masks", masks.len());
    for (i, (b, _)) in rects.iter().enumerate() {
        // The visible part of the rectangle (later rectangles are drawn over earlier ones).
        let visible = Mask::from_fn(frame, *b, |x, y| {
            !rects[i + 1..]
                .iter()
                .any(|(o, _)| x >= o.x0 && x < o.x1 && y >= o.y0 && y < o.y1)
        });
        let best = masks
            .entries
            .iter()
            .map(|e| {
                let inter = e.mask.intersection_count(&visible) as f64;
                inter / ((e.mask.pixel_count() + visible.pixel_count()) as f64 - inter)
            })
            .fold(0.0f64, f64::max);
        assert!(best >= 0.95, "rectangle {i} {b:?}: best IoU {best:.3}");
    }
    // The background with holes is a segment too at some scale; nothing covers > 95%.
    for e in &masks.entries {
        assert!((e.mask.pixel_count() as f64) <= 0.95 * frame.area() as f64);
    }
}

#[test]
fn deterministic_and_resizes_other_sizes() {
    let (img, _) = rectangles();
    let s = Segmenter::new(SegmenterConfig::default());
    let a = s.segment(&img).unwrap();
    let b = s.segment(&img).unwrap();
    assert_eq!(a, b);
    // A 320×240 version is segmented in the 640×480 graph frame.
    let small = {
        let mut o = RgbImage::black(320, 240);
        for y in 0..240 {
            for x in 0..320 {
                o.put(x, y, img.get(2 * x, 2 * y).unwrap());
            }
        }
        o
    };
    let m = s.segment(&small).unwrap();
    assert_eq!(m.frame, Size::new(640, 480));
    assert!(!m.is_empty());
}
