//! Benchmarks: the 5-point solver, a full pose estimate, and AOR of one area match.
//! `cargo bench -p mesa-eval --bench pose` prints the figures.

#![allow(clippy::neg_cmp_op_on_partial_ord)]
use criterion::{criterion_group, criterion_main, Criterion};
use mesa_core::BoxF;
use mesa_eval::five_point::essential_five_point;
use mesa_eval::synthetic::{two_view_set, TwoViewParams};
use mesa_eval::{
    aor, estimate_relative_pose, pose::normalise_correspondences, Homography, Mat3, PoseConfig,
};

fn bench(c: &mut Criterion) {
    let set = two_view_set(
        3,
        &TwoViewParams {
            num_matches: 1000,
            noise_px: 0.5,
            outlier_ratio: 0.3,
            ..TwoViewParams::default()
        },
    );
    let pts = normalise_correspondences(&set.matches, &set.k0, &set.k1);
    let sample: [[f64; 4]; 5] = std::array::from_fn(|i| pts[i]);
    c.bench_function("five_point_solver", |b| {
        b.iter(|| essential_five_point(std::hint::black_box(&sample)))
    });
    c.bench_function("pose_1000_matches_30pct_outliers", |b| {
        b.iter(|| {
            estimate_relative_pose(&set.matches, &set.k0, &set.k1, &PoseConfig::default()).unwrap()
        })
    });
    let lo = PoseConfig {
        estimator: mesa_eval::EssentialEstimator::LoMsac,
        ..PoseConfig::default()
    };
    c.bench_function("pose_lo_msac_1000_matches_30pct_outliers", |b| {
        b.iter(|| estimate_relative_pose(&set.matches, &set.k0, &set.k1, &lo).unwrap())
    });
    let h = Homography::new(
        Mat3([[0.9, 0.1, 20.0], [-0.1, 0.9, 10.0], [1e-5, 0.0, 1.0]]),
        mesa_core::Size::new(640, 480),
        mesa_core::Size::new(640, 480),
    )
    .unwrap();
    let (b0, b1) = (
        BoxF::new(100.0, 100.0, 300.0, 260.0),
        BoxF::new(120.0, 90.0, 310.0, 250.0),
    );
    c.bench_function("aor_200x160_box_homography", |b| {
        b.iter(|| aor(&h, &b0, &b1))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
