//! Issue #18 (reliability), bad user input: each case is input → exit code → message substring.
//! Model cards that used to panic (exit 101), sizes that used to abort the allocator (exit 134),
//! pipeline configurations validated late or not at all, nonsense values accepted silently,
//! `--out` checked only after the work, relative paths in match files, `--out-dir` on a file.

use std::path::{Path, PathBuf};
use std::process::Output;

mod common;
use common::mesa;
#[cfg(feature = "torch")]
use common::{synthetic_pair, weights_present};

fn dir(name: &str) -> PathBuf {
    common::dir("faults_inputs", name)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Exit code 2 and every needle in stderr (and no panic, no C++ stack).
#[track_caller]
fn assert_refused(o: &Output, needles: &[&str]) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "exit code; stderr: {err}");
    for n in needles {
        assert!(err.contains(n), "{n:?} missing from stderr: {err}");
    }
    assert!(!err.contains("panicked"), "panic: {err}");
    assert!(!err.contains("frame #"), "C++ stack in the message: {err}");
}

/// Two 640×480 PNGs and a `mesa match` output (one area match) recording them as `a.png` and
/// `b.png`, relative to `d`.
fn crop_setup(d: &Path) -> PathBuf {
    for (name, v) in [("a.png", 90u8), ("b.png", 120)] {
        image::RgbImage::from_pixel(640, 480, image::Rgb([v, v, v]))
            .save(d.join(name))
            .unwrap();
    }
    let matches = serde_json::json!({
        "format": "mesa-matches/1",
        "similarity": "learned",
        "image0": {"path": "a.png", "width": 640, "height": 480},
        "image1": {"path": "b.png", "width": 640, "height": 480},
        "matches": [{"box0": [100.0, 100.0, 200.0, 200.0], "box1": [120.0, 110.0, 220.0, 210.0],
                     "energy": 0.1, "similarity": 0.9, "directions": "both"}],
        "stats": {}
    });
    let p = d.join("matches.json");
    std::fs::write(&p, matches.to_string()).unwrap();
    p
}

// ---------------------------------------------------------------- crop / lift (item 3, 10, 12, 13)

#[test]
fn crop_size_beyond_the_bound_is_refused_naming_it() {
    let d = dir("crop_size");
    let m = crop_setup(&d);
    for size in ["100000x100000", "640x8193", "0x640"] {
        let o = mesa()
            .arg("crop")
            .arg(&m)
            .arg("--out-dir")
            .arg(d.join("c"))
            .args(["--crop-size", size])
            .output()
            .unwrap();
        assert_refused(&o, &["--crop-size", "8192"]);
    }
    // The bound is in the help.
    let o = mesa().args(["crop", "--help"]).output().unwrap();
    assert!(String::from_utf8_lossy(&o.stdout).contains("1..=8192"));
}

#[test]
fn crop_out_dir_that_is_a_file_says_so() {
    let d = dir("out_dir_file");
    let m = crop_setup(&d);
    let file = d.join("taken");
    std::fs::write(&file, "x").unwrap();
    let o = mesa()
        .arg("crop")
        .arg(&m)
        .arg("--out-dir")
        .arg(&file)
        .output()
        .unwrap();
    assert_refused(&o, &["taken", "is a file, not a folder"]);
    assert!(!stderr(&o).contains("File exists"));
}

#[test]
fn crop_resolves_relative_paths_against_the_match_files_folder() {
    // The match file in data/ records `a.png`, `b.png`; the folder crop runs in has another
    // `a.png` (of another size): the one next to the match file must be used.
    let d = dir("relative");
    let data = d.join("data");
    std::fs::create_dir_all(&data).unwrap();
    let m = crop_setup(&data);
    image::RgbImage::from_pixel(50, 40, image::Rgb([0, 0, 0]))
        .save(d.join("a.png"))
        .unwrap();
    let o = mesa()
        .current_dir(&d)
        .args(["crop", "data/matches.json", "--out-dir", "crops"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("crops/manifest.json")).unwrap())
            .unwrap();
    let recorded = PathBuf::from(manifest["image0"]["path"].as_str().unwrap());
    assert!(recorded.is_absolute(), "{}", recorded.display());
    assert_eq!(recorded, std::fs::canonicalize(data.join("a.png")).unwrap());
    drop(m);
}

