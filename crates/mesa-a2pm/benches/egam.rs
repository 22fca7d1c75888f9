//! EGAM's cost per pair: 8 area matches of 300 point matches each (one of them wrong) and 1000
//! whole-image matches at 640×480, the size of a `mesa match --points` pair.
//! `cargo bench -p mesa-a2pm --bench egam` prints the figure.

use criterion::{criterion_group, criterion_main, Criterion};
use mesa_a2pm::{egam, EgamConfig};
use mesa_core::Correspondence;
use mesa_eval::synthetic::{two_view_set, TwoViewParams};

fn bench(c: &mut Criterion) {
    let set = two_view_set(
        7,
        &TwoViewParams {
            num_matches: 3400,
            noise_px: 0.7,
            outlier_ratio: 0.1,
            ..TwoViewParams::default()
        },
    );
    let mut areas: Vec<Vec<Correspondence>> = set.matches[..2400]
        .chunks(300)
        .map(|c| c.to_vec())
        .collect();
    for m in areas[3].iter_mut() {
        m.x1 += 120.0;
    }
    let global = set.matches[2400..].to_vec();
    let refs: Vec<&[Correspondence]> = areas.iter().map(|a| a.as_slice()).collect();
    c.bench_function("egam_8_areas_300_matches_1000_global", |b| {
        b.iter(|| {
            egam(
                std::hint::black_box(&refs),
                &global,
                1.0,
                true,
                &EgamConfig::default(),
            )
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
