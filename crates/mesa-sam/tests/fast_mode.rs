//! The fast prompt strategy against the exact grid, and the segmenter's frames.

mod common;

use mesa_core::{RgbImage, Segment, Size};
use mesa_sam::{AmgOptions, AutomaticMaskGenerator, SamMask, SamMode, SamSegmenter};

/// A 320×240 scene of eight flat-coloured objects (rectangles and disks of different sizes)
/// on a gentle gradient.
fn objects(w: u32, h: u32) -> RgbImage {
    let mut img = RgbImage::black(w, h);
    let (fw, fh) = (w as f32, h as f32);
    // (kind, cx, cy, rx, ry, colour) in fractions of the frame; kind 0 rectangle, 1 disk.
    let shapes: [(u8, f32, f32, f32, f32, [u8; 3]); 8] = [
        (0, 0.18, 0.22, 0.12, 0.12, [220, 40, 30]),
        (1, 0.50, 0.25, 0.10, 0.13, [30, 60, 220]),
        (0, 0.82, 0.20, 0.10, 0.08, [240, 220, 40]),
        (1, 0.20, 0.70, 0.12, 0.16, [40, 180, 60]),
        (0, 0.50, 0.72, 0.08, 0.18, [200, 60, 200]),
        (1, 0.80, 0.68, 0.09, 0.12, [20, 20, 20]),
        (0, 0.35, 0.47, 0.05, 0.05, [250, 250, 250]),
        (1, 0.66, 0.45, 0.05, 0.07, [250, 140, 0]),
    ];
    for (i, px) in img.as_raw_mut().chunks_exact_mut(3).enumerate() {
        let (x, y) = ((i as u32 % w) as f32 / fw, (i as u32 / w) as f32 / fh);
        let mut v = [(90.0 + 40.0 * x) as u8, (110.0 + 30.0 * y) as u8, 140];
        for &(kind, cx, cy, rx, ry, c) in &shapes {
            let (dx, dy) = ((x - cx) / rx, (y - cy) / ry);
            let inside = if kind == 0 {
                dx.abs() < 1.0 && dy.abs() < 1.0
            } else {
                dx * dx + dy * dy < 1.0
            };
            if inside {
                v = c;
            }
        }
        px.copy_from_slice(&v);
    }
    img
}

fn iou(a: &SamMask, b: &SamMask) -> f64 {
    let inter = a.mask.intersection_count(&b.mask) as f64;
    let union = (a.mask.pixel_count() + b.mask.pixel_count()) as f64 - inter;
    if union == 0.0 {
        0.0
    } else {
        inter / union
    }
}

#[test]
fn fast_mode_recovers_the_exact_masks_with_fewer_prompts() {
    let Some(sam) = common::sam_or_skip() else {
        return;
    };
    let img = objects(320, 240);
    // A 16×16 lattice keeps the exact run short; the fast mode starts from 4×4 of it.
    let exact = AmgOptions {
        points_per_side: 16,
        ..AmgOptions::exact()
    };
    let fast = AmgOptions {
        mode: SamMode::Fast,
        fast_coarse_points_per_side: 4,
        fast_max_prompts: 64,
        ..exact.clone()
    };
    let (want, ws) = AutomaticMaskGenerator::new(&sam, exact)
        .generate_with_stats(&img)
        .unwrap();
    let (got, gs) = AutomaticMaskGenerator::new(&sam, fast)
        .generate_with_stats(&img)
        .unwrap();
    let total = (img.width() * img.height()) as f64;
    let counted: Vec<&SamMask> = want
        .iter()
        .filter(|m| m.area as f64 >= 0.01 * total)
        .collect();
    let matched = counted
        .iter()
        .filter(|m| got.iter().any(|g| iou(m, g) >= 0.8))
        .count();
    eprintln!(
        "exact: {} prompts, {} masks ({} of >= 1%); fast: {} prompts, {} masks; recall {matched}/{}",
        ws.prompts,
        want.len(),
        counted.len(),
        gs.prompts,
        got.len(),
        counted.len()
    );
    assert_eq!(ws.prompts, 256);
    assert!(gs.prompts <= 64, "fast mode ran {} prompts", gs.prompts);
    assert!(
        counted.len() >= 6,
        "the exact mode found only {} objects",
        counted.len()
    );
    assert!(
        matched as f64 >= 0.8 * counted.len() as f64,
        "fast mode recovered {matched} of {} exact masks",
        counted.len()
    );
    // Every fast prompt is a point of the exact grid (so each fast mask is an exact-mode
    // candidate).
    let grid: Vec<[f64; 2]> = mesa_sam::amg::build_point_grid(16)
        .iter()
        .map(|p| [p[0] * 320.0, p[1] * 240.0])
        .collect();
    for g in &got {
        assert!(
            grid.contains(&g.point_coords),
            "{:?} is off the grid",
            g.point_coords
        );
    }
}

#[test]
fn progress_is_reported_per_batch() {
    let Some(sam) = common::sam_or_skip() else {
        return;
    };
    let img = objects(96, 72);
    let opts = AmgOptions {
        points_per_side: 8,
        points_per_batch: 16,
        ..AmgOptions::exact()
    };
    let seen = std::sync::Mutex::new(Vec::new());
    let record = |p: mesa_sam::AmgProgress| seen.lock().unwrap().push(p.prompts_done);
    let (_, stats) = AutomaticMaskGenerator::new(&sam, opts)
        .with_progress(&record)
        .generate_with_stats(&img)
        .unwrap();
    assert_eq!(*seen.lock().unwrap(), vec![16, 32, 48, 64]);
    assert_eq!((stats.prompts, stats.batches), (64, 4));
}

#[test]
fn the_segmenter_feeds_sam_the_original_pixels() {
    let Some(sam) = common::sam_or_skip() else {
        return;
    };
    let img = objects(648, 484);
    let graph = Size::new(320, 240);
    let opts = AmgOptions {
        points_per_side: 8,
        fast_coarse_points_per_side: 4,
        fast_max_prompts: 24,
        ..AmgOptions::default()
    };
    let seg = SamSegmenter::new(sam, opts, graph);
    let records = seg.generate(&img).unwrap();
    assert!(!records.is_empty());
    for r in &records {
        // Made in the image's own frame, not a downscaled copy.
        assert_eq!(r.mask.frame(), img.size());
        assert_eq!(r.crop_box, [0, 0, 648, 484]);
    }
    let masks = seg.segment_image(&img).unwrap();
    assert_eq!(masks.frame, graph);
    let mapped: Vec<_> = records
        .iter()
        .map(|r| r.mask.resize_nearest(graph))
        .filter(|m| !m.is_empty())
        .collect();
    assert_eq!(masks.len(), mapped.len());
    for (e, m) in masks.entries.iter().zip(&mapped) {
        assert_eq!(&e.mask, m);
    }
}