#[test]
fn lift_refuses_non_numeric_fields_and_nonsense_nms_cells() {
    let d = dir("lift");
    let m = crop_setup(&d);
    let crops = d.join("crops");
    let o = mesa()
        .arg("crop")
        .arg(&m)
        .arg("--out-dir")
        .arg(&crops)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let manifest = crops.join("manifest.json");
    let lift = |matches: &Path, extra: &[&str]| {
        mesa()
            .arg("lift")
            .arg(&manifest)
            .arg("--matches")
            .arg(matches)
            .arg("--out")
            .arg(d.join("lifted.json"))
            .args(extra)
            .output()
            .unwrap()
    };
    // A non-numeric field in a row (it used to be dropped and the rest used).
    let bad = d.join("bad.json");
    std::fs::write(
        &bad,
        r#"{"areas": [{"index": 0, "correspondences": [[1, 2, 3, 4], [1, "x", 2, 3, 4]]}]}"#,
    )
    .unwrap();
    assert_refused(
        &lift(&bad, &[]),
        &["bad.json", "areas[0].correspondences[1][1]", "not a number"],
    );
    // A row that is not a list.
    std::fs::write(
        &bad,
        r#"{"areas": [{"index": 0, "correspondences": [{"x0": 1}]}]}"#,
    )
    .unwrap();
    assert_refused(
        &lift(&bad, &[]),
        &["areas[0].correspondences[0]", "expected a list"],
    );
    // --nms-cell NaN, tiny, negative, huge.
    let good = d.join("good.txt");
    std::fs::write(&good, "0 1 2 3 4\n").unwrap();
    for cell in ["nan", "1e-20", "-1", "1e9", "inf"] {
        assert_refused(
            &lift(&good, &["--nms-cell", cell]),
            &["--nms-cell", "[0.01, 1000]"],
        );
    }
    for cell in ["0", "2", "0.5"] {
        let o = lift(&good, &["--nms-cell", cell]);
        assert!(o.status.success(), "--nms-cell {cell}: {}", stderr(&o));
    }
}

// ---------------------------------------------------------------- area-graph config (item 3, 7)

#[test]
fn graph_config_with_a_huge_frame_is_refused_before_allocating() {
    let d = dir("graph_frame");
    let img = d.join("a.png");
    image::RgbImage::from_pixel(64, 48, image::Rgb([9, 9, 9]))
        .save(&img)
        .unwrap();
    let cfg = d.join("g.json");
    std::fs::write(
        &cfg,
        r#"{"graph_frame": {"width": 20000, "height": 20000}}"#,
    )
    .unwrap();
    let o = mesa()
        .arg("graph")
        .arg(&img)
        .arg("--config")
        .arg(&cfg)
        .arg("--out")
        .arg(d.join("g.out.json"))
        .output()
        .unwrap();
    assert_refused(&o, &["g.json", "graph_frame", "4096"]);
}

// ---------------------------------------------------------------- match: config (item 7)

#[cfg(feature = "torch")]
fn match_with_config(d: &Path, name: &str, text: &str) -> Output {
    let cfg = d.join(name);
    std::fs::write(&cfg, text).unwrap();
    mesa()
        .args([
            "match",
            "missing0.png",
            "missing1.png",
            "--similarity",
            "coverage",
        ])
        .arg("--config")
        .arg(&cfg)
        .arg("--out")
        .arg(d.join("out.json"))
        .output()
        .unwrap()
}

