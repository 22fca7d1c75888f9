//! Timings, prompt counts and peak memory of MobileSAM's automatic generator (CPU):
//! `cargo run -p mesa-sam --release --example sam_profile -- [IMAGE...] [--threads N]
//! [--mode exact|fast] [--points-per-side N] [--points-per-batch N] [--repeat N]
//! [--fast COARSE:BUDGET,...] [--compare]`.
//!
//! The allocator keeps freed memory as `SamSegmenter::load` makes it
//! (`mesa_sam::retain_freed_memory`; `MESA_SAM_GLIBC_DEFAULTS=1`: glibc's defaults).
//! Without IMAGE a synthetic 640×480 image is used. For each image prints the encoder time,
//! the decoder time per batch (first image only), the generation in `--mode` (default fast)
//! with its time per stage, and the peak resident memory (`VmHWM`). With `--compare` the exact
//! mode runs too and, for the fast mode with each `COARSE:BUDGET` of `--fast` (default the
//! options' own), the share of the exact mode's masks covering ≥ 1 % of the image that a fast
//! mask matches at IoU ≥ 0.8 is printed (the fast mode's recall).

use std::time::Instant;

use mesa_core::RgbImage;
use mesa_sam::{
    AmgOptions, AmgStats, AutomaticMaskGenerator, MaskOutput, MobileSam, SamMask, SamMode,
};
use tch::Device;

fn synthetic(w: u32, h: u32) -> RgbImage {
    let mut img = RgbImage::black(w, h);
    let raw = img.as_raw_mut();
    for y in 0..h {
        for x in 0..w {
            let o = ((y * w + x) * 3) as usize;
            let inside_rect = x > w / 8 && x < w / 2 && y > h / 5 && y < h * 3 / 4;
            let dx = x as f32 - 0.7 * w as f32;
            let dy = y as f32 - 0.45 * h as f32;
            let disk = dx * dx + dy * dy < (0.2 * h as f32).powi(2);
            let px = if inside_rect {
                [220, 40, 30]
            } else if disk {
                [30, 60, 220]
            } else {
                [(40 + 60 * x / w) as u8, (90 + 40 * y / h) as u8, 150]
            };
            raw[o..o + 3].copy_from_slice(&px);
        }
    }
    img
}

fn vm_hwm_mb() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// Share of `want`'s masks covering ≥ `min_area` of the frame that some mask of `got` matches
/// at IoU ≥ `min_iou`: (matched, counted).
fn recall(want: &[SamMask], got: &[SamMask], min_area: f64, min_iou: f64) -> (usize, usize) {
    let counted: Vec<&SamMask> = want
        .iter()
        .filter(|m| {
            let f = m.mask.frame();
            m.area as f64 >= min_area * f.width as f64 * f.height as f64
        })
        .collect();
    let matched = counted
        .iter()
        .filter(|m| {
            got.iter().any(|o| {
                let inter = m.mask.intersection_count(&o.mask) as f64;
                let union = (m.mask.pixel_count() + o.mask.pixel_count()) as f64 - inter;
                union > 0.0 && inter / union >= min_iou
            })
        })
        .count();
    (matched, counted.len())
}

fn why(want: &[SamMask], got: &[SamMask]) {
    let f = want[0].mask.frame();
    let total = f.width as f64 * f.height as f64;
    for m in want {
        if (m.area as f64) < 0.01 * total {
            continue;
        }
        let best = got
            .iter()
            .map(|o| {
                let inter = m.mask.intersection_count(&o.mask) as f64;
                inter / ((m.mask.pixel_count() + o.mask.pixel_count()) as f64 - inter)
            })
            .fold(0.0, f64::max);
        if best >= 0.8 {
            continue;
        }
        let (x, y) = (m.point_coords[0] as u32, m.point_coords[1] as u32);
        let cov: Vec<String> = got
            .iter()
            .filter(|o| o.mask.get(x, y))
            .map(|o| format!("{:.1}%", 100.0 * o.area as f64 / total))
            .collect();
        let tried = got.iter().any(|o| o.point_coords == m.point_coords);
        println!(
            "    missed {:.1}% iou {:.3} best {best:.2} point ({x},{y}) tried {tried} covered by {cov:?}",
            100.0 * m.area as f64 / total,
            m.predicted_iou
        );
    }
}

