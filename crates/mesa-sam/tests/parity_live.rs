//! Parity with the reference Python code run live on a real image: `$MESA_DATA_DIR/eth3d-pair`
//! (739×458), through `tools/sam_reference.py` (needs the project venv and the oracle of
//! `cargo xtask setup`; skipped loudly otherwise). The automatic generator is compared on an
//! 8×8 grid (the reference needs ~0.3 s per point on two CPU threads).

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use mesa_core::RgbImage;
use mesa_sam::{AmgOptions, AutomaticMaskGenerator, MobileSam, ResizeMode};
use tch::Device;

fn load_rgb(path: &Path) -> RgbImage {
    mesa_image::load_rgb(path).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn live_python_parity() {
    let Some(dir) = mesa_testkit::require_data("eth3d-pair") else {
        return;
    };
    let Some(img_path) = mesa_testkit::require_file(
        dir.join("4119.965344.png"),
        "eth3d-pair image 4119.965344.png",
        "use the full eth3d-pair set",
    ) else {
        return;
    };
    let root = mesa_testkit::project_root();
    let Some(python) = mesa_testkit::require_python_modules(&["numpy", "torch", "PIL"]) else {
        return;
    };
    if mesa_testkit::require_weights(".mesa/oracles.ready", "oracle setup stamp").is_none()
        || mesa_testkit::require_weights(".mesa/oracles/mobile_sam", "MobileSAM reference code")
            .is_none()
    {
        return;
    }
    let Some(sam) = common::sam_or_skip() else {
        return;
    };
    let tmp = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("sam_live");
    std::fs::create_dir_all(&tmp).unwrap();
    let out = tmp.join("eth3d_4119.safetensors");
    let status = Command::new(&python)
        .arg(root.join("tools/sam_reference.py"))
        .args(["--image", img_path.to_str().unwrap()])
        .args(["--out", out.to_str().unwrap()])
        .args(["--points-per-side", "8", "--no-low-res", "--threads", "2"])
        .status()
        .expect("run tools/sam_reference.py");
    assert!(status.success(), "tools/sam_reference.py failed");
    let v = common::read_tensors(&out);
    let img = load_rgb(&img_path);
    assert_eq!(common::image_of(&v), img, "the script read another image");

    let emb = sam.encode(&img).unwrap();
    let want = &v["embedding"];
    let err = common::max_abs(&emb.embedding, want);
    eprintln!(
        "embedding (PIL-exact resize): max abs diff {err:.3e} (max |ref| {:.3})",
        want.abs().max().double_value(&[])
    );
    assert!(err <= 1e-4, "embedding differs by {err}");
    // The effect of resizing with libtorch instead of PIL (reported, not asserted).
    let torch_resize = MobileSam::load(None, Device::Cpu)
        .unwrap()
        .with_resize(ResizeMode::Torch);
    let emb_t = torch_resize.encode(&img).unwrap();
    eprintln!(
        "embedding (libtorch antialiased resize): max abs diff {:.3e}",
        common::max_abs(&emb_t.embedding, want)
    );

    let worst = common::compare_prompts(&sam, &emb, &v, 0.99, 2e-3);
    eprintln!("worst mask IoU over prompts: {worst:.4}");

    let opts = AmgOptions {
        points_per_side: 8,
        ..AmgOptions::exact()
    };
    let got = AutomaticMaskGenerator::new(&sam, opts)
        .generate(&img)
        .unwrap();
    common::compare_amg(&got, &v, 0.95);
}

/// The exact mode against a reference file made beforehand (the reference needs ~6 min per
/// image for the 32×32 grid on two cores):
/// `MESA_SAM_REFERENCE=ref.safetensors [MESA_SAM_REFERENCE_IMAGE=image.jpg]`, the file
/// written by `tools/sam_reference.py --image IMAGE --out ref.safetensors --embed-channels 8
/// --no-low-res --points-per-side 32`. At least 95 % of the reference's masks must be matched
/// one-to-one at IoU ≥ 0.9. With `MESA_SAM_REFERENCE_IMAGE` the image is decoded here
/// (mesa-image) and must equal the reference's pixels. Skipped loudly without the variable.
#[test]
fn exact_mode_matches_a_reference_file() {
    let Some(path) = std::env::var_os("MESA_SAM_REFERENCE") else {
        eprintln!("SKIPPED: set MESA_SAM_REFERENCE to a 32x32-grid file of tools/sam_reference.py");
        return;
    };
    let Some(sam) = common::sam_or_skip() else {
        return;
    };
    let v = common::read_tensors(Path::new(&path));
    let img = common::image_of(&v);
    if let Some(p) = std::env::var_os("MESA_SAM_REFERENCE_IMAGE") {
        assert_eq!(
            load_rgb(Path::new(&p)),
            img,
            "mesa-image decodes other pixels"
        );
    }
    let got = AutomaticMaskGenerator::new(&sam, AmgOptions::exact())
        .generate(&img)
        .unwrap();
    let ious = common::match_masks(&common::our_amg(&got), &common::reference_amg(&v));
    let matched = ious.iter().filter(|&&i| i >= 0.9).count();
    eprintln!(
        "{}x{}: ours {} masks, reference {}; matched at IoU >= 0.9: {matched}",
        img.width(),
        img.height(),
        got.len(),
        ious.len()
    );
    assert!(
        matched as f64 >= 0.95 * ious.len() as f64,
        "only {matched} of {} reference masks matched",
        ious.len()
    );
}
