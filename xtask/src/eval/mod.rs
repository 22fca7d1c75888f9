//! `cargo xtask eval <set>`: area-matching evaluation (see docs/evaluation.md) of `mesa batch` with
//! ground truth: `oxford-boat`, `oxford-graf`, `rgbd-kinect`, `scannet-scene0002`,
//! `scannet-wide` (under `--root`, default `$MESA_DATA_DIR`), `synthetic` and `synthetic-wide`
//! (rendered here with instance masks and exact depth + pose), or `all`.
//!
//! `--ignore-set-masks` drops the masks a set brings (synthetic instance masks, ScanNet label
//! maps), so `mesa batch` segments those images with `--segmenter`. `--image-size WxH` evaluates
//! pose-only sets on resized copies of their images (intrinsics scaled to match, see
//! [`resize`]).
//!
//! For every similarity backend asked for, it runs `mesa batch` once over the set (one process,
//! the model loaded once), reads each pair's JSON and scores the matches against the GT: AOR per
//! match and per pair, AMP@0.6/0.7/0.8 (per match and per pair), AreaNum, similarity calls, ABN
//! pruning share and median stage times. It prints one table and writes `summary.json` and per-
//! pair `pairs.csv` under `--out`. xtask never links libtorch: the matching runs in the `mesa`
//! binary.
//!
//! The modules, by job: [`sets`] (the real sets' pairs, from mesa-eval's loaders, and their
//! masks), [`synthetic`] (the rendered sets), [`resize`] (`--image-size`), [`batch`] (the `mesa
//! batch` runs: pairs file, output files, scoring), [`points`] (the point half), [`matchable`]
//! (the masks' matchable areas) and [`table`] (the printed area table, `summary.json`,
//! `pairs.csv`).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use mesa_core::Size;
use mesa_eval::datasets::{EvalPair, NAMED_SETS};
use mesa_eval::gt::GtGeometry;
use serde_json::Value;

use crate::{paths, setup, train};
use points::PoseGt;
use synthetic::{synthetic_items, SynthSpec};

mod batch;
mod matchable;
mod points;
mod resize;
mod sets;
mod synthetic;
mod table;

/// The rendered sets (after [`NAMED_SETS`] in `all`).
const SYNTHETIC_SETS: [&str; 2] = ["synthetic", "synthetic-wide"];

/// Arguments of `cargo xtask eval`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Set: oxford-boat, oxford-graf, rgbd-kinect, scannet-scene0002, scannet-wide, synthetic,
    /// synthetic-wide, all (every one of them), scannet / homography / pairs (user sets under
    /// --root), or similarity (similarity-only evaluation of the shipped model).
    pub set: String,
    /// Folder holding the real sets (default: $MESA_DATA_DIR).
    #[arg(long)]
    pub root: Option<PathBuf>,
    /// Synthetic pairs to render (per synthetic set: `synthetic`, `synthetic-wide`).
    #[arg(long, default_value_t = 50)]
    pub synthetic_pairs: usize,
    /// Seed of the first synthetic pair.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Similarity backends to evaluate (each one `mesa batch` run; `none`: only the plain point
    /// matchers). Default: the shipped default `auto` and its first attempt `learned` alone.
    #[arg(long, num_args = 1.., default_values_t = ["auto".to_string(), "learned".to_string()])]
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
    /// Skip the plain full-image matchers of the point half (ablations of MESA alone).
    #[arg(long)]
    pub no_plain: bool,
    /// Segmenter of `mesa batch` for images without masks (`sam` or `builtin`; default: as
    /// `mesa`, SAM when its weights are installed).
    #[arg(long)]
    pub segmenter: Option<String>,
    /// Point matchers of MESA's A2PM (`mesa batch --matcher`: xfeat-lighterglue,
    /// aliked-lightglue, xfeat), each one `mesa batch` run per backend (masks cached between
    /// them); the area metrics are the first one's.
    #[arg(long, num_args = 1.., default_values_t = ["xfeat-lighterglue".to_string(), "aliked-lightglue".to_string()])]
    pub point_matcher: Vec<String>,
    /// Drop the masks a set brings (synthetic instance masks, scannet-scene0002's label maps):
    /// `mesa batch` segments those images with `--segmenter` instead (cached under
    /// `<out>/<set>/masks`). `--masks DIR` files are still used.
    #[arg(long)]
    pub ignore_set_masks: bool,
    /// Evaluate on images resized to WxH (e.g. 640x480, the ScanNet-1500 protocol): pose-only
    /// sets get resized copies under `<out>/<set>/resized/` and scaled intrinsics; sets with
    /// dense GT (homography, depth, synthetic) are refused unless already that size.
    #[arg(long, value_parser = resize::parse_image_size, conflicts_with = "eval_size")]
    pub image_size: Option<Size>,
    /// Evaluate poses in a WxH frame (the authors' A2PM protocol, e.g. 640x480 for ScanNet):
    /// MESA sees the original images (areas in its graph frame, crops cut from the originals)
    /// and its correspondences and the intrinsics are scaled to WxH before the pose; the plain
    /// matchers run on WxH copies (the ScanNet-1500 protocol). Pose-only sets only, as
    /// --image-size.
    #[arg(long, value_parser = resize::parse_image_size)]
    pub eval_size: Option<Size>,
    /// Ablation variants `NAME=ARGS` (repeatable): for every similarity and point matcher, one
    /// `mesa batch` run per variant with `ARGS` added (e.g. `--variant egam="--egam true"
    /// --variant no-collect="--global-collect 0"`), reported as `<similarity>@NAME`; the
    /// plain matchers run once. Without any, one run with no extra arguments. A variant's
    /// arguments come after those given after `--` and cannot repeat a flag given there.
    #[arg(long = "variant", value_parser = batch::parse_variant)]
    pub variants: Vec<batch::Variant>,
    /// Extra arguments for `mesa batch` (after `--`).
    #[arg(last = true)]
    pub mesa_args: Vec<String>,
}

