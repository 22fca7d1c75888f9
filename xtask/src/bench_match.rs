//! `cargo xtask bench match`: stage timings of `mesa match` on 640×480 pairs with given masks.
//!
//! Two pairs. The narrow one is frames 1 and 2 of `$MESA_DATA_DIR/rgbd-kinect` when present,
//! else a rendered synthetic 640×480 pair (medium viewpoint); every configuration runs on it.
//! The wide one is the first `$MESA_DATA_DIR/scannet-wide` pair resized to 640×480, else a
//! rendered wide-viewpoint pair; the default backend (`auto`) and `learned` run on it, so the
//! cost of `auto`'s second attempt (the LighterGlue pass included) is measured where it fires.
//! Masks are made once with the built-in segmenter (`mesa segment`) and passed as files, so
//! segmentation is not part of the timed pipeline (it is timed separately, as its own line).
//! Every configuration runs `--repeats` times as a fresh `mesa match` process; the figures are
//! the medians of the per-stage times the pipeline records in its JSON `stats` (model loading
//! and process start are excluded). Torch runs with its default threads (2 on the 2-core
//! reference machine).

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};
use serde_json::Value;

use crate::stats::median;
use crate::{paths, setup};

/// Arguments of `cargo xtask bench match`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Runs per configuration (median reported).
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
    /// Folder holding the real sets (default: $MESA_DATA_DIR).
    #[arg(long)]
    pub root: Option<PathBuf>,
    /// Output folder (masks, per-run JSON).
    #[arg(long, default_value = "out/bench-match")]
    pub out: PathBuf,
}

/// One benchmarked configuration.
struct Config {
    name: &'static str,
    args: &'static [&'static str],
}

const CONFIGS: &[Config] = &[
    Config {
        name: "auto (default: learned, then the wide attempt)",
        args: &["--similarity", "auto"],
    },
    Config {
        name: "coverage, shared map",
        args: &["--similarity", "coverage", "--features", "shared-map"],
    },
    Config {
        name: "learned, shared map (gate + top-k cascade)",
        args: &["--similarity", "learned", "--features", "shared-map"],
    },
    Config {
        name: "learned, shared map, head on every gated pair",
        args: &[
            "--similarity",
            "learned",
            "--features",
            "shared-map",
            "--head-top-k",
            "0",
        ],
    },
    Config {
        name: "coverage, per-area passes",
        args: &["--similarity", "coverage", "--features", "per-area"],
    },
    Config {
        name: "lighterglue (XFeat + LighterGlue pass included)",
        args: &["--similarity", "lighterglue"],
    },
    Config {
        name: "learned with LighterGlue evidence (similarity-v5, pass included)",
        args: &[
            "--similarity",
            "learned",
            "--features",
            "shared-map",
            "--model",
            "models/similarity-v5",
        ],
    },
    Config {
        name: "combined (learned + LighterGlue), consistent",
        args: &["--similarity", "combined", "--directions", "consistent"],
    },
    Config {
        name: "lighterglue with ALIKED + LightGlue evidence (pass included)",
        args: &[
            "--similarity",
            "lighterglue",
            "--evidence-matcher",
            "aliked-lightglue",
        ],
    },
    Config {
        name: "auto + A2PM with XFeat + LighterGlue (--points)",
        args: &[
            "--similarity",
            "auto",
            "--points",
            "--matcher",
            "xfeat-lighterglue",
        ],
    },
    Config {
        name: "auto + A2PM with XFeat + LighterGlue and EGAM (--points --egam true)",
        args: &[
            "--similarity",
            "auto",
            "--points",
            "--matcher",
            "xfeat-lighterglue",
            "--egam",
            "true",
        ],
    },
    Config {
        name: "auto + A2PM with ALIKED + LightGlue (--points)",
        args: &[
            "--similarity",
            "auto",
            "--points",
            "--matcher",
            "aliked-lightglue",
        ],
    },
];

/// The configurations timed on the wide pair (the first is the default; then `learned`, and
/// A2PM with XFeat + LighterGlue without and with EGAM).
const WIDE_CONFIGS: &[usize] = &[0, 2, 9, 10];

const STAGES: &[&str] = &[
    "graphs",
    "similarity_prepare",
    "similarity",
    "cuts",
    "refinement",
    "first_attempt",
    "total",
    "points",
];

/// One benchmark pair: its description and its two images.
struct BenchPair {
    name: String,
    images: [PathBuf; 2],
}

/// The real data folder (`--root`, else `$MESA_DATA_DIR`).
fn data_root(args: &Args) -> Option<PathBuf> {
    args.root
        .clone()
        .or_else(|| std::env::var_os("MESA_DATA_DIR").map(PathBuf::from))
}

