//! View 1's photometric changes: the blur option (and that the default outputs did not move).

use mesa_synth::{
    blur_colour, generate_pair, PairParams, PhotoSet, RenderedView, Size, Texture, Viewpoint,
};

/// FNV-1a, 64 bit (stable across Rust releases, unlike `DefaultHasher`).
fn fnv1a(bytes: &[u8], mut h: u64) -> u64 {
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// Hash of both views' colour, depth and surface ids, and of the pair's JSON (`scene.json`).
fn pair_hash(seed: u64, params: &PairParams, photos: &PhotoSet) -> u64 {
    let pair = generate_pair(seed, params).expect("pair");
    let views = pair.render(photos);
    let mut h = FNV_OFFSET;
    for v in &views {
        h = fnv1a(v.colour.as_raw(), h);
        for d in v.depth.as_slice() {
            h = fnv1a(&d.to_le_bytes(), h);
        }
        for i in v.surface_ids.as_slice() {
            h = fnv1a(&i.to_le_bytes(), h);
        }
    }
    fnv1a(serde_json::to_string(&pair).expect("json").as_bytes(), h)
}

fn small(vp: Viewpoint) -> PairParams {
    let mut p = PairParams::new(vp);
    p.size = Size::new(160, 120);
    p
}

/// Two small generated "photos" (gradients with a checker).
fn test_photos() -> PhotoSet {
    let photos = (0..2u32)
        .map(|k| {
            let (w, h) = (64u32, 48u32);
            let mut raw = Vec::with_capacity((3 * w * h) as usize);
            for y in 0..h {
                for x in 0..w {
                    raw.extend([
                        (x * 4 + k * 40) as u8,
                        (y * 5) as u8,
                        (((x / 8 + y / 8 + k) % 2) * 200 + 20) as u8,
                    ]);
                }
            }
            std::sync::Arc::new(mesa_core::RgbImage::from_raw(w, h, raw).expect("photo"))
        })
        .collect();
    PhotoSet { photos }
}

/// The hashes were taken from the renderer before the blur option existed: with the blur off
/// (the default) colour, depth, ids and the pair's JSON are byte for byte what they were.
#[test]
fn default_outputs_are_byte_identical_to_before_the_blur_option() {
    let none = PhotoSet::default();
    let mut lit = small(Viewpoint::Small);
    lit.lighting_change = true;
    let cases: [(u64, PairParams, u64); 4] = [
        (5, small(Viewpoint::Medium), 0x368b_db51_ab02_c8ad),
        (6, lit, 0x798c_291e_f5e1_6294),
        (7, small(Viewpoint::Large), 0xd996_ce85_a66b_eb9e),
        (3, PairParams::default(), 0xd587_e758_4bcc_2423),
    ];
    for (seed, params, want) in cases {
        assert_eq!(
            pair_hash(seed, &params, &none),
            want,
            "seed {seed} {:?}",
            params.viewpoint
        );
    }
    let photos = test_photos();
    let mut p = small(Viewpoint::Medium);
    p.photo_count = photos.photos.len();
    let pair = generate_pair(2, &p).expect("pair");
    let uses_photo = pair
        .scene
        .objects
        .iter()
        .flat_map(|o| o.textures.iter())
        .any(|t| matches!(t, Texture::Photo { .. }));
    assert!(
        uses_photo,
        "the photo case should texture something with a photo"
    );
    assert_eq!(pair_hash(2, &p, &photos), 0x6cc8_4101_4aba_311e);
}

/// Sum of squared horizontal differences (a sharpness measure).
fn gradient_energy(v: &RenderedView) -> f64 {
    let img = &v.colour;
    let raw = img.as_raw();
    let w = img.width() as usize;
    let mut e = 0.0;
    for y in 0..img.height() as usize {
        for x in 1..w {
            for c in 0..3 {
                let a = raw[3 * (y * w + x) + c] as f64;
                let b = raw[3 * (y * w + x - 1) + c] as f64;
                e += (a - b) * (a - b);
            }
        }
    }
    e
}

#[test]
fn blur_changes_only_view_1_colour() {
    let plain = small(Viewpoint::Wide);
    let mut blurred = plain.clone();
    blurred.blur_sigma_px = (1.0, 1.5);
    for seed in [2u64, 3] {
        let a = generate_pair(seed, &plain).expect("pair");
        let b = generate_pair(seed, &blurred).expect("pair");
        // Same scene, cameras, lighting: the blur is drawn from its own RNG stream.
        assert_eq!(a.scene, b.scene);
        assert_eq!(a.cameras, b.cameras);
        assert_eq!(a.lighting, b.lighting);
        assert_eq!(a.blur_sigma_px, 0.0);
        assert!(
            (1.0..=1.5).contains(&b.blur_sigma_px),
            "{}",
            b.blur_sigma_px
        );
        let (va, vb) = (
            a.render(&PhotoSet::default()),
            b.render(&PhotoSet::default()),
        );
        assert_eq!(va[0], vb[0], "view 0 must not change");
        assert_eq!(va[1].depth, vb[1].depth);
        assert_eq!(va[1].surface_ids, vb[1].surface_ids);
        assert_eq!(va[1].object_ids, vb[1].object_ids);
        assert_ne!(va[1].colour, vb[1].colour);
        let (ea, eb) = (gradient_energy(&va[1]), gradient_energy(&vb[1]));
        assert!(eb < 0.8 * ea, "blur should smooth view 1: {eb} vs {ea}");
    }
}

#[test]
fn blur_sigma_is_deterministic_and_spans_its_range() {
    let mut p = small(Viewpoint::Medium);
    p.blur_sigma_px = (0.0, 1.5);
    let sigmas: Vec<f64> = (0..8)
        .map(|seed| generate_pair(seed, &p).expect("pair").blur_sigma_px)
        .collect();
    let again: Vec<f64> = (0..8)
        .map(|seed| generate_pair(seed, &p).expect("pair").blur_sigma_px)
        .collect();
    assert_eq!(sigmas, again);
    assert!(sigmas.iter().all(|s| (0.0..=1.5).contains(s)), "{sigmas:?}");
    let (lo, hi) = sigmas
        .iter()
        .fold((f64::MAX, f64::MIN), |(l, h), &s| (l.min(s), h.max(s)));
    assert!(hi - lo > 0.3, "sigmas should vary across seeds: {sigmas:?}");
}

#[test]
fn blur_sigma_survives_scene_json_and_is_absent_by_default() {
    let plain = generate_pair(4, &small(Viewpoint::Medium)).expect("pair");
    let text = serde_json::to_string(&plain).expect("json");
    assert!(
        !text.contains("blur_sigma_px"),
        "default JSON must stay as before"
    );
    let back: mesa_synth::SyntheticPair = serde_json::from_str(&text).expect("parse");
    assert_eq!(back, plain);
    let mut p = small(Viewpoint::Medium);
    p.blur_sigma_px = (0.5, 1.0);
    let blurred = generate_pair(4, &p).expect("pair");
    let text = serde_json::to_string(&blurred).expect("json");
    let back: mesa_synth::SyntheticPair = serde_json::from_str(&text).expect("parse");
    assert_eq!(back, blurred);
    assert!(back.blur_sigma_px >= 0.5);
}

#[test]
fn blur_colour_keeps_flat_images_and_spreads_a_dot() {
    let flat = mesa_core::RgbImage::from_raw(9, 7, vec![77u8; 3 * 63]).expect("image");
    assert_eq!(blur_colour(&flat, 2.0), flat);
    let mut raw = vec![0u8; 3 * 81];
    raw[3 * 40..3 * 40 + 3].copy_from_slice(&[255, 255, 255]);
    let dot = mesa_core::RgbImage::from_raw(9, 9, raw).expect("image");
    assert_eq!(blur_colour(&dot, 0.0), dot);
    let b = blur_colour(&dot, 1.0);
    let at = |x: usize, y: usize| b.as_raw()[3 * (y * 9 + x)];
    assert!(at(4, 4) < 255 && at(4, 4) > at(5, 4) && at(5, 4) > 0);
    assert_eq!(at(5, 4), at(3, 4));
    assert_eq!(at(4, 5), at(4, 3));
}
