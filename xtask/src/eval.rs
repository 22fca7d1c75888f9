//! `cargo xtask eval <set>`: area-matching evaluation (design §10) of `mesa batch` on sets with
//! ground truth: `oxford-boat`, `oxford-graf`, `rgbd-kinect` (under `--root`, default
//! `$MESA_DATA_DIR`), `synthetic` (rendered here with instance masks and exact depth + pose),
//! or `all`.
//!
//! For every similarity backend asked for, it runs `mesa batch` once over the set (one process,
//! the model loaded once), reads each pair's JSON and scores the matches against the GT: AOR per
//! match and per pair, AMP@0.6/0.7/0.8 (per match and per pair), AreaNum, similarity calls, ABN
//! pruning share and median stage times. It prints one table and writes `summary.json` and per-
//! pair `pairs.csv` under `--out`. xtask never links libtorch: the matching runs in the `mesa`
//! binary.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};
use mesa_core::{BoxF, Size};
use mesa_eval::area::{evaluate_area_pair, summarise_areas, AreaPairMetrics, AMP_THRESHOLDS};
use mesa_eval::datasets::{load_oxford, RgbdSequence};
use mesa_eval::geometry::Intrinsics;
use mesa_eval::gt::GtGeometry;
use serde_json::{json, Value};

use crate::eval_points::{self, PointPair, PoseGt};
use crate::{paths, setup};

/// Arguments of `cargo xtask eval`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Set: oxford-boat, oxford-graf, rgbd-kinect, scannet-scene0002, scannet-wide, synthetic,
    /// all (every one of them), scannet / homography / pairs (user sets under --root), or
    /// similarity (similarity-only evaluation of the shipped model).
    pub set: String,
    /// Folder holding the real sets (default: $MESA_DATA_DIR).
    #[arg(long)]
    pub root: Option<PathBuf>,
    /// Synthetic pairs to render.
    #[arg(long, default_value_t = 50)]
    pub synthetic_pairs: usize,
    /// Seed of the first synthetic pair.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Similarity backends to evaluate (each one `mesa batch` run; `none`: only the plain point
    /// matchers).
    #[arg(long, num_args = 1.., default_values_t = ["coverage".to_string(), "learned".to_string()])]
    pub similarity: Vec<String>,
    /// Feature mode passed to `mesa` (shared-map or per-area).
    #[arg(long, default_value = "shared-map")]
    pub features: String,
    /// Worker threads of `mesa batch`.
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// Output folder.
    #[arg(long, default_value = "out/eval")]
    pub out: PathBuf,
    /// Pair list for `scannet` (SuperGlue `*_pairs_with_gt.txt`, or lines `scene id0 id1` /
    /// `scene_id0_id1` for LoFTR-layout scene folders under --root).
    #[arg(long)]
    pub pairs: Option<PathBuf>,
    /// Masks per image from this folder (any mask format): `<DIR>/<image path relative to the
    /// set root, extension replaced by .json/.png/.npy>` or a SAM folder `<DIR>/<that path>/`;
    /// images without a mask file use the built-in segmenter.
    #[arg(long)]
    pub masks: Option<PathBuf>,
    /// Skip the point half (plain XFeat vs MESA+XFeat: MMA, pose AUC).
    #[arg(long)]
    pub no_points: bool,
    /// Segmenter of `mesa batch` for images without masks (`sam` or `builtin`; default: as
    /// `mesa`, SAM when its weights are installed).
    #[arg(long)]
    pub segmenter: Option<String>,
    /// Point matcher of MESA's A2PM (`mesa batch --matcher`: xfeat-lighterglue, xfeat).
    #[arg(long, default_value = "xfeat-lighterglue")]
    pub point_matcher: String,
    /// Extra arguments for `mesa batch` (after `--`).
    #[arg(last = true)]
    pub mesa_args: Vec<String>,
}

/// One pair to evaluate: images, optional masks, GT.
struct EvalItem {
    name: String,
    image0: PathBuf,
    image1: PathBuf,
    masks: Option<(PathBuf, PathBuf)>,
    /// Dense GT (area metrics, MMA); `None` for pose-only sets (ScanNet without depth).
    gt: Option<Box<dyn GtGeometry>>,
    pose: Option<PoseGt>,
}

/// Depth + pose GT of a rendered synthetic pair (mesa-synth's own warp, depth-consistent).
struct SynthGt {
    intrinsics: [mesa_synth::math::Intrinsics; 2],
    depth: [mesa_synth::DepthMap; 2],
    dst_from_src: [mesa_synth::math::RigidTransform; 2],
    size: Size,
}