/// Renders synthetic pair `seed` at 640×480 into `<out>/<folder>`.
fn synthetic_pair(
    args: &Args,
    viewpoint: mesa_synth::Viewpoint,
    seed: u64,
    folder: &str,
) -> Result<[PathBuf; 2]> {
    let mut params = mesa_synth::PairParams::new(viewpoint);
    params.size = mesa_synth::Size::new(640, 480);
    let pair = mesa_synth::generate_pair(seed, &params)?;
    let views = pair.render(&mesa_synth::PhotoSet::default());
    let dir = args.out.join(folder);
    std::fs::create_dir_all(&dir)?;
    let paths = [dir.join("view0.png"), dir.join("view1.png")];
    for (view, p) in views.iter().zip(&paths) {
        mesa_synth::io::write_rgb_png(p, &view.colour)?;
    }
    Ok(paths)
}

/// The narrow pair: rgbd-kinect frames 1-2, else a rendered medium-viewpoint pair.
fn narrow_pair(args: &Args) -> Result<BenchPair> {
    if let Some(root) = data_root(args) {
        let c = root.join("rgbd-kinect").join("color");
        let (a, b) = (c.join("1.png"), c.join("2.png"));
        if a.exists() && b.exists() {
            return Ok(BenchPair {
                name: "rgbd-kinect frames 1-2 (640x480)".into(),
                images: [a, b],
            });
        }
    }
    println!("bench match: no $MESA_DATA_DIR/rgbd-kinect, using a rendered synthetic pair");
    Ok(BenchPair {
        name: "synthetic seed 3 (640x480)".into(),
        images: synthetic_pair(args, mesa_synth::Viewpoint::Medium, 3, "synthetic")?,
    })
}

/// The wide pair: the first scannet-wide pair resized to 640×480, else a rendered wide pair.
fn wide_pair(args: &Args) -> Result<BenchPair> {
    if let Some(root) = data_root(args) {
        let dir = root.join("scannet-wide");
        let names = ["scene0711_00_frame-001680", "scene0711_00_frame-001995"];
        let sources = names.map(|n| dir.join(format!("{n}.jpg")));
        if sources.iter().all(|p| p.exists()) {
            let out = args.out.join("wide");
            std::fs::create_dir_all(&out)?;
            let images = names.map(|n| out.join(format!("{n}.png")));
            for (src, p) in sources.iter().zip(&images) {
                let img = mesa::load_rgb(src)?;
                mesa::save_png(
                    p,
                    &mesa::resize_bilinear(&img, mesa_core::Size::new(640, 480)),
                )?;
            }
            return Ok(BenchPair {
                name: "scannet-wide scene0711 1680-1995 (resized to 640x480)".into(),
                images,
            });
        }
    }
    println!("bench match: no $MESA_DATA_DIR/scannet-wide, using a rendered wide pair");
    Ok(BenchPair {
        name: "synthetic wide seed 3 (640x480)".into(),
        images: synthetic_pair(args, mesa_synth::Viewpoint::Wide, 3, "synthetic-wide")?,
    })
}

fn run_mesa(mesa: &Path, args: &[&std::ffi::OsStr]) -> Result<()> {
    let output = Command::new(mesa)
        .args(args)
        .output()
        .with_context(|| format!("starting {}", mesa.display()))?;
    if !output.status.success() {
        bail!(
            "mesa {:?} failed: {}",
            args,
            String::from_utf8_lossy(&output.stderr)
        );
    }
    Ok(())
}

fn mask_count(path: &Path) -> Result<usize> {
    let v: Value = serde_json::from_str(&std::fs::read_to_string(path)?)?;
    Ok(v["annotations"]
        .as_array()
        .or_else(|| v.as_array())
        .map_or(0, |a| a.len()))
}

/// Printed width of a stage's column (at least 12, two more than its name).
fn column_width(stage: &str) -> usize {
    (stage.len() + 2).max(12)
}

/// Segments both images of `pair` with the built-in segmenter; returns the mask files and the
/// segmentation time per image (ms).
fn segment_pair(mesa: &Path, pair: &BenchPair, dir: &Path) -> Result<([PathBuf; 2], [f64; 2])> {
    std::fs::create_dir_all(dir)?;
    let masks = [dir.join("masks0.json"), dir.join("masks1.json")];
    let mut seg_ms = [0.0; 2];
    for ((img, m), ms) in pair.images.iter().zip(&masks).zip(&mut seg_ms) {
        let t = std::time::Instant::now();
        run_mesa(
            mesa,
            &[
                "segment".as_ref(),
                "--segmenter".as_ref(),
                "builtin".as_ref(),
                img.as_os_str(),
                "--out".as_ref(),
                m.as_os_str(),
            ],
        )?;
        *ms = t.elapsed().as_secs_f64() * 1e3;
    }
    Ok((masks, seg_ms))
}

