//! Similarity cost on this machine: head forward per pair (batched, cached features), coverage
//! and descriptor per pair, and one backbone pass per 320² area image (XFeat when its weights
//! exist, else the random-projection stand-in). Run: `cargo bench -p mesa-similarity`.

use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion};
use mesa_similarity::backbone::{patch_descriptors, DenseBackbone, RandomProjectionBackbone};
use mesa_similarity::backends::{coverage_raw, descriptor_raw};
use mesa_similarity::model::{blank_card, LearnedModel};
use mesa_similarity::{AreaImageConfig, GrayImage, HeadConfig};
use tch::{Device, Kind, Tensor};

fn rand_desc(b: i64, n: i64) -> Tensor {
    let t = Tensor::randn([b, n, 64], (Kind::Float, Device::Cpu));
    let n = t.norm_scalaropt_dim(2, [2i64].as_slice(), true);
    t / n
}

fn bench(c: &mut Criterion) {
    tch::set_num_threads(2);
    tch::manual_seed(0);
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let model_dir = root.join(mesa_core::DEFAULT_SIMILARITY_MODEL_DIR);
    let model = LearnedModel::load(&model_dir, Device::Cpu).unwrap_or_else(|e| {
        eprintln!("{e}; benchmarking an untrained head of the default shape");
        LearnedModel::new(
            blank_card("xfeat", AreaImageConfig::default(), HeadConfig::default()),
            Device::Cpu,
        )
    });
    let grid = model.card.area.grid() as i64;
    let batch = 16;
    let d0 = rand_desc(batch, grid * grid);
    let d1 = rand_desc(batch, grid * grid);
    let mut g = c.benchmark_group("similarity");
    g.sample_size(10);
    g.bench_function(
        format!(
            "learned head, {batch} pairs batched (d={})",
            model.card.head.d_model
        ),
        |b| b.iter(|| model.raw_similarity(&d0, &d1, (grid, grid)).unwrap()),
    );
    let (e0, e1) = (d0.narrow(0, 0, 1), d1.narrow(0, 0, 1));
    g.bench_function("learned head, 1 pair", |b| {
        b.iter(|| model.raw_similarity(&e0, &e1, (grid, grid)).unwrap())
    });
    g.bench_function(format!("correlation evidence alone, {batch} pairs"), |b| {
        b.iter(|| {
            mesa_similarity::evidence::correlation_evidence(
                &d0,
                &d1,
                model.card.head.evidence_temperature,
            )
        })
    });
    let (x, y) = (d0.get(0), d1.get(0));
    g.bench_function("coverage, 1 pair", |b| {
        b.iter(|| coverage_raw(&x, &y, grid, 0.8, 0))
    });
    g.bench_function("descriptor, 1 pair", |b| b.iter(|| descriptor_raw(&x, &y)));

    let weights = root.join("weights/xfeat.safetensors");
    let backbone: Box<dyn DenseBackbone> = match mesa_similarity::xfeat::load(&weights, Device::Cpu)
    {
        Ok(x) => Box::new(x),
        Err(e) => {
            eprintln!("{e}; timing the random-projection stand-in instead of XFeat");
            Box::new(RandomProjectionBackbone::new(1, 64))
        }
    };
    let area = GrayImage::filled(mesa_core::Size::new(320, 320), 0.5);
    let areas: Vec<&GrayImage> = (0..8).map(|_| &area).collect();
    g.bench_function(
        format!("{} backbone, 8 area images 320² batched", backbone.name()),
        |b| b.iter(|| patch_descriptors(backbone.as_ref(), &areas, 8).unwrap()),
    );
    let full = GrayImage::filled(mesa_core::Size::new(640, 480), 0.5);
    g.bench_function(
        format!(
            "{} backbone, one 640×480 image (shared-map mode)",
            backbone.name()
        ),
        |b| b.iter(|| patch_descriptors(backbone.as_ref(), &[&full], 1).unwrap()),
    );
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