impl SynthGt {
    fn warp(&self, src: usize, x: f64, y: f64) -> Option<(f64, f64)> {
        let dst = 1 - src;
        let (w, h) = (self.size.width as f64, self.size.height as f64);
        if !(x >= 0.0 && y >= 0.0 && x < w && y < h) {
            return None;
        }
        let d = self.depth[src].get(x as u32, y as u32) as f64;
        let p = mesa_synth::gt::warp_point(
            x,
            y,
            d,
            &self.intrinsics[src],
            &self.intrinsics[dst],
            &self.dst_from_src[src],
        )?;
        if !(p.x >= 0.0 && p.y >= 0.0 && p.x < w && p.y < h) {
            return None;
        }
        let dd = self.depth[dst].get(p.x as u32, p.y as u32) as f64;
        (dd > 0.0 && (dd - p.z).abs() / p.z < 0.2).then_some((p.x, p.y))
    }
}

impl GtGeometry for SynthGt {
    fn size0(&self) -> Size {
        self.size
    }
    fn size1(&self) -> Size {
        self.size
    }
    fn warp_0to1(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        self.warp(0, x, y)
    }
    fn warp_1to0(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        self.warp(1, x, y)
    }
}

fn data_root(args: &Args) -> Result<PathBuf> {
    args.root
        .clone()
        .or_else(|| std::env::var_os("MESA_DATA_DIR").map(PathBuf::from))
        .context("no --root and MESA_DATA_DIR is unset: the real sets cannot be found")
}

fn real_items(set: &str, root: &Path, args: &Args) -> Result<Vec<EvalItem>> {
    let dir = root.join(set);
    let pairs = match set {
        // User sets: --root is the set itself.
        "homography" => mesa_eval::datasets::load_homography_set(root)?,
        "scannet" => {
            let list = args.pairs.clone().context(
                "`scannet` needs --pairs FILE (SuperGlue pairs-with-gt or scene id0 id1)",
            )?;
            match mesa_eval::datasets::load_superglue_pairs(&list, root) {
                Ok(p) => p,
                Err(first) => mesa_eval::datasets::load_scannet_pair_list(root, &list)
                    .with_context(|| format!("{first}"))?,
            }
        }
        "oxford-boat" | "oxford-graf" => load_oxford(&dir)?,
        "rgbd-kinect" => {
            let k = Intrinsics::new(518.0, 519.0, 325.5, 253.5);
            let seq = RgbdSequence::open(&dir, Some(k), 0.001)?;
            let mut v = seq.pairs_with_step(1)?;
            v.extend(seq.pairs_with_step(2)?);
            v
        }
        "scannet-scene0002" => return scannet_items(&dir),
        "scannet-wide" => mesa_eval::datasets::load_superglue_pairs(
            &args
                .pairs
                .clone()
                .unwrap_or_else(|| dir.join("pairs_with_gt.txt")),
            &dir,
        )?,
        other => bail!("unknown set {other:?}"),
    };
    pairs
        .into_iter()
        .map(|p| {
            let gt = p.load_gt()?;
            let pose = match (p.k0, p.k1, p.cam1_from_cam0) {
                (Some(k0), Some(k1), Some(cam1_from_cam0)) => Some(PoseGt {
                    k0,
                    k1,
                    cam1_from_cam0,
                }),
                _ => None,
            };
            Ok(EvalItem {
                name: p.name,
                image0: p.image0,
                image1: p.image1,
                masks: None,
                gt,
                pose,
            })
        })
        .collect()
}

/// Mask file (or SAM folder) of `image` under `masks_dir`, by its path relative to `base`.
fn mask_for(image: &Path, masks_dir: &Path, base: &Path) -> Option<PathBuf> {
    let rel = image
        .strip_prefix(base)
        .ok()
        .map(Path::to_path_buf)
        .or_else(|| image.file_name().map(PathBuf::from))?;
    let stem = masks_dir.join(rel.with_extension(""));
    ["json", "png", "npy"]
        .iter()
        .map(|e| stem.with_extension(e))
        .chain(std::iter::once(stem.clone()))
        .find(|p| p.exists())
}