/// One pair to evaluate: images, optional masks, GT.
pub(super) struct EvalItem {
    /// Pair name.
    name: String,
    /// Image 0.
    image0: PathBuf,
    /// Image 1.
    image1: PathBuf,
    /// Mask files of both images (else `mesa batch` segments them).
    masks: Option<(PathBuf, PathBuf)>,
    /// Dense GT (area metrics, MMA); `None` for pose-only sets (ScanNet without depth).
    gt: Option<Box<dyn GtGeometry>>,
    /// Pose GT (pose AUC), in the evaluation frame.
    pose: Option<PoseGt>,
    /// `--eval-size`: the evaluation frame of this pair (else the image frames).
    eval_frame: Option<resize::EvalFrame>,
}

impl EvalItem {
    /// The item of a loaded pair (its GT built now), with `masks`.
    fn from_pair(pair: EvalPair, masks: Option<(PathBuf, PathBuf)>) -> Result<Self> {
        let gt = pair.load_gt()?;
        let pose = PoseGt::of_pair(&pair);
        Ok(EvalItem {
            name: pair.name,
            image0: pair.image0,
            image1: pair.image1,
            masks,
            gt,
            pose,
            eval_frame: None,
        })
    }
}

/// `--root`, else `$MESA_DATA_DIR`.
fn data_root(args: &Args) -> Result<PathBuf> {
    args.root
        .clone()
        .or_else(|| std::env::var_os("MESA_DATA_DIR").map(PathBuf::from))
        .context("no --root and MESA_DATA_DIR is unset: the real sets cannot be found")
}

