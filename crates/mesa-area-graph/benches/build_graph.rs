//! Benchmark: one Area Graph from 100 already-decoded masks (target ≤ 5 ms, one core).
//!
//! Masks are SAM-like: rectangles and ellipses of log-uniform sizes (20–480 px a side) over a
//! 640×480 frame, some split in two components, generated deterministically here (ChaCha8).

use criterion::{criterion_group, criterion_main, Criterion};
use mesa_area_graph::{AreaGraph, AreaGraphConfig};
use mesa_core::{Mask, Masks, PixelBox, Size};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_masks(n: usize, seed: u64) -> Masks {
    let frame = Size::new(640, 480);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut set = Masks::new(frame);
    for _ in 0..n {
        let w = (20.0 * (24.0f64).powf(rng.random::<f64>())) as u32;
        let h = ((w as f64) * (0.4 + 1.6 * rng.random::<f64>())) as u32;
        let (w, h) = (w.clamp(4, 640), h.clamp(4, 480));
        let x0 = (rng.random::<f64>() * (640 - w + 1) as f64) as u32;
        let y0 = (rng.random::<f64>() * (480 - h + 1) as f64) as u32;
        let b = PixelBox {
            x0,
            y0,
            x1: x0 + w,
            y1: y0 + h,
        };
        let kind = (rng.random::<f64>() * 3.0) as u32;
        let (cx, cy) = ((x0 + x0 + w) as f32 / 2.0, (y0 + y0 + h) as f32 / 2.0);
        let (rx, ry) = (w as f32 / 2.0, h as f32 / 2.0);
        let m = match kind {
            0 => Mask::from_fn(frame, b, |_, _| true),
            1 => Mask::from_fn(frame, b, |x, y| {
                let dx = (x as f32 + 0.5 - cx) / rx;
                let dy = (y as f32 + 0.5 - cy) / ry;
                dx * dx + dy * dy <= 1.0
            }),
            // Two blobs: left and right thirds.
            _ => Mask::from_fn(frame, b, |x, _| {
                let t = (x - x0) as f32 / w as f32;
                !(0.35..0.65).contains(&t)
            }),
        };
        set.push(m, None, None);
    }
    set
}

fn bench(c: &mut Criterion) {
    let config = AreaGraphConfig::default();
    let masks = random_masks(100, 0x5eed);
    let g = AreaGraph::build(&masks, &config).expect("graph");
    assert!(g.violations().is_empty(), "{:?}", g.violations());
    println!(
        "random 100 masks: {} nodes ({} per level 0..3: {:?}), {} edges",
        g.node_count(),
        g.node_count() - 1,
        (0..4)
            .map(|l| g.nodes_at_level(l).len())
            .collect::<Vec<_>>(),
        g.edge_count()
    );
    c.bench_function("area_graph_100_random_masks", |b| {
        b.iter(|| AreaGraph::build(std::hint::black_box(&masks), &config))
    });
    let keep = AreaGraphConfig {
        keep_masks: true,
        ..config.clone()
    };
    c.bench_function("area_graph_100_random_masks_keep_masks", |b| {
        b.iter(|| AreaGraph::build(std::hint::black_box(&masks), &keep))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