/// Uses `--masks` files where both images of a pair have one.
fn attach_masks(items: &mut [EvalItem], masks_dir: &Path, base: &Path) {
    let mut missing = 0;
    for it in items.iter_mut() {
        match (
            mask_for(&it.image0, masks_dir, base),
            mask_for(&it.image1, masks_dir, base),
        ) {
            (Some(a), Some(b)) => it.masks = Some((a, b)),
            _ => missing += 1,
        }
    }
    if missing > 0 {
        eprintln!(
            "--masks {}: {missing} of {} pairs have no mask file for both images; they use the built-in segmenter",
            masks_dir.display(),
            items.len()
        );
    }
}

/// The ScanNet scene: frame pairs 5, 10 and 15 frames apart, masks from its GT label maps
/// (`label-filt/N.png`, a real segmentation standing in for SAM), pose GT only (no depth).
fn scannet_items(dir: &Path) -> Result<Vec<EvalItem>> {
    let scene = mesa_eval::datasets::ScanNetScene::open(dir)?;
    let ids = scene.frame_ids()?;
    let mut items = Vec::new();
    for gap in [5, 10, 15] {
        for (k, &id0) in ids.iter().enumerate() {
            let Some(&id1) = ids.get(k + gap) else {
                continue;
            };
            let p = scene.pair(id0, id1)?;
            let labels = |id: u32| dir.join("label-filt").join(format!("{id}.png"));
            let masks = (labels(id0).is_file() && labels(id1).is_file())
                .then(|| (labels(id0), labels(id1)));
            let pose = match (p.k0, p.k1, p.cam1_from_cam0) {
                (Some(k0), Some(k1), Some(cam1_from_cam0)) => Some(PoseGt {
                    k0,
                    k1,
                    cam1_from_cam0,
                }),
                _ => None,
            };
            items.push(EvalItem {
                name: p.name.clone(),
                image0: p.image0.clone(),
                image1: p.image1.clone(),
                masks,
                gt: p.load_gt()?,
                pose,
            });
        }
    }
    Ok(items)
}