#[cfg(feature = "torch")]
#[test]
fn pipeline_config_is_validated_whole_at_load_naming_file_and_field() {
    let d = dir("pipeline_config");
    let cases = [
        (
            "matchr.json",
            r#"{"graph": {}, "matcher": {}, "matchr": {}}"#,
            "matchr",
        ),
        (
            "lambda.json",
            r#"{"graph": {}, "matcher": {"lambda": -1}}"#,
            "matcher.lambda",
        ),
        (
            "lamda.json",
            r#"{"graph": {}, "matcher": {"lamda": 0.1}}"#,
            "matcher.lamda",
        ),
        (
            "frame0.json",
            r#"{"graph": {"graph_frame": {"width": 0, "height": 480}}, "matcher": {}}"#,
            "graph.graph_frame",
        ),
        (
            "frame_huge.json",
            r#"{"graph": {"graph_frame": {"width": 20000, "height": 20000}}, "matcher": {}}"#,
            "graph.graph_frame",
        ),
        (
            "size.json",
            r#"{"graph": {"min_area_size": -6400}, "matcher": {}}"#,
            "graph.min_area_size",
        ),
        (
            "deltas.json",
            r#"{"graph": {"delta_low": 0.9, "delta_high": 0.5}, "matcher": {}}"#,
            "graph.delta_low",
        ),
        (
            "kmeans.json",
            r#"{"graph": {"kmeans_max_k": 0}, "matcher": {}}"#,
            "graph.kmeans_max_k",
        ),
        (
            "type.json",
            r#"{"graph": {}, "matcher": {"lambda": "big"}}"#,
            "matcher.lambda",
        ),
        (
            "notobject.json",
            r#"{"graph": {}, "matcher": 3}"#,
            "matcher",
        ),
    ];
    for (name, text, field) in cases {
        let o = match_with_config(&d, name, text);
        // Refused at load: before the images (missing here) are looked at.
        assert_refused(&o, &[name, field]);
        assert!(
            !stderr(&o).contains("missing0.png"),
            "{name}: {}",
            stderr(&o)
        );
    }
    assert!(!d.join("out.json").exists());
    // A partial file is accepted (absent sections and fields take the preset's): the run goes
    // on to the images, which are missing here.
    let o = match_with_config(&d, "partial.json", r#"{"matcher": {"lambda": 0.2}}"#);
    assert_refused(&o, &["missing0.png"]);
}

// ---------------------------------------------------------------- match: model card (item 1)

#[cfg(feature = "torch")]
fn shipped_card() -> Option<serde_json::Value> {
    let p = mesa_testkit::require_weights("models/similarity-v4/card.json", "shipped model card")?;
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    Some(serde_json::from_str(&text).unwrap())
}

#[cfg(feature = "torch")]
#[test]
fn bad_model_cards_are_refused_naming_card_and_field() {
    let Some(card) = shipped_card() else {
        return;
    };
    let d = dir("cards");
    let cases: Vec<(&str, serde_json::Value, &str)> = vec![
        ("/head/n_heads", 0.into(), "head.n_heads"),
        ("/head/n_heads", 5.into(), "head.n_heads"),
        ("/head/d_model", 31.into(), "head.n_heads"),
        ("/area/area_px", 0.into(), "area.area_px"),
        ("/area/area_px", 100000.into(), "area.area_px"),
        ("/best_backend", "bogus".into(), "best_backend"),
        ("/backbone", "superpoint".into(), "backbone"),
        ("/coverage/min_cosine", 2.into(), "coverage.min_cosine"),
        (
            "/head/evidence_temperature",
            0.into(),
            "head.evidence_temperature",
        ),
        ("/area/spread", (-1).into(), "area.spread"),
    ];
    for (i, (pointer, value, field)) in cases.into_iter().enumerate() {
        let model = d.join(format!("model{i}"));
        std::fs::create_dir_all(&model).unwrap();
        let mut c = card.clone();
        *c.pointer_mut(pointer).unwrap() = value.clone();
        std::fs::write(model.join("card.json"), c.to_string()).unwrap();
        for similarity in ["learned", "coverage"] {
            let o = mesa()
                .args([
                    "match",
                    "missing0.png",
                    "missing1.png",
                    "--similarity",
                    similarity,
                ])
                .arg("--model")
                .arg(&model)
                .arg("--out")
                .arg(d.join("out.json"))
                .output()
                .unwrap();
            let what = format!("{pointer} = {value}, --similarity {similarity}");
            assert_eq!(o.status.code(), Some(2), "{what}: {}", stderr(&o));
            assert_refused(&o, &["card.json", &format!("`{field}`")]);
            assert!(
                stderr(&o).len() < 1000,
                "{what}: long message {}",
                stderr(&o)
            );
        }
    }
}

// ---------------------------------------------------------------- value parsers (item 3, 10)

#[cfg(feature = "torch")]
#[test]
fn nonsense_option_values_are_refused_with_their_bounds() {
    let d = dir("values");
    let out = d.join("o.json");
    let out = out.to_str().unwrap();
    // (command, flag, value, the bound the refusal names)
    let cases = [
        ("match", "--top-k", "0", "1..=16384"),
        ("match", "--top-k", "100000000", "1..=16384"),
        ("match", "--global-collect", "nan", "[0, 1]"),
        ("match", "--global-collect", "2", "[0, 1]"),
        ("match", "--wide-global-collect", "-0.5", "[0, 1]"),
        ("match", "--gate-coverage", "inf", "[0, 1]"),
        ("match", "--kappa", "nan", "[0, 1000000]"),
        ("match", "--wide-source-level", "4", "0..=3"),
        ("match", "--head-top-k", "99999999", "0..=65536"),
        ("match", "--evidence-top-k", "0", "1..=16384"),
        ("match", "--sam-points-per-side", "100000", "1..=128"),
        ("match", "--egam-alpha", "nan", "[1, 1000]"),
        ("match", "--egam-alpha", "0.5", "[1, 1000]"),
        ("match", "--sam-mode", "slow", "exact"),
        ("points", "--top-k", "0", "1..=16384"),
        ("points", "--min-cossim", "nan", "[-1, 1]"),
        ("features", "--top-k", "1000000", "1..=16384"),
        ("features", "--threads", "0", "1..=1024"),
    ];
    for (command, flag, value, bound) in cases {
        let images: &[&str] = if command == "features" {
            &["a.png"]
        } else {
            &["a.png", "b.png"]
        };
        let o = mesa()
            .arg(command)
            .args(images)
            .args(["--out", out, flag, value])
            .output()
            .unwrap();
        assert_refused(&o, &[flag, bound]);
    }
    // The bounds are in the help.
    let o = mesa().args(["match", "--help"]).output().unwrap();
    let help = String::from_utf8_lossy(&o.stdout);
    for bound in ["1..=16384", "0..=65536", "[0, 1]"] {
        assert!(
            help.contains(bound),
            "{bound} missing from `mesa match --help`"
        );
    }
}

// ---------------------------------------------------------------- match --out (item 11)

#[cfg(feature = "torch")]
#[test]
fn match_out_is_checked_before_any_work() {
    let d = dir("out_first");
    let blocker = d.join("file");
    std::fs::write(&blocker, "x").unwrap();
    let folder = d.join("folder");
    std::fs::create_dir_all(&folder).unwrap();
    for (out, needle) in [
        (blocker.join("x.json"), "is a file, not a folder"),
        (folder.clone(), "is a folder, not a file"),
    ] {
        // The images do not exist: a check made after the work would report them instead.
        let o = mesa()
            .args([
                "match",
                "missing0.png",
                "missing1.png",
                "--similarity",
                "coverage",
            ])
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert_refused(&o, &["--out", needle]);
        assert!(!stderr(&o).contains("missing0.png"), "{}", stderr(&o));
    }
    // A read-only folder (skipped as root, who can write anywhere).
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let ro = d.join("ro");
        std::fs::create_dir_all(&ro).unwrap();
        std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o555)).unwrap();
        if std::fs::write(ro.join("probe"), "x").is_err() {
            let o = mesa()
                .args([
                    "match",
                    "missing0.png",
                    "missing1.png",
                    "--similarity",
                    "coverage",
                ])
                .arg("--out")
                .arg(ro.join("m.json"))
                .output()
                .unwrap();
            assert_refused(&o, &["--out", "cannot write"]);
        } else {
            mesa_testkit::skip(
                "read-only folder check",
                "running as root, who can write anywhere",
            );
        }
        std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
}

