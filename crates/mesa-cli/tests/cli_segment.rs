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
        let o = mesa(&[Path::new("segment"), &img, Path::new("--out"), &out_json]);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{stderr}");
        assert!(stderr.contains(&img.display().to_string()), "{stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
}
