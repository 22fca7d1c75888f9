//! Ground-truth consistency of rendered pairs: re-projection, analytic depth, masks, files.

use mesa_core::{BoxF, Size};
use mesa_synth::gt::{self, BoxWarpParams, ViewGt};
use mesa_synth::io;
use mesa_synth::scene::{BoxObject, ObjectKind, Room, Scene};
use mesa_synth::{
    generate_pair, render_view, Camera, DepthMap, Intrinsics, Lighting, PairParams, PhotoSet,
    RenderMode, RigidTransform, Texture, Vec3, Viewpoint,
};

fn tmp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("mesa-synth-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn params(vp: Viewpoint, w: u32, h: u32) -> PairParams {
    let mut p = PairParams::new(vp);
    p.size = Size::new(w, h);
    p
}

/// A view-0 pixel's 3D point, when visible from camera 1 (checked by casting a ray in the
/// scene, independent of the depth maps), projects into view 1 onto a pixel where the
/// renderer saw the same surface.
#[test]
fn reprojection_hits_the_same_surface() {
    let mut agree = 0usize;
    let mut visible = 0usize;
    for (seed, vp) in [
        (11, Viewpoint::Small),
        (12, Viewpoint::Medium),
        (13, Viewpoint::Large),
    ] {
        let pair = generate_pair(seed, &params(vp, 320, 240)).unwrap();
        let views = pair.render(&PhotoSet::default());
        let [c0, c1] = &pair.cameras;
        let c1_centre = c1.world_from_camera.translation;
        let cam1_from_world = c1.world_from_camera.inverse();
        for y in (0..240).step_by(2) {
            for x in (0..320).step_by(2) {
                let d = views[0].depth.get(x, y) as f64;
                let p_cam0 = c0.intrinsics.backproject(x as f64 + 0.5, y as f64 + 0.5, d);
                let p_world = c0.world_from_camera.apply(p_cam0);
                let Some((u, v)) = c1.intrinsics.project(cam1_from_world.apply(p_world)) else {
                    continue;
                };
                if !(u >= 0.0 && v >= 0.0 && u < 320.0 && v < 240.0) {
                    continue;
                }
                let Some(hit) = pair.scene.cast(c1_centre, p_world - c1_centre, 1e-9) else {
                    continue;
                };
                if (hit.t - 1.0).abs() > 1e-4 {
                    continue; // occluded from camera 1
                }
                visible += 1;
                if views[1].surface_ids.get(u as u32, v as u32) == views[0].surface_ids.get(x, y) {
                    agree += 1;
                }
            }
        }
    }
    let frac = agree as f64 / visible as f64;
    eprintln!("re-projection surface agreement {frac:.4} over {visible} co-visible pixels");
    assert!(visible > 10_000, "{visible}");
    assert!(frac >= 0.99, "{frac}");
}

fn plain(seed: u32) -> Texture {
    Texture::Plain {
        base: [0.6, 0.6, 0.6],
        variation: 0.05,
        seed,
    }
}

/// Reference hit by brute force over the planes `n·p = c` of the room and one axis-aligned
/// box (independent of the renderer's slab code): `(t, surface_id)`.
fn brute_force_hit(room: Vec3, b: (Vec3, Vec3), o: Vec3, d: Vec3) -> (f64, u32) {
    let mut best = (f64::INFINITY, 0u32);
    let axes = [
        Vec3::new(1.0, 0.0, 0.0),
        Vec3::new(0.0, 1.0, 0.0),
        Vec3::new(0.0, 0.0, 1.0),
    ];
    for (a, n) in axes.iter().enumerate() {
        for side in 0..2 {
            let c = if side == 0 { 0.0 } else { room.axis(a) };
            let t = (c - n.dot(o)) / n.dot(d);
            let p = o + d * t;
            let inside = (0..3).all(|k| k == a || (p.axis(k) >= 0.0 && p.axis(k) <= room.axis(k)));
            if t > 0.0 && inside && t < best.0 {
                best = (t, (2 * a + side) as u32 + 1);
            }
            let (centre, half) = b;
            let c = centre.axis(a)
                + if side == 0 {
                    -half.axis(a)
                } else {
                    half.axis(a)
                };
            let t = (c - n.dot(o)) / n.dot(d);
            let p = o + d * t;
            let inside =
                (0..3).all(|k| k == a || (p.axis(k) - centre.axis(k)).abs() <= half.axis(k));
            if t > 0.0 && inside && t < best.0 {
                best = (t, 7 + (2 * a + side) as u32);
            }
        }
    }
    best
}

