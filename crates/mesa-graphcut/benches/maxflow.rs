//! Criterion benchmarks of the BK solver (`cargo bench -p mesa-graphcut`). The side-by-side
//! comparison with PyMaxflow is `cargo xtask bench graphcut`.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use mesa_graphcut::instances::StInstance;
use mesa_graphcut::{BinaryMrf, Graph};

fn grids(c: &mut Criterion) {
    let mut group = c.benchmark_group("grid");
    group.sample_size(10);
    for inst in [
        StInstance::grid_random(512, 512, 1),
        StInstance::grid_random(1024, 1024, 2),
        StInstance::grid_segmentation(512, 512, 3),
    ] {
        let mut graph = Graph::<f64>::with_capacity(inst.num_nodes, inst.edges.len());
        group.bench_function(inst.name.as_str(), |b| {
            b.iter(|| {
                inst.build(&mut graph);
                black_box(graph.max_flow())
            })
        });
    }
    group.finish();
}

fn dense(c: &mut Criterion) {
    let mut group = c.benchmark_group("dense_mrf");
    for n in [50usize, 100, 200] {
        let inst = StInstance::dense_mrf(n, 10 + n as u64);
        let mut mrf = BinaryMrf::<f64>::with_capacity(n, inst.edges.len());
        let mut labels = Vec::new();
        // Build included: set every term, then solve (the MESA use).
        group.bench_function(format!("{n} nodes, build+solve"), |b| {
            b.iter(|| {
                mrf.reset(n);
                for (i, &(s, t)) in inst.tedges.iter().enumerate() {
                    let _ = mrf.set_unary(i, s, t);
                }
                for &(i, j, w, _) in &inst.edges {
                    let _ = mrf.add_potts(i as usize, j as usize, w);
                }
                black_box(mrf.solve_into(&mut labels))
            })
        });
    }
    group.finish();
}

criterion_group!(benches, dense, grids);
criterion_main!(benches);
