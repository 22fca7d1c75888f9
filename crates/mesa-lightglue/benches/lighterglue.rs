//! LighterGlue on one pair of 1024, 2048 and 4096 XFeat keypoints per image, with and without
//! point pruning, on 2 CPU threads.
//!
//! Keypoints come from our XFeat (top 4096) on the Oxford boat pair under `$MESA_DATA_DIR`, or
//! on a synthetic 1280×960 pair without it; the first K (best scores) of each image are
//! matched. The inputs are written to `target/tmp/lighterglue-bench-inputs.safetensors` so
//! that the Python package can be timed on the same ones:
//! `.venv/bin/python tools/lighterglue_reference.py --bench --in target/tmp/lighterglue-bench-inputs.safetensors`.
//! After the criterion group a summary prints the median and minimum of 5 runs per case in the
//! layout of the Python script's (`cargo bench -p mesa-lightglue -- summary` runs only the
//! summary: the filter matches no criterion case). `$MESA_BENCH_THREADS` overrides the 2 threads. Skips (with a message) when the weights are missing.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use mesa_core::{RgbImage, Size};
use mesa_lightglue::{keypoints_tensor, resolve_weights_path, LightGlueConfig, LighterGlue};
use mesa_xfeat::{synthetic, XFeat};
use tch::{Device, Tensor};

const SIZES: [i64; 3] = [1024, 2048, 4096];

struct Inputs {
    kpts: [Tensor; 2],
    desc: [Tensor; 2],
    size: [Size; 2],
}

fn load_rgb(path: &Path) -> Option<RgbImage> {
    mesa_image::load_rgb(path).ok()
}

fn images() -> (String, RgbImage, RgbImage) {
    if let Some(dir) = std::env::var_os("MESA_DATA_DIR") {
        let boat = PathBuf::from(dir).join("oxford-boat");
        if let (Some(a), Some(b)) = (
            load_rgb(&boat.join("img1.png")),
            load_rgb(&boat.join("img2.png")),
        ) {
            return ("oxford-boat".into(), a, b);
        }
    }
    (
        "synthetic 1280x960".into(),
        synthetic::draw(1280, 960, 0, 0),
        synthetic::draw(1280, 960, 11, -7),
    )
}

fn inputs() -> Option<Inputs> {
    mesa_testkit::require_weights(mesa_xfeat::resolve_weights_path(None), "XFeat weights")?;
    mesa_testkit::require_weights(resolve_weights_path(None), "LighterGlue weights")?;
    let xfeat = XFeat::load(None, Device::Cpu).expect("xfeat");
    let (name, a, b) = images();
    let f0 = xfeat.detect_and_compute(&a, 4096).expect("features");
    let f1 = xfeat.detect_and_compute(&b, 4096).expect("features");
    eprintln!(
        "bench inputs: {name}, {} + {} keypoints",
        f0.len(),
        f1.len()
    );
    let k0 = keypoints_tensor(&f0.keypoints, Device::Cpu).expect("kpts");
    let k1 = keypoints_tensor(&f1.keypoints, Device::Cpu).expect("kpts");
    let size = |s: Size| Tensor::from_slice(&[s.width as i64, s.height as i64]);
    let out =
        PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("lighterglue-bench-inputs.safetensors");
    if let Some(dir) = out.parent() {
        let _ = std::fs::create_dir_all(dir);
    }
    let written = Tensor::write_safetensors(
        &[
            ("kpts0", k0.shallow_clone()),
            ("desc0", f0.descriptors.shallow_clone()),
            ("size0", size(f0.image_size)),
            ("kpts1", k1.shallow_clone()),
            ("desc1", f1.descriptors.shallow_clone()),
            ("size1", size(f1.image_size)),
        ],
        &out,
    );
    match written {
        Ok(()) => eprintln!("bench inputs written to {}", out.display()),
        Err(e) => eprintln!("could not write {}: {e}", out.display()),
    }
    Some(Inputs {
        kpts: [k0, k1],
        desc: [f0.descriptors, f1.descriptors],
        size: [f0.image_size, f1.image_size],
    })
}

/// CPU threads: `$MESA_BENCH_THREADS`, default 2.
fn threads() -> usize {
    std::env::var("MESA_BENCH_THREADS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2)
}

fn bench(c: &mut Criterion) {
    mesa_lightglue::set_cpu_threads(threads());
    let Some(inp) = inputs() else {
        return;
    };
    let pruned = LighterGlue::load(None, Device::Cpu).expect("weights");
    let full = LighterGlue::load_with(None, Device::Cpu, LightGlueConfig::without_pruning())
        .expect("weights");
    let mut group = c.benchmark_group("lighterglue");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(10));
    for k in SIZES {
        let take = |t: &Tensor| t.narrow(0, 0, k.min(t.size()[0]));
        let (k0, k1) = (take(&inp.kpts[0]), take(&inp.kpts[1]));
        let (d0, d1) = (take(&inp.desc[0]), take(&inp.desc[1]));
        for (label, lg) in [("pruning", &pruned), ("no-pruning", &full)] {
            group.bench_with_input(BenchmarkId::new(label, k), &k, |b, _| {
                b.iter(|| {
                    lg.match_pair(&k0, &d0, inp.size[0], &k1, &d1, inp.size[1])
                        .expect("match")
                })
            });
        }
    }
    group.finish();
    summary(&inp, &pruned, &full);
}

/// Median and minimum of a few runs per case, printed in the layout of
/// `tools/lighterglue_reference.py --bench` (the Python package on the same inputs).
fn summary(inp: &Inputs, pruned: &LighterGlue, full: &LighterGlue) {
    const REPEATS: usize = 5;
    println!(
        "rust LighterGlue (mesa-lightglue, tch), {} threads, device cpu",
        tch::get_num_threads()
    );
    println!(
        "{:>10} {:>8} {:>10} {:>8} {:>8}",
        "keypoints", "pruning", "median ms", "min ms", "matches"
    );
    for k in SIZES {
        let take = |t: &Tensor| t.narrow(0, 0, k.min(t.size()[0]));
        let (k0, k1) = (take(&inp.kpts[0]), take(&inp.kpts[1]));
        let (d0, d1) = (take(&inp.desc[0]), take(&inp.desc[1]));
        for (label, lg) in [("on", pruned), ("off", full)] {
            let run = || {
                lg.match_pair(&k0, &d0, inp.size[0], &k1, &d1, inp.size[1])
                    .expect("match")
            };
            let _ = run(); // warm-up
            let mut times = Vec::with_capacity(REPEATS);
            let mut matches = 0;
            for _ in 0..REPEATS {
                let t = Instant::now();
                matches = run().len();
                times.push(t.elapsed().as_secs_f64() * 1e3);
            }
            times.sort_by(f64::total_cmp);
            println!(
                "{k:>10} {label:>8} {:>10.1} {:>8.1} {matches:>8}",
                times[REPEATS / 2],
                times[0]
            );
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
