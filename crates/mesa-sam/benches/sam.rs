//! MobileSAM, 2 CPU threads (model load outside the timed parts): encoder and decoder per 64
//! points on a 640×480 image; the default automatic generation (fast mode) on a 640×480 and a
//! 1296×968 image, through [`SamSegmenter`] as the pipeline runs it (masks mapped to a 640×480
//! graph frame); the exact 32×32 grid (SAM's default, ~20–60 s per run) too when
//! `MESA_SAM_BENCH_FULL=1`. Real images instead of the synthetic scenes:
//! `MESA_SAM_BENCH_IMAGES=a.png,b.jpg`. Peak memory and recall against the exact mode:
//! `cargo run -p mesa-sam --release --example sam_profile -- IMAGE --compare`.

use criterion::{criterion_group, criterion_main, Criterion};
use mesa_core::{RgbImage, Size};
use mesa_sam::{
    resolve_weights_path, AmgOptions, AutomaticMaskGenerator, MaskOutput, MobileSam, SamSegmenter,
};
use tch::{Device, Kind, Tensor};

fn scene(w: u32, h: u32) -> RgbImage {
    let mut img = RgbImage::black(w, h);
    for (i, px) in img.as_raw_mut().chunks_exact_mut(3).enumerate() {
        let (x, y) = (i as u32 % w, i as u32 / w);
        let rect = x > w / 8 && x < w / 2 && y > h / 5 && y < h * 3 / 4;
        let (dx, dy) = (x as f32 - 0.7 * w as f32, y as f32 - 0.45 * h as f32);
        let disk = dx * dx + dy * dy < (0.2 * h as f32).powi(2);
        let v = if rect {
            [220, 40, 30]
        } else if disk {
            [30, 60, 220]
        } else {
            [(40 + 60 * x / w) as u8, (90 + 40 * y / h) as u8, 150]
        };
        px.copy_from_slice(&v);
    }
    img
}

fn bench(c: &mut Criterion) {
    if mesa_testkit::require_weights(resolve_weights_path(None), "MobileSAM weights").is_none() {
        return;
    }
    mesa_sam::set_cpu_threads(2);
    mesa_sam::retain_freed_memory();
    let sam = MobileSam::load(None, Device::Cpu).expect("weights");
    let img = scene(640, 480);
    let mut g = c.benchmark_group("mobile_sam_640x480_2threads");
    g.sample_size(10);
    g.bench_function("encoder", |b| b.iter(|| sam.encode(&img).unwrap()));
    let emb = sam.encode(&img).unwrap();
    let pts: Vec<f64> = (0..64)
        .flat_map(|k| [(k * 16 % 1024) as f64, (k * 12 % 768) as f64])
        .collect();
    let coords = Tensor::from_slice(&pts).view([64, 1, 2]);
    let labels = Tensor::ones([64, 1], (Kind::Int64, Device::Cpu));
    g.bench_function("decoder_64_points", |b| {
        b.iter(|| {
            sam.decode(&emb, Some((&coords, &labels)), None, MaskOutput::Multi)
                .unwrap()
        })
    });
    if std::env::var_os("MESA_SAM_BENCH_FULL").is_some() {
        let gen = AutomaticMaskGenerator::new(&sam, AmgOptions::exact());
        g.bench_function("amg_exact_32x32", |b| {
            b.iter(|| gen.generate(&img).unwrap())
        });
    }
    g.finish();
    let images: Vec<(String, RgbImage)> = match std::env::var("MESA_SAM_BENCH_IMAGES") {
        Ok(list) => list
            .split(',')
            .map(|p| {
                let img = mesa_image::load_rgb(std::path::Path::new(p)).expect("bench image");
                (format!("{}x{}", img.width(), img.height()), img)
            })
            .collect(),
        Err(_) => vec![
            ("640x480".into(), img),
            ("1296x968".into(), scene(1296, 968)),
        ],
    };
    let seg = SamSegmenter::new(sam, AmgOptions::default(), Size::new(640, 480));
    let mut g = c.benchmark_group("sam_segmenter_fast_2threads");
    g.sample_size(10);
    for (name, img) in &images {
        let (masks, stats) = AutomaticMaskGenerator::new(seg.model(), seg.options().clone())
            .generate_with_stats(img)
            .unwrap();
        eprintln!(
            "{name}: {} prompts, {} masks; encoder {:?}, decoder {:?}, postprocess {:?}, nms {:?}",
            stats.prompts,
            masks.len(),
            stats.encode,
            stats.decode,
            stats.postprocess,
            stats.nms
        );
        g.bench_function(format!("segment_{name}"), |b| {
            b.iter(|| seg.segment(img).unwrap())
        });
    }
    g.finish();
}
criterion_group!(benches, bench);
criterion_main!(benches);
