//! XFeat on the CPU with 2 threads: one network pass at 640×480 and 320×320 (and a batch of 8
//! at 320×320), and the full `detect_and_compute` at 640×480. Throughput in images/s.
//! Compare with `tools/bench_xfeat_python.py` (the Python package on the same machine).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use mesa_xfeat::{synthetic, BatchNormMode, XFeat, DEFAULT_TOP_K};
use tch::Device;

fn bench(c: &mut Criterion) {
    mesa_xfeat::set_cpu_threads(2);
    let weights = mesa_xfeat::resolve_weights_path(None);
    if mesa_testkit::require_weights(weights, "XFeat weights").is_none() {
        return;
    }
    for (label, mode) in [
        ("exact", BatchNormMode::Exact),
        ("fused", BatchNormMode::Fused),
    ] {
        let xfeat = XFeat::load_with(None, Device::Cpu, mode).expect("weights");
        let mut g = c.benchmark_group(format!("xfeat_{label}"));
        g.sample_size(15)
            .warm_up_time(std::time::Duration::from_secs(1))
            .measurement_time(std::time::Duration::from_secs(4));
        for (w, h) in [(640u32, 480u32), (320, 320)] {
            let img = synthetic::draw(w, h, 0, 0);
            let x = xfeat.images_tensor(&[&img]).unwrap();
            g.throughput(Throughput::Elements(1));
            g.bench_function(format!("forward_{w}x{h}"), |b| {
                b.iter(|| xfeat.forward(&x).unwrap())
            });
        }
        let img = synthetic::draw(320, 320, 0, 0);
        let batch: Vec<_> = (0..8).map(|_| &img).collect();
        let x8 = xfeat.images_tensor(&batch).unwrap();
        g.throughput(Throughput::Elements(8));
        g.bench_function("forward_8x320x320", |b| {
            b.iter(|| xfeat.forward(&x8).unwrap())
        });
        let img = synthetic::draw(640, 480, 0, 0);
        g.throughput(Throughput::Elements(1));
        g.bench_function("detect_and_compute_640x480", |b| {
            b.iter(|| xfeat.detect_and_compute(&img, DEFAULT_TOP_K).unwrap())
        });
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