#[test]
fn depth_is_the_analytic_ray_plane_distance() {
    let room = Vec3::new(6.0, 5.0, 3.0);
    let (centre, half) = (Vec3::new(4.0, 3.2, 0.4), Vec3::new(0.4, 0.3, 0.4));
    let scene = Scene {
        room: Room {
            size: room,
            textures: std::array::from_fn(|i| plain(i as u32)),
        },
        objects: vec![BoxObject {
            kind: ObjectKind::Box,
            centre,
            half,
            yaw: 0.0,
            textures: std::array::from_fn(|i| plain(10 + i as u32)),
        }],
    };
    let size = Size::new(160, 120);
    let k = Intrinsics::from_hfov(160, 120, 70.0);
    // Straight along +x at the far wall: every pixel on it has depth 5 exactly.
    let straight = RigidTransform::look_at(
        Vec3::new(1.0, 1.0, 2.0),
        Vec3::new(6.0, 1.0, 2.0),
        Vec3::new(0.0, 0.0, 1.0),
        0.0,
    )
    .unwrap();
    let light = Lighting::neutral(Vec3::new(3.0, 2.5, 2.9));
    let cam = Camera {
        size,
        intrinsics: k,
        world_from_camera: straight,
    };
    let v = render_view(&scene, &cam, &light, &PhotoSet::default(), RenderMode::Full);
    assert_eq!(v.depth.get(80, 60), 5.0);
    assert_eq!(v.surface_ids.get(80, 60), 2); // wall x1
                                              // Tilted and rolled: compare every pixel with the brute-force plane intersection.
    let tilted = RigidTransform::look_at(
        Vec3::new(0.7, 0.9, 1.7),
        Vec3::new(4.2, 3.0, 0.3),
        Vec3::new(0.0, 0.0, 1.0),
        0.2,
    )
    .unwrap();
    let cam = Camera {
        world_from_camera: tilted,
        ..cam
    };
    let v = render_view(&scene, &cam, &light, &PhotoSet::default(), RenderMode::Full);
    let mut box_pixels = 0;
    for y in 0..120 {
        for x in 0..160 {
            let d = tilted.apply_dir(k.ray(x as f64 + 0.5, y as f64 + 0.5));
            let (t, id) = brute_force_hit(room, (centre, half), tilted.translation, d);
            let got = v.depth.get(x, y) as f64;
            assert!((got - t).abs() <= 1e-6 * t, "({x},{y}): {got} vs {t}");
            assert_eq!(v.surface_ids.get(x, y), id, "({x},{y})");
            box_pixels += (id >= 7) as usize;
        }
    }
    assert!(box_pixels > 200, "{box_pixels}");
}

