//! `--image-size WxH`: pose-only pairs evaluated on resized copies of their images, with their
//! intrinsics scaled to match ([`scale_intrinsics`]); `--eval-size WxH`: MESA on the originals,
//! its correspondences mapped to the WxH evaluation frame ([`EvalFrame`]), the plain matchers on
//! the copies.

use std::collections::HashMap;
use std::path::{Component, Path, PathBuf};

use anyhow::{bail, Context, Result};
use mesa_core::Size;
use mesa_geometry::Intrinsics;

use super::EvalItem;

/// What a resize changes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Frame {
    /// `--image-size`: every matcher sees the resized copies.
    Inputs,
    /// `--eval-size`: only the plain matchers see them; MESA's correspondences are scaled.
    Evaluation,
}

/// The evaluation frame of a pair (`--eval-size`): per image the scale from its image frame
/// (corner origin) to the evaluation frame, and the copies the plain matchers see.
#[derive(Debug, Clone)]
pub(super) struct EvalFrame {
    /// `(sx, sy)` of image 0: `x_eval = sx · x_image`.
    pub scale0: (f32, f32),
    /// `(sx, sy)` of image 1.
    pub scale1: (f32, f32),
    /// Image 0 at the evaluation size.
    pub plain_image0: PathBuf,
    /// Image 1 at the evaluation size.
    pub plain_image1: PathBuf,
}

impl EvalFrame {
    /// A correspondence of the image frames in the evaluation frame.
    pub fn eval_from_image(&self, c: mesa_core::Correspondence) -> mesa_core::Correspondence {
        mesa_core::Correspondence {
            x0: c.x0 * self.scale0.0,
            y0: c.y0 * self.scale0.1,
            x1: c.x1 * self.scale1.0,
            y1: c.y1 * self.scale1.1,
            score: c.score,
        }
    }
}

/// Parses `WxH` (e.g. `640x480`).
pub(super) fn parse_image_size(s: &str) -> std::result::Result<Size, String> {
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

/// `--image-size` / `--eval-size`: pairs with a pose but no dense GT get resized copies of their
/// images (PNG, under `dir`, mirroring the paths relative to `base`; images already that size are
/// kept) and intrinsics scaled by [`scale_intrinsics`]; [`Frame::Inputs`] puts the copies in
/// place of the images, [`Frame::Evaluation`] records them with the scales in an [`EvalFrame`].
/// Pairs with dense GT are refused unless both images already have that size (their GT is not
/// resampled).
pub(super) fn resize_items(
    items: &mut [EvalItem],
    to: Size,
    dir: &Path,
    base: &Path,
    frame: Frame,
) -> Result<usize> {
    let flag = match frame {
        Frame::Inputs => "--image-size",
        Frame::Evaluation => "--eval-size",
    };
    for it in items.iter() {
        if let Some(gt) = &it.gt {
            let (s0, s1) = (gt.size0(), gt.size1());
            if s0 != to || s1 != to {
                bail!(
                    "{flag} {}x{}: pair {} has dense GT (homography or depth) at {}x{} / \
                     {}x{}, which is not resampled; run this set without {flag}",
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
        match frame {
            Frame::Inputs => {
                it.image0 = p0;
                it.image1 = p1;
            }
            Frame::Evaluation => {
                let scale = |s: Size| {
                    (
                        to.width as f32 / s.width as f32,
                        to.height as f32 / s.height as f32,
                    )
                };
                it.eval_frame = Some(EvalFrame {
                    scale0: scale(s0),
                    scale1: scale(s1),
                    plain_image0: p0,
                    plain_image1: p1,
                });
            }
        }
        if let Some(pose) = &mut it.pose {
            pose.k0 = scale_intrinsics(&pose.k0, s0, to);
            pose.k1 = scale_intrinsics(&pose.k1, s1, to);
        }
    }
    Ok(resized)
}

#[cfg(test)]
mod tests {
    use super::super::points::PoseGt;
    use super::*;
    use mesa_eval::gt::{GtGeometry, Homography};
    use mesa_geometry::{Mat3, RigidTransform};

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

    fn item(name: &str, image0: PathBuf, image1: PathBuf, gt: Option<Size>) -> EvalItem {
        EvalItem {
            name: name.into(),
            image0,
            image1,
            masks: None,
            gt: gt.map(|s| {
                let identity = Homography::new(Mat3::IDENTITY, s, s).unwrap();
                Box::new(identity) as Box<dyn GtGeometry>
            }),
            pose: Some(PoseGt {
                k0: Intrinsics::new(60.0, 60.0, 31.5, 23.5),
                k1: Intrinsics::new(50.0, 50.0, 31.5, 23.5),
                cam1_from_cam0: RigidTransform::IDENTITY,
            }),
            eval_frame: None,
        }
    }

    #[test]
    fn resize_items_scales_pose_only_pairs_and_refuses_dense_gt() {
        let tmp = tempfile::tempdir().unwrap();
        let d = tmp.path();
        let data = d.join("data");
        std::fs::create_dir_all(data.join("scene")).unwrap();
        let img = mesa_core::RgbImage::from_raw(64, 48, vec![90u8; 3 * 64 * 48]).unwrap();
        let (a, b) = (data.join("scene/a.jpg"), data.join("scene/b.png"));
        mesa::save_png(&a, &img).unwrap();
        mesa::save_png(&b, &img).unwrap();
        let to = Size::new(32, 24);
        let out = d.join("resized");

        let mut items = vec![item("p", a.clone(), b.clone(), None)];
        let n = resize_items(&mut items, to, &out, &data, Frame::Inputs).unwrap();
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
            resize_items(&mut same, Size::new(64, 48), &out, &data, Frame::Inputs).unwrap(),
            0
        );
        assert_eq!(same[0].image0, a);
        assert_eq!(same[0].pose.as_ref().unwrap().k0.fx, 60.0);

        // Dense GT: refused unless it already has the size.
        let mut dense = vec![item("d", a.clone(), b.clone(), Some(Size::new(64, 48)))];
        let e = resize_items(&mut dense, to, &out, &data, Frame::Inputs)
            .unwrap_err()
            .to_string();
        assert!(e.contains("dense GT") && e.contains("d"), "{e}");
        assert!(resize_items(&mut dense, Size::new(64, 48), &out, &data, Frame::Inputs).is_ok());
        assert_eq!(dense[0].image0, a);

        // The evaluation frame: images kept, copies and scales recorded, K scaled.
        let mut eval = vec![item("e", a.clone(), b.clone(), None)];
        resize_items(&mut eval, to, &out, &data, Frame::Evaluation).unwrap();
        assert_eq!(eval[0].image0, a);
        let f = eval[0].eval_frame.as_ref().unwrap();
        assert_eq!(f.plain_image0, out.join("scene/a.png"));
        assert_eq!(f.scale0, (0.5, 0.5));
        assert_eq!(eval[0].pose.as_ref().unwrap().k0.fx, 30.0);
        let c = f.eval_from_image(mesa_core::Correspondence {
            x0: 10.0,
            y0: 4.0,
            x1: 64.0,
            y1: 48.0,
            score: 1.0,
        });
        assert_eq!((c.x0, c.y0, c.x1, c.y1), (5.0, 2.0, 32.0, 24.0));
    }
}
