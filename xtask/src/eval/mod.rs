//! `cargo xtask eval <set>`: area-matching evaluation (see docs/evaluation.md) of `mesa batch` with
//! ground truth: `oxford-boat`, `oxford-graf`, `rgbd-kinect`, `scannet-scene0002`,
//! `scannet-wide` (under `--root`, default `$MESA_DATA_DIR`), `synthetic` and `synthetic-wide`
//! (rendered here with instance masks and exact depth + pose), or `all`.
//!
//! `--ignore-set-masks` drops the masks a set brings (synthetic instance masks, ScanNet label
//! maps), so `mesa batch` segments those images with `--segmenter`. `--image-size WxH` evaluates
//! pose-only sets on resized copies of their images (intrinsics scaled to match, see
//! [`scale_intrinsics`]).
//!
//! For every similarity backend asked for, it runs `mesa batch` once over the set (one process,
//! the model loaded once), reads each pair's JSON and scores the matches against the GT: AOR per
//! match and per pair, AMP@0.6/0.7/0.8 (per match and per pair), AreaNum, similarity calls, ABN
//! pruning share and median stage times. It prints one table and writes `summary.json` and per-
//! pair `pairs.csv` under `--out`. xtask never links libtorch: the matching runs in the `mesa`
//! binary.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Component, Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};
use mesa_core::{BoxF, Size};
use mesa_eval::area::{evaluate_area_pair, summarise_areas, AreaPairMetrics, AMP_THRESHOLDS};
use mesa_eval::datasets::{load_oxford, RgbdSequence};
use mesa_eval::gt::GtGeometry;
use mesa_geometry::{Intrinsics, RigidTransform};
use serde_json::{json, Value};