/// Times `configs` on `pair`; prints one row per configuration and returns the rows.
fn time_pair(
    mesa: &Path,
    args: &Args,
    pair: &BenchPair,
    label: &str,
    configs: &[&Config],
) -> Result<serde_json::Map<String, Value>> {
    let dir = args.out.join(label);
    let (masks, seg_ms) = segment_pair(mesa, pair, &dir)?;
    println!(
        "\n{label} pair: {}; masks per image {} / {} (built-in segmenter, {:.0} + {:.0} ms per \
         image as a process, not in the totals below); {} runs per configuration, medians",
        pair.name,
        mask_count(&masks[0])?,
        mask_count(&masks[1])?,
        seg_ms[0],
        seg_ms[1],
        args.repeats
    );
    let name_width = configs.iter().map(|c| c.name.len()).max().unwrap_or(0) + 2;
    print!("{:<name_width$}", "configuration");
    for s in STAGES {
        print!("{s:>w$}", w = column_width(s));
    }
    println!("{:>9}{:>8}{:>8}", "calls", "pruned", "matches");
    let mut summary = serde_json::Map::new();
    for config in configs {
        let mut stages: std::collections::BTreeMap<&str, Vec<f64>> = Default::default();
        let (mut calls, mut pruned, mut matches) = (0.0, 0.0, 0usize);
        for r in 0..args.repeats.max(1) {
            let out = dir.join(format!(
                "{}_{r}.json",
                config.name.replace([',', ' ', '(', ')', ':'], "_")
            ));
            let mut a: Vec<&std::ffi::OsStr> = vec![
                "match".as_ref(),
                pair.images[0].as_os_str(),
                pair.images[1].as_os_str(),
                "--masks0".as_ref(),
                masks[0].as_os_str(),
                "--masks1".as_ref(),
                masks[1].as_os_str(),
                "--out".as_ref(),
                out.as_os_str(),
            ];
            a.extend(config.args.iter().map(std::ffi::OsStr::new));
            run_mesa(mesa, &a)?;
            let file = mesa::MatchFile::load(&out)?;
            for s in STAGES {
                stages
                    .entry(*s)
                    .or_default()
                    .push(file.stats.timings_ms.get(*s).copied().unwrap_or(0.0));
            }
            calls = file.stats.similarity_calls as f64;
            pruned = file.stats.pruned as f64;
            matches = file.matches.len();
        }
        print!("{:<name_width$}", config.name);
        let mut row = serde_json::Map::new();
        for s in STAGES {
            let m = median(stages.remove(*s).unwrap_or_default());
            print!("{m:>w$.1}", w = column_width(s));
            row.insert(format!("{s}_ms"), m.into());
        }
        let share = if calls + pruned > 0.0 {
            pruned / (calls + pruned)
        } else {
            0.0
        };
        println!("{calls:>9}{:>7.1}%{matches:>8}", 100.0 * share);
        row.insert("similarity_calls".into(), calls.into());
        row.insert("pruned_share".into(), share.into());
        row.insert("matches".into(), matches.into());
        summary.insert(config.name.into(), Value::Object(row));
    }
    Ok(summary)
}

/// Runs the benchmark; returns the process exit code.
pub fn run(args: Args) -> Result<u8> {
    if !setup::is_complete() {
        println!("bench match: running setup first");
        setup::ensure(&setup::Args::default())?;
    }
    let mesa = paths::build_mesa(false)?;
    std::fs::create_dir_all(&args.out)?;
    let narrow = narrow_pair(&args)?;
    let wide = wide_pair(&args)?;
    let all: Vec<&Config> = CONFIGS.iter().collect();
    let wide_configs: Vec<&Config> = WIDE_CONFIGS.iter().map(|&i| &CONFIGS[i]).collect();
    let narrow_rows = time_pair(&mesa, &args, &narrow, "narrow", &all)?;
    let wide_rows = time_pair(&mesa, &args, &wide, "wide", &wide_configs)?;
    let path = args.out.join("summary.json");
    std::fs::write(
        &path,
        serde_json::to_string_pretty(&serde_json::json!({
            "narrow": {"pair": narrow.name, "runs": narrow_rows},
            "wide": {"pair": wide.name, "runs": wide_rows},
        }))? + "\n",
    )?;
    println!(
        "graph stages (AG build + cuts + refinement) are the `graphs`, `cuts` and `refinement` \
         columns; `first_attempt` is the time of auto's first (learned) attempt on a pair its \
         second attempt answered, part of `total`; wrote {}",
        path.display()
    );
    Ok(0)
}
