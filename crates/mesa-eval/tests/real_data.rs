//! Loader tests on the real sets under `$MESA_DATA_DIR` (skipped loudly when unset).

#![allow(clippy::neg_cmp_op_on_partial_ord)]
use mesa_eval::area::aor;
use mesa_eval::datasets::{load_homography_set, GtSpec, RgbdSequence, ScanNetScene};
use mesa_eval::{GtGeometry, Intrinsics};

fn gray(path: &std::path::Path) -> image::GrayImage {
    image::open(path).unwrap().to_luma8()
}

fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

/// Grey values at image-0 grid points and at their GT warps in image 1.
fn photometric_agreement(
    gt: &dyn GtGeometry,
    g0: &image::GrayImage,
    g1: &image::GrayImage,
) -> (f64, usize) {
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for j in (10..g0.height() - 10).step_by(7) {
        for i in (10..g0.width() - 10).step_by(7) {
            let (x, y) = (i as f64 + 0.5, j as f64 + 0.5);
            if let Some((u, v)) = gt.warp_0to1(x, y) {
                a.push(g0.get_pixel(i, j)[0] as f64);
                b.push(g1.get_pixel(u.floor() as u32, v.floor() as u32)[0] as f64);
            }
        }
    }
    (correlation(&a, &b), a.len())
}

#[test]
fn oxford_homographies_map_content_onto_content() {
    let Some(root) = mesa_testkit::require_data_dir() else {
        return;
    };
    for set in ["oxford-boat", "oxford-graf"] {
        let pairs = load_homography_set(&root.join(set)).unwrap();
        assert_eq!(pairs.len(), 1, "{set}");
        let p = &pairs[0];
        assert!(matches!(p.gt, GtSpec::Homography { .. }));
        let gt = p.load_gt().unwrap().unwrap();
        let (s0, s1) = p.image_sizes().unwrap();
        // the centre of image 0 lands inside image 1 and round-trips
        let (cx, cy) = (s0.width as f64 / 2.0, s0.height as f64 / 2.0);
        let (u, v) = gt.warp_0to1(cx, cy).expect("centre maps inside image 1");
        let (x, y) = gt.warp_1to0(u, v).unwrap();
        assert!((x - cx).abs() < 1e-6 && (y - cy).abs() < 1e-6);
        assert!(u >= 0.0 && u < s1.width as f64 && v >= 0.0 && v < s1.height as f64);
        // the GT warp aligns image content: grey values correlate strongly, and far better
        // than with the homography applied in the wrong direction
        let (g0, g1) = (gray(&p.image0), gray(&p.image1));
        let (c, n) = photometric_agreement(gt.as_ref(), &g0, &g1);
        let GtSpec::Homography {
            image1_from_image0_pixel_centre: h,
        } = p.gt
        else {
            unreachable!()
        };
        let wrong =
            mesa_eval::Homography::from_pixel_centre_convention(h.inverse().unwrap(), s0, s1)
                .unwrap();
        let (cw, _) = photometric_agreement(&wrong, &g0, &g1);
        eprintln!(
            "{set}: grey correlation under GT {c:.3} over {n} points, wrong direction {cw:.3}"
        );
        assert!(n > 1000 && c > 0.6 && c > cw + 0.3, "{set}: {c} vs {cw}");
        // a box and its GT image have AOR ≈ 1
        let b0 = mesa_core::BoxF::new(300.0, 250.0, 400.0, 330.0);
        let w = mesa_eval::area::warp_box(gt.as_ref(), &b0, mesa_eval::area::Direction::ZeroToOne)
            .unwrap();
        // the warped box contains the warp of box0 entirely (r01 = 1); r10 < 1 under rotation
        let r = aor(gt.as_ref(), &b0, &w);
        assert!(r.r01 > 0.999 && !r.failed, "{set}: {r:?}");
    }
}

#[test]
fn rgbd_kinect_depth_warp_is_consistent() {
    let Some(root) = mesa_testkit::require_data_dir() else {
        return;
    };
    let k = Intrinsics::new(518.0, 519.0, 325.5, 253.5);
    let seq = RgbdSequence::open(&root.join("rgbd-kinect"), Some(k), 0.001).unwrap();
    assert_eq!(seq.len(), 5);
    let pair = seq.pair(1, 2).unwrap();
    let gt = pair.load_gt().unwrap().unwrap();
    let mesa_eval::datasets::GtSpec::Depth { depth0, .. } = &pair.gt else {
        panic!("depth GT expected")
    };
    let d0 = mesa_eval::DepthMap::load(depth0, 0.001).unwrap();
    let survivors = |g: &dyn GtGeometry| {
        let (mut with_depth, mut ok) = (0, 0);
        for j in (0..480).step_by(8) {
            for i in (0..640).step_by(8) {
                if d0.get(i, j).is_none() {
                    continue;
                }
                with_depth += 1;
                if g.warp_0to1(i as f64 + 0.5, j as f64 + 0.5).is_some() {
                    ok += 1;
                }
            }
        }
        ok as f64 / with_depth as f64
    };
    // Denominator: samples that land inside frame 2 on a pixel with depth (tolerance ∞);
    // frames 1→2 overlap by about half, so the raw survivor fraction is not the measure.
    let depth1 = match &pair.gt {
        GtSpec::Depth { depth1, .. } => depth1.clone(),
        _ => unreachable!(),
    };
    let d1 = mesa_eval::DepthMap::load(&depth1, 0.001).unwrap();
    let size = mesa_core::Size::new(640, 480);
    let make = |t: mesa_eval::RigidTransform, tol: f64| {
        let mut g = mesa_eval::DepthPose::new(d0.clone(), d1.clone(), k, k, size, size, t).unwrap();
        g.depth_consistency = tol;
        g
    };
    let t = pair.cam1_from_cam0.unwrap();
    let frac = survivors(gt.as_ref()) / survivors(&make(t, f64::INFINITY));
    // negative control: the inverse relative pose (a frame-convention mistake) must do far worse
    let frac_wrong =
        survivors(&make(t.inverse(), 0.2)) / survivors(&make(t.inverse(), f64::INFINITY));
    eprintln!(
        "rgbd-kinect 1→2: depth-consistent fraction of in-image samples {:.1}% (inverse pose {:.1}%)",
        frac * 100.0,
        frac_wrong * 100.0
    );
    assert!(frac > 0.85 && frac_wrong < 0.5, "{frac} {frac_wrong}");
    // photometric check too
    let (c, n) = photometric_agreement(gt.as_ref(), &gray(&pair.image0), &gray(&pair.image1));
    eprintln!("rgbd-kinect 1→2: grey correlation {c:.3} over {n} points");
    assert!(c > 0.6, "{c}");
}

#[test]
fn scannet_scene_loads_poses_without_depth() {
    let Some(root) = mesa_testkit::require_data_dir() else {
        return;
    };
    let scene = ScanNetScene::open(&root.join("scannet-scene0002")).unwrap();
    assert_eq!(scene.frame_ids().unwrap().len(), 16);
    assert!((scene.intrinsics.fx - 1161.745972).abs() < 1e-6);
    let p = scene.pair(0, 1).unwrap();
    assert_eq!(p.gt, GtSpec::None, "no depth in this set");
    let t = p.cam1_from_cam0.unwrap();
    let rtr = t.rotation.transpose().mul(&t.rotation);
    assert!((rtr.trace() - 3.0).abs() < 1e-4);
    assert!(p.load_gt().unwrap().is_none());
    let (s0, _) = p.image_sizes().unwrap();
    assert_eq!((s0.width, s0.height), (1296, 968));
}