#[test]
fn masks_are_exactly_the_id_pixels_and_survive_the_file() {
    let pair = generate_pair(5, &params(Viewpoint::Medium, 160, 120)).unwrap();
    let views = pair.render(&PhotoSet::default());
    let dir = tmp_dir("masks");
    let manifest = io::write_pair(&dir, &pair, &views).unwrap();
    for (i, view) in views.iter().enumerate() {
        let (objects, surfaces) = io::view_masks(&pair.scene, view);
        for (masks, ids, file, labels) in [
            (
                &objects,
                &view.object_ids,
                &manifest.views[i].object_masks,
                &manifest.views[i].object_labels,
            ),
            (
                &surfaces,
                &view.surface_ids,
                &manifest.views[i].surface_masks,
                &manifest.views[i].surface_labels,
            ),
        ] {
            // In memory: each mask == (ids == its id); together they tile the frame.
            let total: u64 = masks.entries.iter().map(|e| e.mask.pixel_count()).sum();
            assert_eq!(total as usize, 160 * 120);
            for (e, label) in masks.entries.iter().zip(labels) {
                let id = mesa_synth::masks::id_of_source(e.source_id.as_deref().unwrap()).unwrap();
                assert_eq!(id, label.id);
                let expected: Vec<bool> = ids.as_slice().iter().map(|&v| v == id).collect();
                assert_eq!(e.mask.to_full(), expected, "id {id}");
            }
            // On disk: decode the COCO RLE strings and compare again.
            let json: serde_json::Value = io::read_json(&dir.join(file)).unwrap();
            let records = json.as_array().unwrap();
            assert_eq!(records.len(), labels.len());
            for (r, label) in records.iter().zip(labels) {
                let seg = &r["segmentation"];
                let (h, w) = (
                    seg["size"][0].as_u64().unwrap() as u32,
                    seg["size"][1].as_u64().unwrap() as u32,
                );
                let rle =
                    mesa_masks::Rle::from_compressed_str(h, w, seg["counts"].as_str().unwrap())
                        .unwrap();
                let m = rle.decode().unwrap();
                let expected: Vec<bool> = ids.as_slice().iter().map(|&v| v == label.id).collect();
                assert_eq!(m.to_full(), expected, "{file} id {}", label.id);
            }
        }
        // Object masks are unions of their surfaces' masks.
        for e in &surfaces.entries {
            let sid = mesa_synth::masks::id_of_source(e.source_id.as_deref().unwrap()).unwrap();
            let oid = Scene::object_of_surface(sid);
            let om = objects
                .entries
                .iter()
                .find(|o| {
                    mesa_synth::masks::id_of_source(o.source_id.as_deref().unwrap()) == Some(oid)
                })
                .unwrap();
            assert_eq!(om.mask.intersection_count(&e.mask), e.mask.pixel_count());
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn same_seed_same_bytes() {
    let p = params(Viewpoint::Large, 160, 120);
    let write = |name: &str, seed: u64| {
        let pair = generate_pair(seed, &p).unwrap();
        let views = pair.render(&PhotoSet::default());
        let dir = tmp_dir(name);
        let m = io::write_pair(&dir, &pair, &views).unwrap();
        let bytes: Vec<(String, Vec<u8>)> = m
            .files
            .iter()
            .map(|f| (f.clone(), std::fs::read(dir.join(f)).unwrap()))
            .collect();
        let _ = std::fs::remove_dir_all(&dir);
        bytes
    };
    let a = write("det-a", 42);
    let b = write("det-b", 42);
    let c = write("det-c", 43);
    assert_eq!(a.len(), 16);
    for ((fa, ba), (fb, bb)) in a.iter().zip(&b) {
        assert_eq!(fa, fb);
        assert!(ba == bb, "{fa} differs between two runs of the same seed");
    }
    let png = |v: &[(String, Vec<u8>)]| v.iter().find(|(f, _)| f == "view0.png").unwrap().1.clone();
    assert_ne!(png(&a), png(&c), "different seeds gave the same image");
}

#[test]
fn camera_depth_and_ids_round_trip_through_files() {
    let mut p = params(Viewpoint::Small, 96, 64);
    p.lighting_change = true;
    let pair = generate_pair(9, &p).unwrap();
    let views = pair.render(&PhotoSet::default());
    let dir = tmp_dir("roundtrip");
    let m = io::write_pair(&dir, &pair, &views).unwrap();
    let cam: io::CameraFile = io::read_json(&dir.join(&m.camera)).unwrap();
    assert_eq!(cam, io::CameraFile::of(&pair));
    assert_eq!(cam.world_from_camera[0], pair.cameras[0].world_from_camera);
    assert_eq!(cam.intrinsics, pair.cameras[0].intrinsics);
    let back: mesa_synth::SyntheticPair = io::read_json(&dir.join(&m.scene)).unwrap();
    assert_eq!(back, pair);
    let m2: io::PairManifest = io::read_json(&dir.join("manifest.json")).unwrap();
    assert_eq!(m2, m);
    for (i, v) in views.iter().enumerate() {
        let d = io::read_depth_f32(&dir.join(&m.views[i].depth_f32)).unwrap();
        assert_eq!(&d, &v.depth);
        let (size, mm) = io::read_l16_png(&dir.join(&m.views[i].depth_mm_png)).unwrap();
        assert_eq!(size, v.depth.size());
        for (a, b) in mm.iter().zip(v.depth.as_slice()) {
            assert_eq!(*a, (*b as f64 * 1000.0).round() as u16);
        }
        let (_, ids) = io::read_l16_png(&dir.join(&m.views[i].surface_ids_png)).unwrap();
        assert!(ids
            .iter()
            .zip(v.surface_ids.as_slice())
            .all(|(a, b)| *a as u32 == *b));
    }
    // A truncated depth file is an error naming the file.
    let bad = dir.join("bad.f32");
    std::fs::write(&bad, b"MESADEP1\x02\0\0\0\x02\0\0\0abc").unwrap();
    let e = io::read_depth_f32(&bad).unwrap_err().to_string();
    assert!(e.contains("bad.f32"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn textures_look_the_same_from_both_views() {
    let pair = generate_pair(21, &params(Viewpoint::Small, 320, 240)).unwrap();
    let views = pair.render(&PhotoSet::default());
    let cam1_from_cam0 = pair.cam1_from_cam0();
    let src = ViewGt {
        intrinsics: &pair.cameras[0].intrinsics,
        depth: &views[0].depth,
    };
    let dst = ViewGt {
        intrinsics: &pair.cameras[1].intrinsics,
        depth: &views[1].depth,
    };
    let (mut same, mut shuffled) = (Vec::new(), Vec::new());
    for y in (0..240).step_by(3) {
        for x in (0..320).step_by(3) {
            if let Some((_, (qx, qy))) =
                gt::warp_pixel_consistent(x, y, &src, &dst, &cam1_from_cam0, 0.01)
            {
                let a = views[0].colour.get(x, y).unwrap();
                let b = views[1].colour.get(qx, qy).unwrap();
                let c = views[1]
                    .colour
                    .get((qx + 37) % 320, (qy + 23) % 240)
                    .unwrap();
                let diff = |p: [u8; 3], q: [u8; 3]| {
                    (0..3)
                        .map(|i| (p[i] as i32 - q[i] as i32).abs())
                        .sum::<i32>()
                };
                same.push(diff(a, b));
                shuffled.push(diff(a, c));
            }
        }
    }
    same.sort_unstable();
    shuffled.sort_unstable();
    let (m_same, m_shuf) = (same[same.len() / 2], shuffled[shuffled.len() / 2]);
    eprintln!("median colour difference: corresponding {m_same}, shuffled {m_shuf}");
    assert!(m_same * 3 < m_shuf, "{m_same} vs {m_shuf}");
}

fn plane_views(z1: f32) -> (Intrinsics, DepthMap, DepthMap) {
    let k = Intrinsics::from_hfov(320, 240, 60.0);
    let size = Size::new(320, 240);
    let d0 = DepthMap::from_raw(size, vec![2.0; size.area()]).unwrap();
    let d1 = DepthMap::from_raw(size, vec![z1; size.area()]).unwrap();
    (k, d0, d1)
}

#[test]
fn box_warp_on_a_fronto_parallel_plane() {
    let (k, d0, d1) = plane_views(2.0);
    let src = ViewGt {
        intrinsics: &k,
        depth: &d0,
    };
    let dst = ViewGt {
        intrinsics: &k,
        depth: &d1,
    };
    let params = BoxWarpParams::default();
    // Same camera: the box maps onto the pixels sampled (every 2nd from its corner).
    let b = BoxF::new(100.0, 50.0, 200.0, 150.0);
    let w = gt::warp_box(&b, &src, &dst, &RigidTransform::IDENTITY, &params).unwrap();
    assert_eq!(w.box_in_dst, BoxF::new(100.0, 50.0, 199.0, 149.0));
    assert_eq!((w.samples, w.survivors), (2500, 2500));
    // Camera 1 moved 0.5 m to the right: points move left by f·0.5/2 pixels.
    let world_from_cam1 = RigidTransform::new(mesa_synth::Mat3::IDENTITY, Vec3::new(0.5, 0.0, 0.0));
    let cam1_from_cam0 = gt::relative_pose(&RigidTransform::IDENTITY, &world_from_cam1);
    let shift = k.fx * 0.25;
    let w = gt::warp_box(&b, &src, &dst, &cam1_from_cam0, &params).unwrap();
    assert!(
        (w.box_in_dst.x0 as f64 - (100.5 - shift).floor()).abs() <= 1.0,
        "{:?}",
        w.box_in_dst
    );
    assert_eq!((w.box_in_dst.y0, w.box_in_dst.y1), (50.0, 149.0));
    // Partly outside view 1: fewer survivors, box clipped at the border.
    let far = BoxF::new(20.0, 0.0, 120.0, 40.0);
    let w = gt::warp_box(&far, &src, &dst, &cam1_from_cam0, &params).unwrap();
    assert!(w.survivors < w.samples && w.box_in_dst.x0 <= 2.0, "{w:?}");
    // Occluded in view 1 (the destination sees something at 1 m): no warp.
    let (_, _, d_near) = plane_views(1.0);
    let occluded = ViewGt {
        intrinsics: &k,
        depth: &d_near,
    };
    assert!(gt::warp_box(&b, &src, &occluded, &cam1_from_cam0, &params).is_none());
    // Below 20 % relative depth error still counts; at 25 % it does not.
    let (_, _, d_close) = plane_views(1.7);
    let close = ViewGt {
        intrinsics: &k,
        depth: &d_close,
    };
    assert!(gt::warp_box(&b, &src, &close, &RigidTransform::IDENTITY, &params).is_some());
    let (_, _, d_off) = plane_views(1.5);
    let off = ViewGt {
        intrinsics: &k,
        depth: &d_off,
    };
    assert!(gt::warp_box(&b, &src, &off, &RigidTransform::IDENTITY, &params).is_none());
    // Too few samples: a 6×6 box has 9 grid samples < 10.
    let tiny = BoxF::new(10.0, 10.0, 16.0, 16.0);
    assert!(gt::warp_box(&tiny, &src, &dst, &RigidTransform::IDENTITY, &params).is_none());
}

#[test]
fn pair_check_on_generated_pairs() {
    for seed in [1, 2] {
        let pair = generate_pair(seed, &params(Viewpoint::Medium, 320, 240)).unwrap();
        let views = pair.render(&PhotoSet::default());
        let c = gt::check_pair(&pair.cameras, &views, 2, 0.01);
        eprintln!("seed {seed}: {c:?}");
        assert!(c.covisible_fraction > 0.2);
        assert!(
            c.object_id_agreement >= 0.99 && c.surface_id_agreement >= 0.98,
            "{c:?}"
        );
    }
}

mod props {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn warp_point_round_trips(x in 0.0f64..640.0, y in 0.0f64..480.0, z in 0.3f64..10.0,
                                  ax in -1.0f64..1.0, ay in -1.0f64..1.0, ang in -0.5f64..0.5,
                                  tx in -0.5f64..0.5, ty in -0.5f64..0.5, tz in -0.5f64..0.5) {
            let k0 = Intrinsics::from_hfov(640, 480, 60.0);
            let k1 = Intrinsics::from_hfov(640, 480, 75.0);
            let w0 = RigidTransform::new(mesa_synth::Mat3::IDENTITY, Vec3::new(1.0, 2.0, 1.5));
            let w1 = RigidTransform::new(
                mesa_synth::Mat3::from_axis_angle(Vec3::new(ax, ay, 1.0), ang),
                Vec3::new(1.0 + tx, 2.0 + ty, 1.5 + tz),
            );
            let c1_from_c0 = gt::relative_pose(&w0, &w1);
            // The relative pose maps camera-0 coordinates of a world point to camera-1 ones.
            let p_world = w0.apply(k0.backproject(x, y, z));
            let via = c1_from_c0.apply(k0.backproject(x, y, z));
            prop_assert!((via - w1.inverse().apply(p_world)).norm() < 1e-9);
            if let Some(w) = gt::warp_point(x, y, z, &k0, &k1, &c1_from_c0) {
                let back = gt::warp_point(w.x, w.y, w.z, &k1, &k0, &c1_from_c0.inverse()).unwrap();
                prop_assert!((back.x - x).abs() < 1e-6 && (back.y - y).abs() < 1e-6 && (back.z - z).abs() < 1e-9);
            }
        }
    }
}
