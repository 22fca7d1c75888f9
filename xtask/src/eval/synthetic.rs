//! The synthetic sets of `cargo xtask eval`: `synthetic` and `synthetic-wide`, rendered by
//! mesa-synth with instance masks and exact depth + pose ([`SynthGt`]).

use std::path::Path;

use anyhow::{bail, Context, Result};
use mesa_core::Size;
use mesa_eval::gt::GtGeometry;
use mesa_geometry::{Intrinsics, RigidTransform};

use super::points::PoseGt;
use super::EvalItem;
use crate::stats::median;

/// Depth + pose GT of a rendered synthetic pair: mesa-synth's own warp (the renderer's
/// projection, bit for bit, which [`mesa_eval::DepthPose`] rounds differently), with
/// `DepthPose`'s depth-consistency test.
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
        let tolerance = mesa_eval::DepthPose::DEFAULT_CONSISTENCY;
        (dd > 0.0 && (dd - p.z).abs() / p.z < tolerance).then_some((p.x, p.y))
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

/// How a synthetic set is rendered.
pub(super) struct SynthSpec {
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
    pub(super) fn synthetic() -> SynthSpec {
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
    pub(super) fn wide(data_root: Option<&Path>) -> Result<SynthSpec> {
        Ok(SynthSpec {
            name: "synthetic-wide",
            levels: &[mesa_synth::Viewpoint::Wide],
            lighting_change: true,
            blur_sigma_px: (0.0, 1.5),
            photos: training_photos(data_root)?,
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

/// Renders `count` pairs of `spec` from seed `first_seed` on into `dir` (`pair_<seed>/`: the
/// views and their instance masks) and says how wide their viewpoint changes are; a seed that
/// does not generate is skipped (and named).
pub(super) fn synthetic_items(
    spec: &SynthSpec,
    count: usize,
    first_seed: u64,
    dir: &Path,
) -> Result<Vec<EvalItem>> {
    let mut items = Vec::new();
    let mut skipped = Vec::new();
    let mut rotations = Vec::new();
    let mut covisibility = Vec::new();
    for i in 0..count {
        let seed = first_seed + i as u64;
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
        let index = usize::try_from(seed).with_context(|| format!("seed {seed}: too large"))?;
        let pdir = mesa_synth::io::pair_dir(dir, index);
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
            eval_frame: None,
        });
    }
    let range = |v: &[f64]| {
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        (lo, median(v.to_vec()), hi)
    };
    if items.is_empty() {
        eprintln!("{}: none of the {} seeds generated", spec.name, count);
        return Ok(items);
    }
    let (r0, rm, r1) = range(&rotations);
    let (c0, cm, c1) = range(&covisibility);
    println!(
        "{}: {} of {} seeds generated{}; relative rotation {r0:.0}–{r1:.0}° (median {rm:.0}°), \
         co-visibility {c0:.2}–{c1:.2} (median {cm:.2})",
        spec.name,
        items.len(),
        count,
        if skipped.is_empty() {
            String::new()
        } else {
            format!(" (skipped seeds: {skipped:?})")
        },
    );
    Ok(items)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn training_photo_folders_exclude_held_out_sets() {
        for f in TRAINING_PHOTO_FOLDERS {
            assert!(!HELD_OUT_SETS.iter().any(|h| f.starts_with(h)), "{f}");
        }
        // Without a data root: procedural textures only, no error.
        assert!(training_photos(None).unwrap().photos.is_empty());
        let tmp = tempfile::tempdir().unwrap();
        let d = tmp.path();
        std::fs::create_dir_all(d.join("eth3d-pair")).unwrap();
        std::fs::create_dir_all(d.join("scannet-wide")).unwrap();
        let img = mesa_core::RgbImage::from_raw(8, 8, vec![10u8; 192]).unwrap();
        mesa::save_png(&d.join("eth3d-pair/x.png"), &img).unwrap();
        mesa::save_png(&d.join("scannet-wide/held_out.png"), &img).unwrap();
        assert_eq!(training_photos(Some(d)).unwrap().photos.len(), 1);
    }

    #[test]
    fn synthetic_specs() {
        let s = SynthSpec::synthetic();
        for i in 0..3 {
            let p = s.params(i);
            assert_eq!(p, mesa_synth::PairParams::new(s.levels[i]));
        }
        let no_photos = tempfile::tempdir().unwrap();
        let w = SynthSpec::wide(Some(no_photos.path())).unwrap();
        let p = w.params(5);
        assert_eq!(p.viewpoint, mesa_synth::Viewpoint::Wide);
        assert!(p.lighting_change);
        assert_eq!(p.blur_sigma_px, (0.0, 1.5));
        assert_eq!(p.photo_count, 0);
    }
}