use crate::eval_points::{self, PointPair, PoseGt};
use crate::{paths, setup};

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
    #[arg(long, value_parser = parse_image_size)]
    pub image_size: Option<Size>,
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
    intrinsics: [Intrinsics; 2],
    depth: [mesa_synth::DepthMap; 2],
    dst_from_src: [RigidTransform; 2],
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
        "scannet" | "pairs" => {
            let list = args.pairs.clone().with_context(|| {
                format!("`{set}` needs --pairs FILE (SuperGlue pairs-with-gt or scene id0 id1)")
            })?;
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

/// How a synthetic set is rendered.
struct SynthSpec {
    /// Set name (prefix of the pair names).
    name: &'static str,
    /// Viewpoint level of pair `i`: `levels[i % levels.len()]`.
    levels: &'static [mesa_synth::Viewpoint],
    /// Whether view 1 gets a different light.
    lighting_change: bool,
    /// Blur sigma range of view 1, pixels (`(0, 0)`: none).
    blur_sigma_px: (f64, f64),
    /// Photos for photo textures (empty: procedural textures only).
    photos: mesa_synth::PhotoSet,
}

/// Folders under the data root whose images may texture synthetic scenes: training-side sets
/// only. The held-out evaluation sets ([`HELD_OUT_SETS`]) must never appear here.
const TRAINING_PHOTO_FOLDERS: [&str; 2] = ["eth3d-pair", "scannet-scene0002/color"];

/// Name prefixes of the held-out sets (never used as textures).
const HELD_OUT_SETS: [&str; 3] = ["scannet-wide", "rgbd-kinect", "oxford-"];

impl SynthSpec {
    /// `synthetic`: small/medium/large in turn, same light, no blur, procedural textures.
    fn synthetic() -> SynthSpec {
        SynthSpec {
            name: "synthetic",
            levels: &[
                mesa_synth::Viewpoint::Small,
                mesa_synth::Viewpoint::Medium,
                mesa_synth::Viewpoint::Large,
            ],
            lighting_change: false,
            blur_sigma_px: (0.0, 0.0),
            photos: mesa_synth::PhotoSet::default(),
        }
    }

    /// `synthetic-wide`: wide viewpoint changes, a different light and a 0–1.5 px blur in view
    /// 1, photo textures from [`TRAINING_PHOTO_FOLDERS`] under the data root when present.
    fn wide(args: &Args) -> Result<SynthSpec> {
        Ok(SynthSpec {
            name: "synthetic-wide",
            levels: &[mesa_synth::Viewpoint::Wide],
            lighting_change: true,
            blur_sigma_px: (0.0, 1.5),
            photos: training_photos(data_root(args).ok().as_deref())?,
        })
    }

    fn params(&self, i: usize) -> mesa_synth::PairParams {
        let mut p = mesa_synth::PairParams::new(self.levels[i % self.levels.len()]);
        p.lighting_change = self.lighting_change;
        p.blur_sigma_px = self.blur_sigma_px;
        p.photo_count = self.photos.photos.len();
        p
    }
}

/// The photos of every [`TRAINING_PHOTO_FOLDERS`] entry present under `root`, in that order
/// (each folder sorted by name); says which folders were used, and loudly when none was.
fn training_photos(root: Option<&Path>) -> Result<mesa_synth::PhotoSet> {
    let mut set = mesa_synth::PhotoSet::default();
    let mut used = Vec::new();
    if let Some(root) = root {
        for folder in TRAINING_PHOTO_FOLDERS {
            if HELD_OUT_SETS.iter().any(|h| folder.starts_with(h)) {
                bail!("{folder} is a held-out evaluation set: never a texture source");
            }
            let dir = root.join(folder);
            if !dir.is_dir() {
                continue;
            }
            let photos = mesa_synth::photos::load_photo_folder(&dir)
                .with_context(|| format!("loading photo textures from {}", dir.display()))?;
            used.push(format!(
                "{} ({} photos)",
                dir.display(),
                photos.photos.len()
            ));
            set.photos.extend(photos.photos);
        }
    }
    if used.is_empty() {
        eprintln!(
            "synthetic-wide: NO PHOTO TEXTURES: none of {} found under {} — procedural textures only",
            TRAINING_PHOTO_FOLDERS.join(", "),
            root.map_or_else(
                || "the data root (no --root, MESA_DATA_DIR unset)".to_string(),
                |r| r.display().to_string()
            )
        );
    } else {
        println!("synthetic-wide: photo textures from {}", used.join(", "));
    }
    Ok(set)
}

fn synthetic_items(args: &Args, spec: &SynthSpec, dir: &Path) -> Result<Vec<EvalItem>> {
    let mut items = Vec::new();
    let mut skipped = Vec::new();
    let mut rotations = Vec::new();
    let mut covisibility = Vec::new();
    for i in 0..args.synthetic_pairs {
        let seed = args.seed + i as u64;
        let params = spec.params(i);
        let pair = match mesa_synth::generate_pair(seed, &params) {
            Ok(p) => p,
            Err(e) => {
                eprintln!("{} seed {seed} skipped: {e}", spec.name);
                skipped.push(seed);
                continue;
            }
        };
        rotations.push(pair.rotation_deg());
        covisibility.push(pair.covisibility);
        let views = pair.render(&spec.photos);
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
        // mesa-synth's cameras are the one `mesa_geometry::Intrinsics` (OpenCV convention),
        // the pose evaluation's own.
        let pose = PoseGt {
            k0: cams[0].intrinsics,
            k1: cams[1].intrinsics,
            cam1_from_cam0: rel(0, 1),
        };
        let gt = SynthGt {
            intrinsics: [cams[0].intrinsics, cams[1].intrinsics],
            depth: [views[0].depth.clone(), views[1].depth.clone()],
            dst_from_src: [rel(0, 1), rel(1, 0)],
            size: Size::new(views[0].depth.size().width, views[0].depth.size().height),
        };
        items.push(EvalItem {
            name: format!("{}_{seed:04}", spec.name),
            image0: imgs[0].clone(),
            image1: imgs[1].clone(),
            masks: Some((masks[0].clone(), masks[1].clone())),
            gt: Some(Box::new(gt)),
            pose: Some(pose),
        });
    }
    let range = |v: &[f64]| {
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        (lo, median(v.to_vec()), hi)
    };
    if items.is_empty() {
        eprintln!(
            "{}: none of the {} seeds generated",
            spec.name, args.synthetic_pairs
        );
        return Ok(items);
    }
    let (r0, rm, r1) = range(&rotations);
    let (c0, cm, c1) = range(&covisibility);
    println!(
        "{}: {} of {} seeds generated{}; relative rotation {r0:.0}–{r1:.0}° (median {rm:.0}°), \
         co-visibility {c0:.2}–{c1:.2} (median {cm:.2})",
        spec.name,
        items.len(),
        args.synthetic_pairs,
        if skipped.is_empty() {
            String::new()
        } else {
            format!(" (skipped seeds: {skipped:?})")
        },
    );
    Ok(items)
}

/// Parses `WxH` (e.g. `640x480`).
fn parse_image_size(s: &str) -> std::result::Result<Size, String> {
    let bad = || format!("expected WxH such as 640x480, got {s:?}");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let (w, h): (u32, u32) = (
        w.trim().parse().map_err(|_| bad())?,
        h.trim().parse().map_err(|_| bad())?,
    );
    if !(16..=8192).contains(&w) || !(16..=8192).contains(&h) {
        return Err(format!("{s}: each side must be within 16..=8192 pixels"));
    }
    Ok(Size::new(w, h))
}

/// Intrinsics of an image of size `from` resized to `to`. mesa-eval's [`Intrinsics`] hold
/// `cx, cy` in OpenCV's convention (the centre of pixel (0, 0) at (0, 0)); a resize (the
/// Triangle filter of `mesa_image::resize_bilinear`, pixel centres aligned) maps the corner-
/// origin image frame by `x' = sx·x`, `y' = sy·y` with `sx = W'/W`, `sy = H'/H`, so
/// `fx' = sx·fx`, `cx' = sx·(cx + 0.5) − 0.5` (and the same for y): [`Intrinsics::scaled`].
/// (SuperGlue's naive `cx' = sx·cx` is off by `(1 − sx)/2` px, 0.25 px for 1296 → 640.)
fn scale_intrinsics(k: &Intrinsics, from: Size, to: Size) -> Intrinsics {
    k.scaled(
        to.width as f64 / from.width as f64,
        to.height as f64 / from.height as f64,
    )
}

/// The path of `image` relative to `base` (else its path without the root), for mirroring it
/// under another folder.
fn relative_name(image: &Path, base: &Path) -> PathBuf {
    match image.strip_prefix(base) {
        Ok(rel) => rel.to_path_buf(),
        Err(_) => image
            .components()
            .filter(|c| matches!(c, Component::Normal(_)))
            .collect(),
    }
}

/// `--image-size`: pairs with a pose but no dense GT get resized copies of their images
/// (PNG, under `dir`, mirroring the paths relative to `base`; images already that size are
/// kept) and intrinsics scaled by [`scale_intrinsics`]. Pairs with dense GT are refused unless
/// both images already have that size (their GT is not resampled).
fn resize_items(items: &mut [EvalItem], to: Size, dir: &Path, base: &Path) -> Result<usize> {
    for it in items.iter() {
        if let Some(gt) = &it.gt {
            let (s0, s1) = (gt.size0(), gt.size1());
            if s0 != to || s1 != to {
                bail!(
                    "--image-size {}x{}: pair {} has dense GT (homography or depth) at {}x{} / \
                     {}x{}, which is not resampled; run this set without --image-size",
                    to.width,
                    to.height,
                    it.name,
                    s0.width,
                    s0.height,
                    s1.width,
                    s1.height
                );
            }
        }
    }
    // Original path → (path to use, original size).
    let mut done: HashMap<PathBuf, (PathBuf, Size)> = HashMap::new();
    let mut resized = 0;
    let mut resize = |image: &Path| -> Result<(PathBuf, Size)> {
        if let Some(r) = done.get(image) {
            return Ok(r.clone());
        }
        let img = mesa::load_rgb(image)?;
        let from = img.size();
        let path = if from == to {
            image.to_path_buf()
        } else {
            let path = dir.join(relative_name(image, base)).with_extension("png");
            if let Some(parent) = path.parent() {
                std::fs::create_dir_all(parent)
                    .with_context(|| format!("creating {}", parent.display()))?;
            }
            mesa::save_png(&path, &mesa::resize_bilinear(&img, to))?;
            resized += 1;
            path
        };
        done.insert(image.to_path_buf(), (path.clone(), from));
        Ok((path, from))
    };
    for it in items.iter_mut().filter(|it| it.gt.is_none()) {
        let (p0, s0) = resize(&it.image0)?;
        let (p1, s1) = resize(&it.image1)?;
        it.image0 = p0;
        it.image1 = p1;
        if let Some(pose) = &mut it.pose {
            pose.k0 = scale_intrinsics(&pose.k0, s0, to);
            pose.k1 = scale_intrinsics(&pose.k1, s1, to);
        }
    }
    Ok(resized)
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

/// Mean over the pairs with ground truth and given masks of [`mesa_eval::matchable_areas`] at
/// AOR ≥ 0.6 on the masks' boxes (image frame), and the number of pairs it is over (pairs
/// whose masks do not load are left out); `None` when no pair has both.
fn matchable_per_pair(items: &[EvalItem]) -> Option<(f64, usize)> {
    // The masks resized to their image's frame (the ground truth's), boxes in image pixels.
    let boxes = |path: &Path, image_size: Size| -> Option<Vec<BoxF>> {
        let opts = mesa_masks::LoadOptions {
            graph_frame: Some(image_size),
            expected_image_size: Some(image_size),
            ..Default::default()
        };
        let loaded = mesa_masks::load(path, &opts).ok()?;
        Some(
            loaded
                .masks
                .entries
                .iter()
                .map(|e| e.mask.bbox().to_boxf())
                .collect(),
        )
    };
    let counts: Vec<f64> = items
        .iter()
        .filter_map(|it| {
            let gt = it.gt.as_deref()?;
            let (m0, m1) = it.masks.as_ref()?;
            let b0 = boxes(m0, gt.size0())?;
            let b1 = boxes(m1, gt.size1())?;
            Some(mesa_eval::matchable_areas(gt, &b0, &b1, 0.6) as f64)
        })
        .collect();
    (!counts.is_empty()).then(|| {
        (
            counts.iter().sum::<f64>() / counts.len() as f64,
            counts.len(),
        )
    })
}

/// Results of one backend on one set.
struct Run {
    similarity: String,
    /// The A2PM point matcher of the run.
    matcher: String,
    metrics: Vec<(String, AreaPairMetrics)>,
    failed: usize,
    calls: Vec<f64>,
    pruned_share: Vec<f64>,
    timings: std::collections::BTreeMap<String, Vec<f64>>,
    points: Vec<PointPair>,
    /// Area matches per finished pair (with or without dense GT).
    match_counts: Vec<usize>,
}

#[allow(clippy::too_many_arguments)]
fn run_backend(
    args: &Args,
    mesa: &Path,
    items: &[EvalItem],
    pairs_file: &Path,
    out: &Path,
    similarity: &str,
    matcher: &str,
    dir_name: &str,
) -> Result<Run> {
    let out_dir = out.join(dir_name);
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
            vec!["--points", "--matcher", matcher]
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
        matcher: matcher.to_string(),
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
        if !path.exists() {
            run.failed += 1;
            continue;
        }
        let file = mesa::MatchFile::load(&path)?;
        let matches = file.boxes();
        run.match_counts.push(matches.len());
        if let Some(gt) = &item.gt {
            run.metrics
                .push((item.name.clone(), evaluate_area_pair(gt.as_ref(), &matches)));
        }
        let stats = &file.stats;
        let calls = stats.similarity_calls as f64;
        let pruned = stats.pruned as f64;
        run.calls.push(calls);
        if calls + pruned > 0.0 {
            run.pruned_share.push(pruned / (calls + pruned));
        }
        for (k, ms) in &stats.timings_ms {
            run.timings.entry(k.clone()).or_default().push(*ms);
        }
        if !args.no_points {
            let stage = |k: &str| stats.timings_ms.get(k).copied().unwrap_or(f64::NAN);
            let ms = stage("total") + stage("points");
            let c: Vec<_> = file
                .correspondences
                .iter()
                .flatten()
                .map(|c| mesa_core::Correspondence {
                    x0: c[0],
                    y0: c[1],
                    x1: c[2],
                    y1: c[3],
                    score: c[4],
                })
                .collect();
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
        "mesa-similarity-train",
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
            "synthetic-wide",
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
        let synthetic = set.starts_with("synthetic");
        let built = match set {
            "synthetic" => synthetic_items(&args, &SynthSpec::synthetic(), &out.join("scenes")),
            "synthetic-wide" => SynthSpec::wide(&args)
                .and_then(|spec| synthetic_items(&args, &spec, &out.join("scenes"))),
            _ => data_root(&args).and_then(|root| real_items(set, &root, &args)),
        };
        let mut items = match built {
            Ok(items) => items,
            Err(e) if !synthetic => {
                eprintln!("SKIPPED {set}: {e:#}");
                continue;
            }
            Err(e) => return Err(e),
        };
        // Image paths of user sets are relative to --root, of the named sets to their folder.
        let base = match data_root(&args) {
            _ if synthetic => out.clone(),
            Ok(root) if matches!(set, "scannet" | "pairs" | "homography") => root,
            Ok(root) => root.join(set),
            Err(_) => out.clone(),
        };
        if args.ignore_set_masks {
            items.iter_mut().for_each(|it| it.masks = None);
        }
        if let (Some(dir), false) = (&args.masks, synthetic) {
            attach_masks(&mut items, dir, &base);
        }
        if let Some(size) = args.image_size {
            match resize_items(&mut items, size, &out.join("resized"), &base) {
                Ok(n) => println!(
                    "eval {set}: images at {}x{} ({n} resized copies under {})",
                    size.width,
                    size.height,
                    out.join("resized").display()
                ),
                Err(e) if args.set == "all" => {
                    eprintln!("SKIPPED {set}: {e:#}");
                    continue;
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
        // Runs with the second and later point matchers: their points only.
        let mut point_runs = Vec::new();
        // `--similarity none`: the plain point matchers only.
        for sim in args.similarity.iter().filter(|s| s.as_str() != "none") {
            let matchers: &[String] = if args.no_points {
                &args.point_matcher[..1.min(args.point_matcher.len())]
            } else {
                &args.point_matcher
            };
            for (i, matcher) in matchers.iter().enumerate() {
                let dir = if i == 0 {
                    sim.clone()
                } else {
                    format!("{sim}+{}", matcher.replace([':', '/', '\\'], "_"))
                };
                let r = run_backend(&args, &mesa, &items, &pairs_file, &out, sim, matcher, &dir)?;
                if i == 0 {
                    runs.push(r);
                } else {
                    point_runs.push(r);
                }
            }
        }
        let (mut text, mut v) = table(set, &runs);
        if let Some((per_pair, pairs)) = matchable_per_pair(&items) {
            let _ = writeln!(
                text,
                "  matchable: {per_pair:.1} areas per pair over {pairs} pairs (one-to-one pairs of \
                 the given masks' boxes with AOR ≥ 0.6, greedy; the graph's fused areas can add more)"
            );
            v["matchable_per_pair"] = per_pair.into();
        }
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
                (
                    "ALIKED+LightGlue (full image)".to_string(),
                    eval_points::run_plain(&mesa, &pairs, &out, "aliked-lightglue")?,
                ),
            ];
            for r in runs.iter().chain(&point_runs) {
                methods.push((
                    format!("MESA+{} ({})", r.matcher, r.similarity),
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

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("xtask-eval-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// A 3-D point lands, in the resized image, at the original pixel scaled by (W'/W, H'/H)
    /// in the corner-origin image frame; the naive `cx' = sx·cx` misses it.
    #[test]
    fn scaled_intrinsics_project_to_the_scaled_pixel() {
        let k = Intrinsics::new(1163.45, 1164.79, 653.626, 481.6);
        let (from, to) = (Size::new(1296, 968), Size::new(640, 480));
        let (sx, sy) = (640.0 / 1296.0, 480.0 / 968.0);
        let k2 = scale_intrinsics(&k, from, to);
        let naive = Intrinsics::new(k.fx * sx, k.fy * sy, k.cx * sx, k.cy * sy);
        for p in [[0.3, -0.2, 2.0], [-1.1, 0.7, 3.5], [0.0, 0.0, 1.0]] {
            let (u, v) = k.project(p).unwrap();
            let (u2, v2) = k2.project(p).unwrap();
            assert!((u2 - sx * u).abs() < 1e-9, "{u2} vs {}", sx * u);
            assert!((v2 - sy * v).abs() < 1e-9, "{v2} vs {}", sy * v);
            let (un, _) = naive.project(p).unwrap();
            assert!((un - sx * u).abs() > 0.2, "the naive scaling should be off");
        }
        assert_eq!(scale_intrinsics(&k, from, from), k);
    }

    /// The resize the eval uses keeps that frame: a bright column at x = 10 (centre 10.5)
    /// ends up with its intensity centroid at 10.5 · sx.
    #[test]
    fn the_resize_maps_the_corner_frame_by_the_scale() {
        let (w, h) = (40u32, 20u32);
        let mut raw = vec![0u8; (3 * w * h) as usize];
        for y in 0..h {
            let i = 3 * (y * w + 10) as usize;
            raw[i..i + 3].copy_from_slice(&[200, 200, 200]);
        }
        let img = mesa_core::RgbImage::from_raw(w, h, raw).unwrap();
        for (tw, th) in [(20u32, 10u32), (16, 8)] {
            let r = mesa::resize_bilinear(&img, Size::new(tw, th));
            let row = th / 2;
            let (mut m, mut mx) = (0.0, 0.0);
            for x in 0..tw {
                let v = r.as_raw()[3 * (row * tw + x) as usize] as f64;
                m += v;
                mx += v * (x as f64 + 0.5);
            }
            let want = 10.5 * tw as f64 / w as f64;
            assert!((mx / m - want).abs() < 0.05, "{} vs {want}", mx / m);
        }
    }

    #[test]
    fn image_sizes_parse() {
        assert_eq!(parse_image_size("640x480"), Ok(Size::new(640, 480)));
        assert_eq!(parse_image_size("1296X968"), Ok(Size::new(1296, 968)));
        for bad in [
            "640",
            "x480",
            "640x",
            "0x480",
            "ax b",
            "640x480x3",
            "99999x10",
        ] {
            assert!(parse_image_size(bad).is_err(), "{bad}");
        }
    }

    struct Dense(Size);
    impl GtGeometry for Dense {
        fn size0(&self) -> Size {
            self.0
        }
        fn size1(&self) -> Size {
            self.0
        }
        fn warp_0to1(&self, x: f64, y: f64) -> Option<(f64, f64)> {
            Some((x, y))
        }
        fn warp_1to0(&self, x: f64, y: f64) -> Option<(f64, f64)> {
            Some((x, y))
        }
    }

    fn item(name: &str, image0: PathBuf, image1: PathBuf, gt: Option<Size>) -> EvalItem {
        EvalItem {
            name: name.into(),
            image0,
            image1,
            masks: None,
            gt: gt.map(|s| Box::new(Dense(s)) as Box<dyn GtGeometry>),
            pose: Some(PoseGt {
                k0: Intrinsics::new(60.0, 60.0, 31.5, 23.5),
                k1: Intrinsics::new(50.0, 50.0, 31.5, 23.5),
                cam1_from_cam0: RigidTransform::IDENTITY,
            }),
        }
    }

    #[test]
    fn resize_items_scales_pose_only_pairs_and_refuses_dense_gt() {
        let d = tmp_dir("resize");
        let data = d.join("data");
        std::fs::create_dir_all(data.join("scene")).unwrap();
        let img = mesa_core::RgbImage::from_raw(64, 48, vec![90u8; 3 * 64 * 48]).unwrap();
        let (a, b) = (data.join("scene/a.jpg"), data.join("scene/b.png"));
        mesa::save_png(&a, &img).unwrap();
        mesa::save_png(&b, &img).unwrap();
        let to = Size::new(32, 24);
        let out = d.join("resized");

        let mut items = vec![item("p", a.clone(), b.clone(), None)];
        let n = resize_items(&mut items, to, &out, &data).unwrap();
        assert_eq!(n, 2);
        assert_eq!(items[0].image0, out.join("scene/a.png"));
        assert_eq!(items[0].image1, out.join("scene/b.png"));
        let r = mesa::load_rgb(&items[0].image0).unwrap();
        assert_eq!(r.size(), to);
        let pose = items[0].pose.as_ref().unwrap();
        assert_eq!(pose.k0, Intrinsics::new(30.0, 30.0, 15.5, 11.5));
        assert_eq!(pose.k1.fx, 25.0);

        // Already at the size: kept as they are.
        let mut same = vec![item("s", a.clone(), b.clone(), None)];
        assert_eq!(
            resize_items(&mut same, Size::new(64, 48), &out, &data).unwrap(),
            0
        );
        assert_eq!(same[0].image0, a);
        assert_eq!(same[0].pose.as_ref().unwrap().k0.fx, 60.0);

        // Dense GT: refused unless it already has the size.
        let mut dense = vec![item("d", a.clone(), b.clone(), Some(Size::new(64, 48)))];
        let e = resize_items(&mut dense, to, &out, &data)
            .unwrap_err()
            .to_string();
        assert!(e.contains("dense GT") && e.contains("d"), "{e}");
        assert!(resize_items(&mut dense, Size::new(64, 48), &out, &data).is_ok());
        assert_eq!(dense[0].image0, a);
    }

    #[test]
    fn training_photo_folders_exclude_held_out_sets() {
        for f in TRAINING_PHOTO_FOLDERS {
            assert!(!HELD_OUT_SETS.iter().any(|h| f.starts_with(h)), "{f}");
        }
        // Without a data root: procedural textures only, no error.
        assert!(training_photos(None).unwrap().photos.is_empty());
        let d = tmp_dir("photos");
        std::fs::create_dir_all(d.join("eth3d-pair")).unwrap();
        std::fs::create_dir_all(d.join("scannet-wide")).unwrap();
        let img = mesa_core::RgbImage::from_raw(8, 8, vec![10u8; 192]).unwrap();
        mesa::save_png(&d.join("eth3d-pair/x.png"), &img).unwrap();
        mesa::save_png(&d.join("scannet-wide/held_out.png"), &img).unwrap();
        assert_eq!(training_photos(Some(&d)).unwrap().photos.len(), 1);
    }

    #[test]
    fn synthetic_specs() {
        let s = SynthSpec::synthetic();
        for i in 0..3 {
            let p = s.params(i);
            assert_eq!(p, mesa_synth::PairParams::new(s.levels[i]));
        }
        let args = Args {
            set: "synthetic-wide".into(),
            root: Some(tmp_dir("no-photos")),
            synthetic_pairs: 2,
            seed: 0,
            similarity: vec![],
            features: "shared-map".into(),
            jobs: 1,
            out: PathBuf::from("unused"),
            pairs: None,
            masks: None,
            no_points: true,
            segmenter: None,
            point_matcher: vec!["xfeat".into()],
            ignore_set_masks: false,
            image_size: None,
            mesa_args: vec![],
        };
        let w = SynthSpec::wide(&args).unwrap();
        let p = w.params(5);
        assert_eq!(p.viewpoint, mesa_synth::Viewpoint::Wide);
        assert!(p.lighting_change);
        assert_eq!(p.blur_sigma_px, (0.0, 1.5));
        assert_eq!(p.photo_count, 0);
    }
}
