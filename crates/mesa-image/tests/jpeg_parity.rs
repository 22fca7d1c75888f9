//! JPEG pixels against the field's Python decoders: every decoded byte must equal what PIL
//! (`Image.open(p).convert("RGB")`) and OpenCV (`cv2.imread`, BGR → RGB) give for the same
//! file. The files are made here with every layout that matters for a decoder (chroma
//! subsampling 4:4:4 / 4:2:2 / 4:2:0, baseline and progressive, greyscale, odd sizes that end
//! inside an MCU); with `MESA_DATA_DIR` set, real ScanNet JPEGs are checked too.
//!
//! The oracles run in the project's venv (`cargo xtask setup` installs pillow and
//! opencv-python-headless there); without it the test says SKIPPED and checks nothing (and
//! fails under `MESA_REQUIRE_ASSETS=1`).

use std::path::{Path, PathBuf};
use std::process::Command;

/// The project venv's Python with the JPEG oracles (PIL, OpenCV), or None after a loud skip
/// (a failure under `MESA_REQUIRE_ASSETS=1`).
fn oracle_python() -> Option<PathBuf> {
    mesa_testkit::require_python_modules(&["numpy", "PIL", "cv2"])
}

fn temp_dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("mesa-image-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A picture with edges, gradients and noise in every channel.
fn picture(w: usize, h: usize) -> Vec<u8> {
    let mut s = 0x9E37_79B9_7F4A_7C15u64;
    let mut out = Vec::with_capacity(3 * w * h);
    for y in 0..h {
        for x in 0..w {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            let n = (s % 41) as usize;
            let disc = ((x as i64 - w as i64 / 2).pow(2) + (y as i64 - h as i64 / 3).pow(2))
                < (w as i64 / 4).pow(2);
            let r = if disc { 220 } else { x * 255 / w.max(1) };
            let g = (y * 255 / h.max(1) + n) % 256;
            let b = ((x / 8 + y / 8) % 2) * 180 + n;
            out.extend_from_slice(&[r as u8, g as u8, b.min(255) as u8]);
        }
    }
    out
}

struct Variant {
    name: &'static str,
    size: (usize, usize),
    sampling: (u8, u8),
    progressive: bool,
    grey: bool,
}

fn encode(v: &Variant) -> Vec<u8> {
    let (w, h) = v.size;
    let rgb = picture(w, h);
    let (space, pixels) = if v.grey {
        let g: Vec<u8> = rgb.chunks_exact(3).map(|p| p[1]).collect();
        (mozjpeg::ColorSpace::JCS_GRAYSCALE, g)
    } else {
        (mozjpeg::ColorSpace::JCS_RGB, rgb)
    };
    let mut c = mozjpeg::Compress::new(space);
    c.set_size(w, h);
    c.set_quality(88.0);
    if !v.grey {
        c.set_chroma_sampling_pixel_sizes(v.sampling, v.sampling);
    }
    if v.progressive {
        c.set_progressive_mode();
    } else {
        c.set_fastest_defaults();
    }
    let mut started = c.start_compress(Vec::new()).unwrap();
    started.write_scanlines(&pixels).unwrap();
    started.finish().unwrap()
}

/// PIL's and OpenCV's RGB bytes of each file, written next to it as `<file>.pil` / `.cv2`.
fn oracle(python: &Path, files: &[PathBuf]) {
    let code = r#"
import sys
import numpy as np
from PIL import Image
import cv2
for p in sys.argv[1:]:
    a = np.asarray(Image.open(p).convert("RGB"), dtype=np.uint8)
    open(p + ".pil", "wb").write(a.tobytes())
    b = cv2.imread(p, cv2.IMREAD_COLOR)
    open(p + ".cv2", "wb").write(np.ascontiguousarray(b[:, :, ::-1]).tobytes())
"#;
    let out = Command::new(python)
        .arg("-c")
        .arg(code)
        .args(files)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "oracle failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn check_against_oracles(files: &[PathBuf]) {
    for f in files {
        let ours = mesa_image::load_rgb(f).unwrap_or_else(|e| panic!("{e}"));
        for ext in ["pil", "cv2"] {
            let theirs = std::fs::read(format!("{}.{ext}", f.display())).unwrap();
            assert_eq!(
                ours.as_raw().len(),
                theirs.len(),
                "{}: size differs from {ext}",
                f.display()
            );
            let differing = ours
                .as_raw()
                .iter()
                .zip(&theirs)
                .filter(|(a, b)| a != b)
                .count();
            assert_eq!(
                differing,
                0,
                "{}: {differing} of {} bytes differ from {ext}",
                f.display(),
                theirs.len()
            );
        }
    }
}

#[test]
fn synthetic_jpegs_decode_like_pil_and_opencv() {
    let Some(python) = oracle_python() else {
        return;
    };
    let variants = [
        Variant {
            name: "444",
            size: (96, 64),
            sampling: (1, 1),
            progressive: false,
            grey: false,
        },
        Variant {
            name: "422",
            size: (101, 67),
            sampling: (2, 1),
            progressive: false,
            grey: false,
        },
        Variant {
            name: "420",
            size: (131, 77),
            sampling: (2, 2),
            progressive: false,
            grey: false,
        },
        Variant {
            name: "420-prog",
            size: (640, 480),
            sampling: (2, 2),
            progressive: true,
            grey: false,
        },
        Variant {
            name: "grey",
            size: (57, 33),
            sampling: (1, 1),
            progressive: false,
            grey: true,
        },
    ];
    let d = temp_dir("jpeg-parity");
    let files: Vec<PathBuf> = variants
        .iter()
        .map(|v| {
            let p = d.join(format!("{}.jpg", v.name));
            std::fs::write(&p, encode(v)).unwrap();
            p
        })
        .collect();
    oracle(&python, &files);
    check_against_oracles(&files);
}

#[test]
fn real_scannet_jpegs_decode_like_pil_and_opencv() {
    let Some(dir) = mesa_testkit::require_data("scannet-wide") else {
        return;
    };
    let Some(python) = oracle_python() else {
        return;
    };
    let mut jpegs: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "jpg"))
        .collect();
    jpegs.sort();
    jpegs.truncate(3);
    assert!(!jpegs.is_empty(), "no JPEG in {}", dir.display());
    // The data folder is read-only: copy the files so the oracle's outputs go to our folder.
    let d = temp_dir("jpeg-parity-real");
    let files: Vec<PathBuf> = jpegs
        .iter()
        .map(|p| {
            let to = d.join(p.file_name().unwrap());
            std::fs::copy(p, &to).unwrap();
            to
        })
        .collect();
    oracle(&python, &files);
    check_against_oracles(&files);
}