/// `mesa match` run with relative paths writes into a new folder (created), atomically (no
/// temporary left), records absolute image paths, and `mesa crop` works on it from another
/// folder (items 11, 12).
#[cfg(feature = "torch")]
#[test]
fn match_file_made_with_relative_paths_crops_from_anywhere() {
    if !weights_present() {
        return;
    }
    let d = dir("match_then_crop");
    synthetic_pair(&d);
    let o = mesa()
        .current_dir(&d)
        .args(["match", "view0.png", "view1.png"])
        .args(["--masks0", "masks0.json", "--masks1", "masks1.json"])
        .args(["--similarity", "coverage", "--out", "new/sub/m.json"])
        .args(["--viz", "new/viz/m.png"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let m = d.join("new/sub/m.json");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&m).unwrap()).unwrap();
    for (key, file) in [("image0", "view0.png"), ("image1", "view1.png")] {
        let p = PathBuf::from(v[key]["path"].as_str().unwrap());
        assert!(p.is_absolute(), "{key}: {}", p.display());
        assert_eq!(p, std::fs::canonicalize(d.join(file)).unwrap());
    }
    assert!(d.join("new/viz/m.png").is_file());
    for folder in ["new/sub", "new/viz"] {
        let names: Vec<_> = std::fs::read_dir(d.join(folder))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names.len(), 1, "{folder}: temporaries left: {names:?}");
    }
    let elsewhere = dir("match_then_crop_elsewhere");
    let o = mesa()
        .current_dir(&elsewhere)
        .arg("crop")
        .arg(&m)
        .args(["--out-dir", "crops"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(elsewhere.join("crops/manifest.json").is_file());
}
