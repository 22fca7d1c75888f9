//! One 640×480 view of a generated scene, single thread (target ≤ 100 ms).

use criterion::{criterion_group, criterion_main, Criterion};
use mesa_synth::{generate_pair, render_view, PairParams, PhotoSet, RenderMode, Viewpoint};

fn bench_render(c: &mut Criterion) {
    let pair = generate_pair(7, &PairParams::new(Viewpoint::Medium)).expect("seed 7 pair");
    let photos = PhotoSet::default();
    let mut g = c.benchmark_group("render_640x480_single_thread");
    g.sample_size(20);
    for (name, mode) in [
        ("full", RenderMode::Full),
        ("geometry_only", RenderMode::GeometryOnly),
    ] {
        g.bench_function(name, |b| {
            b.iter(|| {
                render_view(
                    &pair.scene,
                    &pair.cameras[0],
                    &pair.lighting[0],
                    &photos,
                    mode,
                )
            })
        });
    }
    g.finish();
    c.bench_function("generate_pair_640x480", |b| {
        b.iter(|| generate_pair(7, &PairParams::new(Viewpoint::Medium)))
    });
}

criterion_group!(benches, bench_render);
criterion_main!(benches);