fn synthetic_items(args: &Args, dir: &Path) -> Result<Vec<EvalItem>> {
    let photos = mesa_synth::PhotoSet::default();
    let levels = [
        mesa_synth::Viewpoint::Small,
        mesa_synth::Viewpoint::Medium,
        mesa_synth::Viewpoint::Large,
    ];
    let mut items = Vec::new();
    for i in 0..args.synthetic_pairs {
        let seed = args.seed + i as u64;
        let params = mesa_synth::PairParams::new(levels[i % 3]);
        let pair = match mesa_synth::generate_pair(seed, &params) {
            Ok(p) => p,
            Err(e) => {
                eprintln!("synthetic seed {seed} skipped: {e}");
                continue;
            }
        };
        let views = pair.render(&photos);
        let pdir = dir.join(format!("pair_{seed:04}"));
        std::fs::create_dir_all(&pdir)?;
        let mut imgs = Vec::new();
        let mut masks = Vec::new();
        for (v, view) in views.iter().enumerate() {
            let img = pdir.join(format!("view{v}.png"));
            mesa_synth::io::write_rgb_png(&img, &view.colour)?;
            let (mut m, surfaces) = mesa_synth::io::view_masks(&pair.scene, view);
            m.entries.extend(surfaces.entries);
            let mp = pdir.join(format!("masks{v}.json"));
            mesa_masks::write_coco_rle_json(&mp, &m)?;
            imgs.push(img);
            masks.push(mp);
        }
        let cams = &pair.cameras;
        let rel = |s: usize, d: usize| {
            mesa_synth::gt::relative_pose(&cams[s].world_from_camera, &cams[d].world_from_camera)
        };
        // mesa-synth's principal point is in continuous coordinates (pixel (0, 0) spans
        // [0, 1)); mesa-eval's `Intrinsics` use OpenCV's convention (centre of pixel (0, 0) at
        // (0, 0)) and add the half pixel back when normalising image-frame points.
        let k =
            |c: &mesa_synth::math::Intrinsics| Intrinsics::new(c.fx, c.fy, c.cx - 0.5, c.cy - 0.5);
        let r = rel(0, 1);
        let pose = PoseGt {
            k0: k(&cams[0].intrinsics),
            k1: k(&cams[1].intrinsics),
            cam1_from_cam0: mesa_eval::geometry::RigidTransform {
                rotation: mesa_eval::geometry::Mat3(r.rotation.0),
                translation: [r.translation.x, r.translation.y, r.translation.z],
            },
        };
        let gt = SynthGt {
            intrinsics: [cams[0].intrinsics, cams[1].intrinsics],
            depth: [views[0].depth.clone(), views[1].depth.clone()],
            dst_from_src: [rel(0, 1), rel(1, 0)],
            size: Size::new(views[0].depth.size().width, views[0].depth.size().height),
        };
        items.push(EvalItem {
            name: format!("synthetic_{seed:04}"),
            image0: imgs[0].clone(),
            image1: imgs[1].clone(),
            masks: Some((masks[0].clone(), masks[1].clone())),
            gt: Some(Box::new(gt)),
            pose: Some(pose),
        });
    }
    Ok(items)
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

fn parse_box(v: &Value) -> Option<BoxF> {
    let a = v.as_array()?;
    let f = |i: usize| a.get(i).and_then(Value::as_f64).map(|x| x as f32);
    Some(BoxF::new(f(0)?, f(1)?, f(2)?, f(3)?))
}

/// Results of one backend on one set.
struct Run {
    similarity: String,
    metrics: Vec<(String, AreaPairMetrics)>,
    failed: usize,
    calls: Vec<f64>,
    pruned_share: Vec<f64>,
    timings: std::collections::BTreeMap<String, Vec<f64>>,
    points: Vec<PointPair>,
    /// Area matches per finished pair (with or without dense GT).
    match_counts: Vec<usize>,
}

fn run_backend(
    args: &Args,
    mesa: &Path,
    items: &[EvalItem],
    pairs_file: &Path,
    out: &Path,
    similarity: &str,
) -> Result<Run> {
    let out_dir = out.join(similarity);
    if out_dir.exists() {
        std::fs::remove_dir_all(&out_dir)?;
    }
    let status = Command::new(mesa)
        .arg("batch")
        .arg("--pairs")
        .arg(pairs_file)
        .arg("--out-dir")
        .arg(&out_dir)
        .args(["--similarity", similarity, "--features", &args.features])
        .args(["--jobs", &args.jobs.to_string()])
        .arg("--mask-cache")
        .arg(out.join("masks"))
        .args(if args.no_points {
            vec![]
        } else {
            vec!["--points", "--matcher", args.point_matcher.as_str()]
        })
        .args(
            args.segmenter
                .iter()
                .flat_map(|s| ["--segmenter", s.as_str()]),
        )
        .args(&args.mesa_args)
        .status()
        .with_context(|| format!("starting {}", mesa.display()))?;
    if !status.success() {
        eprintln!("mesa batch ({similarity}) exited with {status}; scoring the pairs it finished");
    }
    let mut run = Run {
        similarity: similarity.to_string(),
        metrics: Vec::new(),
        failed: 0,
        calls: Vec::new(),
        pruned_share: Vec::new(),
        timings: Default::default(),
        points: Vec::new(),
        match_counts: Vec::new(),
    };
    for (i, item) in items.iter().enumerate() {
        let path = out_dir.join(format!("pair_{:05}.json", i + 1));
        let Ok(text) = std::fs::read_to_string(&path) else {
            run.failed += 1;
            continue;
        };
        let v: Value =
            serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
        let matches: Vec<(BoxF, BoxF)> = v["matches"]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|m| Some((parse_box(&m["box0"])?, parse_box(&m["box1"])?)))
                    .collect()
            })
            .unwrap_or_default();
        run.match_counts.push(matches.len());
        if let Some(gt) = &item.gt {
            run.metrics
                .push((item.name.clone(), evaluate_area_pair(gt.as_ref(), &matches)));
        }
        let stats = &v["stats"];
        let calls = stats["similarity_calls"].as_f64().unwrap_or(0.0);
        let pruned = stats["pruned"].as_f64().unwrap_or(0.0);
        run.calls.push(calls);
        if calls + pruned > 0.0 {
            run.pruned_share.push(pruned / (calls + pruned));
        }
        if let Some(t) = stats["timings_ms"].as_object() {
            for (k, ms) in t {
                if let Some(ms) = ms.as_f64() {
                    run.timings.entry(k.clone()).or_default().push(ms);
                }
            }
        }
        if !args.no_points {
            let ms = stats["timings_ms"]["total"].as_f64().unwrap_or(f64::NAN)
                + stats["timings_ms"]["points"].as_f64().unwrap_or(f64::NAN);
            let c = eval_points::parse_correspondences(&v["correspondences"]);
            run.points.push(eval_points::point_metrics(
                &item.name,
                &c,
                item.gt.as_deref(),
                item.pose.as_ref(),
                ms,
            ));
        }
    }
    Ok(run)
}