/// `cargo xtask eval similarity`: the similarity-only evaluation (ROC-AUC of "overlap > 30 %",
/// Spearman with GT overlap, calibrated means, ms per pair) of every backend and feature mode
/// of the shipped model on held-out area pairs (synthetic scenes and the `--root` sets), by the
/// trainer's `--eval-only --no-save` (the model folder is not modified).
fn eval_similarity(args: &Args) -> Result<u8> {
    let model = paths::root().join(mesa_core::DEFAULT_SIMILARITY_MODEL_DIR);
    let mut cmd = train::trainer_command();
    cmd.args([
        "--eval-only",
        "--no-save",
        "--features",
        "shared-map",
        "--out",
    ])
    .arg(&model);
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
    if args.set == "similarity" {
        return eval_similarity(&args);
    }
    let mesa = paths::build_mesa(false)?;
    let sets: Vec<&str> = match args.set.as_str() {
        "all" => NAMED_SETS.into_iter().chain(SYNTHETIC_SETS).collect(),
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
        let Some(items) = set_items(&args, set, &out)? else {
            continue;
        };
        let (text, v) = evaluate_set(&args, &mesa, set, &out, &items)?;
        print!("{text}");
        report.push_str(&text);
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

/// The pairs of `set` as evaluated: loaded or rendered (under `out`), with the masks asked for
/// and resized for `--image-size`; `None` (said as `SKIPPED`) when a real set cannot be loaded
/// or has no pairs, or when `all` meets a set `--image-size` refuses.
fn set_items(args: &Args, set: &str, out: &Path) -> Result<Option<Vec<EvalItem>>> {
    let synthetic = set.starts_with("synthetic");
    let render = |spec: &SynthSpec| {
        synthetic_items(spec, args.synthetic_pairs, args.seed, &out.join("scenes"))
    };
    let built = match set {
        "synthetic" => render(&SynthSpec::synthetic()),
        "synthetic-wide" => {
            SynthSpec::wide(data_root(args).ok().as_deref()).and_then(|spec| render(&spec))
        }
        _ => data_root(args).and_then(|root| sets::real_items(set, &root, args.pairs.as_deref())),
    };
    let mut items = match built {
        Ok(items) => items,
        Err(e) if !synthetic => {
            eprintln!("SKIPPED {set}: {e:#}");
            return Ok(None);
        }
        Err(e) => return Err(e),
    };
    // Image paths of user sets are relative to --root, of the named sets to their folder.
    let base = match data_root(args) {
        _ if synthetic => out.to_path_buf(),
        Ok(root) if matches!(set, "scannet" | "pairs" | "homography") => root,
        Ok(root) => root.join(set),
        Err(_) => out.to_path_buf(),
    };
    if args.ignore_set_masks {
        items.iter_mut().for_each(|it| it.masks = None);
    }
    if let (Some(dir), false) = (&args.masks, synthetic) {
        sets::attach_masks(&mut items, dir, &base);
    }
    let resize = args
        .image_size
        .map(|s| (s, resize::Frame::Inputs))
        .or(args.eval_size.map(|s| (s, resize::Frame::Evaluation)));
    if let Some((size, frame)) = resize {
        match resize::resize_items(&mut items, size, &out.join("resized"), &base, frame) {
            Ok(n) => println!(
                "eval {set}: {} at {}x{} ({n} resized copies under {})",
                match frame {
                    resize::Frame::Inputs => "images",
                    resize::Frame::Evaluation =>
                        "poses (MESA on the originals; plain matchers on copies)",
                },
                size.width,
                size.height,
                out.join("resized").display()
            ),
            Err(e) if args.set == "all" => {
                eprintln!("SKIPPED {set}: {e:#}");
                return Ok(None);
            }
            Err(e) => return Err(e),
        }
    }
    if args.ignore_set_masks {
        println!(
            "eval {set}: set masks dropped; segmenter: {}",
            args.segmenter.as_deref().unwrap_or("mesa's default")
        );
    }
    if items.is_empty() {
        eprintln!("SKIPPED {set}: no pairs");
        return Ok(None);
    }
    Ok(Some(items))
}

/// Evaluates `items` of `set`: one `mesa batch` run per similarity backend and point matcher
/// (outputs under `out`, `pairs.csv` written there), the area table, the matchable areas and,
/// unless `--no-points`, the point half. Returns the set's printed text and its summary JSON.
fn evaluate_set(
    args: &Args,
    mesa: &Path,
    set: &str,
    out: &Path,
    items: &[EvalItem],
) -> Result<(String, Value)> {
    let pairs_file = out.join("pairs.txt");
    batch::write_pairs_file(items, &pairs_file)?;
    println!("eval {set}: {} pairs", items.len());
    let mut runs = Vec::new();
    // Runs with the second and later point matchers: their points only.
    let mut point_runs = Vec::new();
    let matchers: &[String] = if args.no_points {
        &args.point_matcher[..1.min(args.point_matcher.len())]
    } else {
        &args.point_matcher
    };
    // `--similarity none`: the plain point matchers only.
    for sim in args.similarity.iter().filter(|s| s.as_str() != "none") {
        for (i, matcher) in matchers.iter().enumerate() {
            let variants: Vec<Option<&batch::Variant>> = if args.variants.is_empty() {
                vec![None]
            } else {
                args.variants.iter().map(Some).collect()
            };
            for variant in variants {
                let backend = batch::Backend::new(sim, matcher, i, variant);
                let r = batch::run_backend(args, mesa, items, &pairs_file, out, &backend)?;
                // The area table: every variant of the first matcher (a variant may change the
                // areas); the point table: all runs.
                if i == 0 {
                    runs.push(r);
                } else {
                    point_runs.push(r);
                }
            }
        }
    }
    let (mut text, mut v) = table::table(set, &runs);
    if let Some((per_pair, pairs)) = matchable::matchable_per_pair(items) {
        let _ = writeln!(
            text,
            "  matchable: {per_pair:.1} areas per pair over {pairs} pairs (one-to-one pairs of \
             the given masks' boxes with AOR ≥ 0.6, greedy; the graph's fused areas can add more)"
        );
        v["matchable_per_pair"] = per_pair.into();
    }
    if !args.no_points {
        let mesa_runs: Vec<&batch::Run> = runs.iter().chain(&point_runs).collect();
        for line in mesa_runs.iter().filter_map(|r| r.egam_line()) {
            let _ = writeln!(text, "{line}");
        }
        let (t, pv) = points::compare(mesa, items, out, &mesa_runs, !args.no_plain)?;
        text.push_str(&t);
        v["points"] = pv;
    }
    std::fs::write(out.join("pairs.csv"), table::csv(&runs))?;
    Ok((text, v))
}