fn stages(s: &AmgStats) -> String {
    let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
    format!(
        "{:.0} ms (encoder {:.0}, decoder {:.0}, postprocess {:.0}, nms {:.0}), {} prompts, {} candidates, {} masks",
        ms(s.total),
        ms(s.encode),
        ms(s.decode),
        ms(s.postprocess),
        ms(s.nms),
        s.prompts,
        s.candidates,
        s.masks
    )
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut images = Vec::new();
    let (mut threads, mut pps, mut ppb, mut repeat) = (2usize, 32usize, 32usize, 1usize);
    let mut mode = SamMode::Fast;
    let mut compare = false;
    let mut fast: Vec<(usize, usize)> = Vec::new();
    let mut i = 0;
    while i < args.len() {
        let next = |i: usize| args.get(i + 1).cloned().unwrap_or_default();
        let mut step = 2;
        match args[i].as_str() {
            "--threads" => threads = next(i).parse()?,
            "--points-per-side" => pps = next(i).parse()?,
            "--points-per-batch" => ppb = next(i).parse()?,
            "--repeat" => repeat = next(i).parse()?,
            "--mode" => mode = next(i).parse()?,
            "--compare" => {
                compare = true;
                step = 1;
            }
            "--fast" => {
                for spec in next(i).split(',') {
                    let (c, b) = spec.split_once(':').ok_or("--fast COARSE:BUDGET,...")?;
                    fast.push((c.parse()?, b.parse()?));
                }
            }
            other => {
                images.push(other.to_string());
                step = 1;
            }
        }
        i += step;
    }
    mesa_sam::set_cpu_threads(threads);
    if std::env::var_os("MESA_SAM_GLIBC_DEFAULTS").is_none() {
        mesa_sam::retain_freed_memory();
    }
    let t = Instant::now();
    let sam = MobileSam::load(None, Device::Cpu)?;
    println!(
        "model load {:.0} ms, {threads} threads",
        t.elapsed().as_secs_f64() * 1e3
    );
    let base = AmgOptions {
        mode,
        points_per_side: pps,
        points_per_batch: ppb,
        ..Default::default()
    };
    if fast.is_empty() {
        fast.push((base.fast_coarse_points_per_side, base.fast_max_prompts));
    }
    let sources: Vec<Option<String>> = if images.is_empty() {
        vec![None]
    } else {
        images.into_iter().map(Some).collect()
    };
    for (k, src) in sources.iter().enumerate() {
        let img = match src {
            Some(p) => mesa_image::load_rgb(std::path::Path::new(p))?,
            None => synthetic(640, 480),
        };
        let name = src.as_deref().unwrap_or("synthetic");
        println!("{name} ({}x{})", img.width(), img.height());
        if k == 0 {
            let _ = sam.encode(&img)?; // warm-up
            let t = Instant::now();
            let emb = sam.encode(&img)?;
            let enc_ms = t.elapsed().as_secs_f64() * 1e3;
            let pts: Vec<f64> = (0..64)
                .flat_map(|k| [(k * 13 % 1024) as f64, (k * 7 % 768) as f64])
                .collect();
            let c = tch::Tensor::from_slice(&pts).view([64, 1, 2]);
            let l = tch::Tensor::ones([64, 1], (tch::Kind::Int64, Device::Cpu));
            let t = Instant::now();
            let _ = sam.decode(&emb, Some((&c, &l)), None, MaskOutput::Multi)?;
            let dec_ms = t.elapsed().as_secs_f64() * 1e3;
            println!(
                "  encoder {enc_ms:.0} ms, decoder {dec_ms:.0} ms per 64 points (all upscaled)"
            );
        }
        let exact = if compare || mode == SamMode::Exact {
            let opts = AmgOptions {
                mode: SamMode::Exact,
                ..base.clone()
            };
            let (masks, s) = AutomaticMaskGenerator::new(&sam, opts).generate_with_stats(&img)?;
            println!("  exact: {}", stages(&s));
            Some(masks)
        } else {
            None
        };
        if mode == SamMode::Fast || compare {
            for &(coarse, budget) in &fast {
                let opts = AmgOptions {
                    mode: SamMode::Fast,
                    fast_coarse_points_per_side: coarse,
                    fast_max_prompts: budget,
                    ..base.clone()
                };
                let gen = AutomaticMaskGenerator::new(&sam, opts);
                for _ in 0..repeat {
                    let (masks, s) = gen.generate_with_stats(&img)?;
                    let mut line = format!("  fast {coarse}:{budget}: {}", stages(&s));
                    if let Some(ex) = &exact {
                        let (m, n) = recall(ex, &masks, 0.01, 0.8);
                        let (ma, na) = recall(ex, &masks, 0.0, 0.8);
                        line += &format!(
                            "; recall of exact masks >= 1% at IoU >= 0.8: {m}/{n} ({:.1}%), all sizes {ma}/{na}",
                            100.0 * m as f64 / n.max(1) as f64
                        );
                    }
                    println!("{line}");
                    if let (Some(ex), true) = (&exact, std::env::var_os("WHY").is_some()) {
                        why(ex, &masks);
                    }
                }
            }
        }
    }
    println!("peak RSS {:.0} MB", vm_hwm_mb().unwrap_or(f64::NAN));
    Ok(())
}
