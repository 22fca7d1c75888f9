//! `mesa segment`: writes COCO RLE JSON that `mesa masks` reads; bad images exit 2.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn tmp(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("cli-segment-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn mesa(args: &[&Path]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mesa"))
        .args(args)
        .output()
        .expect("running mesa")
}

#[test]
fn segments_a_drawn_image_and_the_output_loads() {
    let d = tmp("good");
    let img = d.join("img.png");
    let mut buf = image::RgbImage::from_pixel(320, 240, image::Rgb([120, 120, 120]));
    for y in 40..160 {
        for x in 30..200 {
            buf.put_pixel(x, y, image::Rgb([220, 40, 40]));
        }
    }
    buf.save(&img).unwrap();
    let out_json = d.join("masks.json");
    let out_png = d.join("masks.png");
    let o = mesa(&[
        Path::new("segment"),
        Path::new("--segmenter"),
        Path::new("builtin"),
        &img,
        Path::new("--out"),
        &out_json,
        Path::new("--viz"),
        &out_png,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let pic = image::open(&out_png).unwrap();
    assert_eq!((pic.width(), pic.height()), (640, 480));
    let o = mesa(&[Path::new("masks"), &out_json, Path::new("--image"), &img]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("COCO RLE JSON"), "{stdout}");
}

#[test]
fn missing_or_corrupt_image_exits_2_naming_it() {
    let d = tmp("bad");
    let out_json = d.join("masks.json");
    let corrupt = d.join("corrupt.jpg");
    std::fs::write(&corrupt, b"\xff\xd8\xff\xe0 not really a jpeg").unwrap();
    let empty = d.join("empty.png");
    std::fs::write(&empty, b"").unwrap();
    for img in [d.join("missing.png"), corrupt, empty] {
        let o = mesa(&[
            Path::new("segment"),
            Path::new("--segmenter"),
            Path::new("builtin"),
            &img,
            Path::new("--out"),
            &out_json,
        ]);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{stderr}");
        assert!(stderr.contains(&img.display().to_string()), "{stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
}

/// `--segmenter sam` on a drawn image (a 4×4 prompt grid keeps it fast): the red rectangle comes
/// out as a mask, in the graph frame, readable by `mesa masks`; a missing weights file fails
/// (non-zero exit, no panic) naming the file and `cargo xtask setup`.
#[test]
fn sam_segments_a_drawn_image_and_names_missing_weights() {
    let d = tmp("sam");
    let img = d.join("img.png");
    let mut buf = image::RgbImage::from_pixel(320, 240, image::Rgb([120, 120, 120]));
    for y in 40..160 {
        for x in 30..200 {
            buf.put_pixel(x, y, image::Rgb([220, 40, 40]));
        }
    }
    buf.save(&img).unwrap();
    let missing = d.join("no-such-weights.safetensors");
    let o = mesa(&[
        Path::new("segment"),
        &img,
        Path::new("--segmenter"),
        Path::new("sam"),
        Path::new("--sam-weights"),
        &missing,
        Path::new("--out"),
        &d.join("x.json"),
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_ne!(o.status.code(), Some(0), "{stderr}");
    assert!(stderr.contains("no-such-weights.safetensors"), "{stderr}");
    assert!(stderr.contains("cargo xtask setup"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");

    if mesa_testkit::require_weights("weights/mobile_sam.safetensors", "MobileSAM weights")
        .is_none()
    {
        return;
    }
    let out_json = d.join("masks.json");
    let o = mesa(&[
        Path::new("segment"),
        &img,
        Path::new("--segmenter"),
        Path::new("sam"),
        Path::new("--sam-mode"),
        Path::new("exact"),
        Path::new("--sam-points-per-side"),
        Path::new("4"),
        Path::new("--out"),
        &out_json,
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("sam segments"), "{stdout}");
    let o = mesa(&[Path::new("masks"), &out_json, Path::new("--image"), &img]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The rectangle (graph frame: x 60..400, y 80..320) is one of the masks.
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out_json).unwrap()).unwrap();
    let records = v
        .as_array()
        .or_else(|| v["annotations"].as_array())
        .unwrap();
    let found = records.iter().any(|r| {
        let b: Vec<f64> = r["bbox"]
            .as_array()
            .map(|a| a.iter().filter_map(|x| x.as_f64()).collect())
            .unwrap_or_default();
        b.len() == 4
            && (b[0] - 60.0).abs() <= 4.0
            && (b[1] - 80.0).abs() <= 4.0
            && (b[2] - 340.0).abs() <= 6.0
            && (b[3] - 240.0).abs() <= 6.0
    });
    assert!(
        found,
        "no mask with the rectangle's box in {}",
        out_json.display()
    );
}