fn table(set: &str, runs: &[Run]) -> (String, Value) {
    let mut s = String::new();
    let _ = writeln!(s, "\n{set}");
    let _ = writeln!(
        s,
        "  {:<11} {:>5} {:>7} {:>8} {:>8} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>8} {:>8} {:>8}",
        "similarity",
        "pairs",
        "matches",
        "AOR/m",
        "AOR/pair",
        "AMP.6",
        "AMP.7",
        "AMP.8",
        "AreaNum",
        "calls",
        "pruned",
        "sim ms",
        "graph ms",
        "total ms"
    );
    let mut out = serde_json::Map::new();
    for r in runs {
        let m: Vec<AreaPairMetrics> = r.metrics.iter().map(|(_, m)| m.clone()).collect();
        let sum = summarise_areas(&m, &AMP_THRESHOLDS);
        let t = |k: &str| median(r.timings.get(k).cloned().unwrap_or_default());
        let graph_ms = t("graphs") + t("cuts") + t("refinement");
        let _ = writeln!(
            s,
            "  {:<11} {:>5} {:>7.1} {:>8.3} {:>8.3} {:>7.3} {:>7.3} {:>7.3} {:>7.1} {:>7.0} {:>6.1}% {:>8.1} {:>8.1} {:>8.1}",
            r.similarity,
            sum.pairs,
            sum.matches_per_pair,
            sum.mean_aor_per_match,
            sum.mean_aor_per_pair,
            sum.amp_per_match.first().copied().unwrap_or(f64::NAN),
            sum.amp_per_match.get(1).copied().unwrap_or(f64::NAN),
            sum.amp_per_match.get(2).copied().unwrap_or(f64::NAN),
            sum.area_num,
            median(r.calls.clone()),
            100.0 * median(r.pruned_share.clone()),
            t("similarity") + t("similarity_prepare"),
            graph_ms,
            t("total"),
        );
        if r.failed > 0 {
            let _ = writeln!(s, "    ({} pairs failed or unfinished)", r.failed);
        }
        if r.metrics.len() < r.match_counts.len() {
            let n = r.match_counts.len();
            let mean = r.match_counts.iter().sum::<usize>() as f64 / n.max(1) as f64;
            let _ = writeln!(
                s,
                "    ({} of {n} pairs have no dense GT, so no area metrics; {mean:.1} area matches per pair over all {n})",
                n - r.metrics.len()
            );
        }
        let timings: serde_json::Map<String, Value> = r
            .timings
            .iter()
            .map(|(k, v)| (k.clone(), json!(median(v.clone()))))
            .collect();
        out.insert(
            r.similarity.clone(),
            json!({
                "summary": sum,
                "failed_pairs": r.failed,
                "median_similarity_calls": median(r.calls.clone()),
                "median_pruned_share": median(r.pruned_share.clone()),
                "median_timings_ms": timings,
                "pairs": r.metrics.iter().map(|(n, m)| json!({"name": n, "matches": m.num_matches, "mean_aor": m.mean_aor, "mean_aor_ref": m.mean_aor_ref, "acr": m.acr})).collect::<Vec<_>>(),
            }),
        );
    }
    (s, Value::Object(out))
}

fn csv(runs: &[Run]) -> String {
    let mut s = String::from("similarity,pair,matches,mean_aor,mean_aor_ref,acr\n");
    for r in runs {
        for (n, m) in &r.metrics {
            let _ = writeln!(
                s,
                "{},{},{},{:.4},{:.4},{:.4}",
                r.similarity, n, m.num_matches, m.mean_aor, m.mean_aor_ref, m.acr
            );
        }
    }
    s
}

/// `cargo xtask eval similarity`: the similarity-only evaluation (ROC-AUC of "overlap > 30 %",
/// Spearman with GT overlap, calibrated means, ms per pair) of every backend and feature mode
/// of the shipped model on held-out area pairs (synthetic scenes and the `--root` sets), by the
/// trainer's `--eval-only --no-save` (the model folder is not modified).
fn eval_similarity(args: &Args, cargo: &str) -> Result<u8> {
    let model = paths::root().join(mesa_core::DEFAULT_SIMILARITY_MODEL_DIR);
    let mut cmd = Command::new(cargo);
    cmd.args([
        "run",
        "--release",
        "-p",
        "mesa-similarity",
        "--bin",
        "train_similarity",
        "--",
        "--eval-only",
        "--no-save",
        "--features",
        "shared-map",
        "--out",
    ])
    .arg(&model)
    .current_dir(paths::root());
    if let Ok(root) = data_root(args) {
        cmd.arg("--eval-data").arg(root);
    }
    let status = cmd
        .status()
        .context("cannot start the similarity evaluation")?;
    Ok(if status.success() { 0 } else { 1 })
}

