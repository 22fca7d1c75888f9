//! `mesa masks` on good and bad files: exit codes and messages naming the file.
//! Works with and without the `torch` feature (only non-torch commands are run).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn tmp(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("cli-masks-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn mesa(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mesa"))
        .args(args)
        .output()
        .expect("running mesa")
}

fn masks_cmd(file: &Path, extra: &[&str]) -> Output {
    let mut a: Vec<&std::ffi::OsStr> = vec!["masks".as_ref(), file.as_os_str()];
    a.extend(extra.iter().map(|s| std::ffi::OsStr::new(*s)));
    mesa(&a)
}

fn assert_bad_input(out: &Output, file: &Path) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {stderr}");
    assert!(
        stderr.contains(&file.display().to_string()),
        "stderr does not name {}: {stderr}",
        file.display()
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

fn write_png_gray(path: &Path, w: u32, h: u32, v: u8) {
    image::GrayImage::from_pixel(w, h, image::Luma([v]))
        .save_with_format(path, image::ImageFormat::Png)
        .unwrap();
}

#[test]
fn good_file_prints_a_summary_and_writes_the_overlay() {
    let d = tmp("good");
    let f = d.join("m.json");
    // Two 4x4 masks over 6x5 (h=5, w=6): counts column-major.
    std::fs::write(
        &f,
        r#"[{"segmentation": {"size": [5, 6], "counts": [6, 3, 2, 3, 16]}, "predicted_iou": 0.9},
            {"segmentation": {"size": [5, 6], "counts": [30]}},
            {"segmentation": {"size": [5, 6], "counts": [0, 30]}}]"#,
    )
    .unwrap();
    let viz = d.join("viz.png");
    let out = masks_cmd(&f, &["--viz", viz.to_str().unwrap()]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout} {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("COCO RLE JSON"), "{stdout}");
    assert!(stdout.contains("masks:       2 "), "{stdout}");
    assert!(stdout.contains("empty dropped: 1"), "{stdout}");
    assert!(stdout.contains("6x5"), "{stdout}");
    let pic = image::open(&viz).unwrap();
    assert_eq!((pic.width(), pic.height()), (6, 5));

    // Validated against an image twice the size: fine, resized.
    let img = d.join("img.png");
    write_png_gray(&img, 12, 10, 90);
    let out = masks_cmd(&f, &["--image", img.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("resized"));
}

#[test]
fn truncated_rle_exits_2_naming_the_file() {
    let d = tmp("trunc");
    let f = d.join("t.json");
    std::fs::write(
        &f,
        r#"[{"segmentation": {"size": [10, 10], "counts": "T"}}]"#,
    )
    .unwrap();
    assert_bad_input(&masks_cmd(&f, &[]), &f);
}

#[test]
fn garbled_rle_exits_2_naming_the_file() {
    let d = tmp("garbled");
    let f = d.join("g.json");
    std::fs::write(
        &f,
        r#"[{"segmentation": {"size": [10, 10], "counts": "T3 {~"}}]"#,
    )
    .unwrap();
    assert_bad_input(&masks_cmd(&f, &[]), &f);
}

#[test]
fn counts_not_summing_exits_2_naming_the_file() {
    let d = tmp("sum");
    let f = d.join("s.json");
    std::fs::write(
        &f,
        r#"[{"segmentation": {"size": [9, 10], "counts": [10, 20, 30]}}]"#,
    )
    .unwrap();
    let out = masks_cmd(&f, &[]);
    assert_bad_input(&out, &f);
    assert!(String::from_utf8_lossy(&out.stderr).contains("sum"));
}

#[test]
fn png_of_the_wrong_size_exits_2_naming_the_file() {
    let d = tmp("pngsize");
    let f = d.join("labels.png");
    write_png_gray(&f, 100, 100, 3);
    let img = d.join("img.png");
    write_png_gray(&img, 64, 48, 90);
    assert_bad_input(&masks_cmd(&f, &["--image", img.to_str().unwrap()]), &f);
}

#[test]
fn empty_file_exits_2_naming_the_file() {
    let d = tmp("empty");
    let f = d.join("e.json");
    std::fs::write(&f, b"").unwrap();
    assert_bad_input(&masks_cmd(&f, &[]), &f);
}

#[test]
fn zero_masks_exits_2_naming_the_file() {
    let d = tmp("zero");
    let f = d.join("z.json");
    std::fs::write(&f, b"[]").unwrap();
    assert_bad_input(&masks_cmd(&f, &[]), &f);
    let p = d.join("z.png");
    write_png_gray(&p, 8, 8, 0);
    assert_bad_input(&masks_cmd(&p, &[]), &p);
}

#[test]
fn unknown_format_exits_2_naming_the_file() {
    let d = tmp("unknown");
    let f = d.join("u.bin");
    std::fs::write(&f, b"GIF89a not a mask").unwrap();
    assert_bad_input(&masks_cmd(&f, &[]), &f);
    let missing = d.join("missing.json");
    assert_bad_input(&masks_cmd(&missing, &[]), &missing);
}

#[test]
fn corrupt_image_exits_2_naming_the_image() {
    let d = tmp("badimage");
    let f = d.join("m.json");
    std::fs::write(
        &f,
        r#"[{"segmentation": {"size": [2, 2], "counts": [0, 4]}}]"#,
    )
    .unwrap();
    let img = d.join("broken.png");
    std::fs::write(&img, b"\x89PNG\r\n\x1a\nbroken").unwrap();
    assert_bad_input(&masks_cmd(&f, &["--image", img.to_str().unwrap()]), &img);
}
