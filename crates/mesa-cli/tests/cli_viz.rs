//! `--viz` of `mesa match` (a panel per area match under an overview) and of `mesa points` (both
//! images side by side with a line per match): the PNGs are written whole, in the layout's size,
//! with no temporary file left; a `--viz` that cannot be written is refused before any work.
#![cfg(feature = "torch")]

use std::ffi::OsStr;
use std::path::Path;
use std::process::Output;

mod common;
use common::{mesa, weights_present};

fn png_size(path: &Path) -> (u32, u32) {
    image::image_dimensions(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// `mesa <command> IMG0 IMG1 --out OUT --viz VIZ` with `extra` arguments, run to its end.
fn run(command: &str, images: [&Path; 2], out: &Path, viz: &Path, extra: &[&OsStr]) -> Output {
    mesa()
        .arg(command)
        .args(images)
        .args(extra)
        .arg("--out")
        .arg(out)
        .arg("--viz")
        .arg(viz)
        .output()
        .unwrap()
}

fn temporaries(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp"))
        .collect()
}

#[test]
fn match_viz_grows_a_row_of_panels_per_few_matches() {
    if !weights_present() {
        return;
    }
    let d = common::dir("cli_viz", "match");
    let [v0, v1, m0, m1] = common::synthetic_pair(&d);
    let (out, viz) = (d.join("m.json"), d.join("pictures/m.png"));
    let extra = [
        "--masks0".as_ref(),
        m0.as_os_str(),
        "--masks1".as_ref(),
        m1.as_os_str(),
    ];
    let fast = ["--similarity", "coverage", "--features", "shared-map"].map(OsStr::new);
    let o = run(
        "match",
        [&v0, &v1],
        &out,
        &viz,
        &[&extra[..], &fast[..]].concat(),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let n = json["matches"].as_array().unwrap().len();
    assert!(n > 0, "no matches on the synthetic pair");
    let (w, h) = png_size(&viz);
    // At least two 472-pixel panels wide; under the overview, one 209-pixel row of panels per
    // (up to four) matches.
    assert!(w >= 2 * 472, "{w}×{h}");
    let columns = ((n as f64).sqrt().ceil() as usize).clamp(1, 4);
    let rows = n.div_ceil(columns) as u32;
    assert!(h > rows * 209, "{w}×{h}, {n} matches");
    assert!(temporaries(viz.parent().unwrap()).is_empty());
}

#[test]
fn points_viz_puts_both_images_side_by_side() {
    if !weights_present() || !common::lighterglue_weights_present() {
        return;
    }
    let d = common::dir("cli_viz", "points");
    let [v0, v1, ..] = common::synthetic_pair(&d);
    let (out, viz) = (d.join("p.json"), d.join("p.png"));
    let o = run("points", [&v0, &v1], &out, &viz, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (iw, ih) = png_size(&v0);
    assert_eq!(
        png_size(&viz),
        (2 * iw + 8, ih),
        "images of one size at most 720 tall"
    );
    assert!(temporaries(&d).is_empty(), "{:?}", temporaries(&d));
}

/// A `--viz` that names a folder is the user's input (exit 2), refused before any model loads:
/// no `--out` is written either.
#[test]
fn points_viz_that_is_a_folder_is_refused_first() {
    let d = common::dir("cli_viz", "folder");
    let out = d.join("p.json");
    let missing = [d.join("missing0.png"), d.join("missing1.png")];
    let o = run("points", [&missing[0], &missing[1]], &out, &d, &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("--viz") && err.contains("folder"), "{err}");
    assert!(!out.exists());
    assert!(temporaries(&d).is_empty(), "{:?}", temporaries(&d));
}