/// Runs `cargo xtask eval`; returns the exit code.
pub fn run(args: Args) -> Result<u8> {
    if !setup::is_complete() {
        println!("eval: running setup first");
        setup::ensure(&setup::Args::default())?;
    }
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_string());
    if args.set == "similarity" {
        return eval_similarity(&args, &cargo);
    }
    let mesa = paths::build_mesa(false)?;
    let sets: Vec<&str> = match args.set.as_str() {
        "all" => vec![
            "oxford-boat",
            "oxford-graf",
            "rgbd-kinect",
            "scannet-scene0002",
            "scannet-wide",
            "synthetic",
        ],
        s => vec![s],
    };
    let mut report = String::new();
    let mut summary = serde_json::Map::new();
    for set in sets {
        let out = args.out.join(set);
        std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
        // Absolute: `mesa batch` resolves relative paths against the pairs file's folder.
        let out =
            std::fs::canonicalize(&out).with_context(|| format!("resolving {}", out.display()))?;
        let items = if set == "synthetic" {
            synthetic_items(&args, &out.join("scenes"))?
        } else {
            match data_root(&args).and_then(|root| {
                let mut items = real_items(set, &root, &args)?;
                if let Some(dir) = &args.masks {
                    let base = if matches!(set, "scannet" | "pairs" | "homography") {
                        root.clone()
                    } else {
                        root.join(set)
                    };
                    attach_masks(&mut items, dir, &base);
                }
                Ok(items)
            }) {
                Ok(v) => v,
                Err(e) => {
                    eprintln!("SKIPPED {set}: {e:#}");
                    continue;
                }
            }
        };
        if items.is_empty() {
            eprintln!("SKIPPED {set}: no pairs");
            continue;
        }
        let mut pairs = String::new();
        for it in &items {
            let _ = write!(pairs, "{} {}", it.image0.display(), it.image1.display());
            if let Some((m0, m1)) = &it.masks {
                let _ = write!(pairs, " {} {}", m0.display(), m1.display());
            }
            pairs.push('\n');
        }
        let pairs_file = out.join("pairs.txt");
        std::fs::write(&pairs_file, pairs)?;
        println!("eval {set}: {} pairs", items.len());
        let mut runs = Vec::new();
        // `--similarity none`: the plain point matchers only.
        for sim in args.similarity.iter().filter(|s| s.as_str() != "none") {
            runs.push(run_backend(&args, &mesa, &items, &pairs_file, &out, sim)?);
        }
        let (mut text, mut v) = table(set, &runs);
        if !args.no_points {
            let pairs: Vec<eval_points::PlainPair> = items
                .iter()
                .map(|it| {
                    (
                        it.name.clone(),
                        it.image0.as_path(),
                        it.image1.as_path(),
                        it.gt.as_deref(),
                        it.pose.as_ref(),
                    )
                })
                .collect();
            let mut methods = vec![
                (
                    "XFeat MNN (full image)".to_string(),
                    eval_points::run_plain(&mesa, &pairs, &out, "mnn")?,
                ),
                (
                    "XFeat+LighterGlue (full image)".to_string(),
                    eval_points::run_plain(&mesa, &pairs, &out, "lighterglue")?,
                ),
            ];
            for r in &runs {
                methods.push((
                    format!("MESA+{} ({})", args.point_matcher, r.similarity),
                    r.points.clone(),
                ));
            }
            let (t, pv) = eval_points::table(&methods);
            text.push_str(&t);
            v["points"] = pv;
        }
        print!("{text}");
        report.push_str(&text);
        std::fs::write(out.join("pairs.csv"), csv(&runs))?;
        summary.insert(set.to_string(), v);
    }
    std::fs::create_dir_all(&args.out)?;
    std::fs::write(
        args.out.join("summary.json"),
        serde_json::to_string_pretty(&Value::Object(summary))? + "\n",
    )?;
    std::fs::write(args.out.join("summary.txt"), &report)?;
    println!(
        "\nwrote {}/summary.json and summary.txt (features: {})",
        args.out.display(),
        args.features
    );
    Ok(0)
}
