//! `cargo xtask demo [IMG0 IMG1]`: the main job on two images, or on the built-in demo scene.
//!
//! Sets up what is missing, builds the `mesa` binary (release) and runs it stage by stage,
//! writing every output into `--out` (default `out/demo`): built-in segmentation and its overlay,
//! the Area Graphs with drawings, and the area matches with A2PM point matches and a drawing.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{bail, Context, Result};

use crate::{paths, setup};

/// Arguments of `cargo xtask demo`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Two images; when absent, a synthetic scene pair is rendered and used.
    #[arg(num_args = 0..=2)]
    pub images: Vec<PathBuf>,
    /// Output folder.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Seed of the synthetic demo scene.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
}

/// Runs the demo; returns the exit code.
pub fn run(args: Args) -> Result<u8> {
    let t0 = Instant::now();
    if args.images.len() == 1 {
        bail!("give two images (or none for the synthetic demo scene)");
    }
    for p in &args.images {
        if !p.exists() {
            bail!("image {} does not exist", p.display());
        }
    }
    if !setup::is_complete() {
        println!("demo: running setup first");
        setup::ensure(&setup::Args::default())?;
    }
    let out = if args.out.is_absolute() {
        args.out.clone()
    } else {
        paths::root().join(&args.out)
    };
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;

    println!("demo: building the mesa binary (release)");
    let mesa = paths::build_mesa(true)?;

    let synthetic = args.images.is_empty();
    let images: Vec<PathBuf> = if synthetic {
        let dir = out.join("scene");
        println!(
            "demo: rendering synthetic scene (seed {}) into {}",
            args.seed,
            dir.display()
        );
        render_synthetic_pair(args.seed, &dir, &out)?
    } else {
        args.images.clone()
    };

    let mut masks = Vec::new();
    for (i, img) in images.iter().enumerate() {
        // The built-in segmenter runs on every input; on the synthetic scene the exact instance
        // masks (the SAM stand-in) are what the matcher uses.
        let segments = out.join(format!("segments{i}.json"));
        let segments_png = out.join(format!("segments{i}.png"));
        mesa_step(
            &mesa,
            &format!("segment image {i} (built-in segmenter)"),
            &[
                "segment".as_ref(),
                "--segmenter".as_ref(),
                "builtin".as_ref(),
                img.as_os_str(),
                "--out".as_ref(),
                segments.as_os_str(),
                "--viz".as_ref(),
                segments_png.as_os_str(),
            ],
        )?;
        let m = if synthetic {
            out.join(format!("masks{i}.json"))
        } else {
            segments
        };
        let graph = out.join(format!("graph{i}.json"));
        let graph_png = out.join(format!("graph{i}.png"));
        mesa_step(
            &mesa,
            &format!("area graph of image {i}"),
            &[
                "graph".as_ref(),
                img.as_os_str(),
                "--masks".as_ref(),
                m.as_os_str(),
                "--out".as_ref(),
                graph.as_os_str(),
                "--viz".as_ref(),
                graph_png.as_os_str(),
            ],
        )?;
        masks.push(m);
    }
    let matches = out.join("matches.json");
    let matches_png = out.join("matches.png");
    let match_args: Vec<&OsStr> = vec![
        "match".as_ref(),
        images[0].as_os_str(),
        images[1].as_os_str(),
        "--masks0".as_ref(),
        masks[0].as_os_str(),
        "--masks1".as_ref(),
        masks[1].as_os_str(),
        "--points".as_ref(),
        "--out".as_ref(),
        matches.as_os_str(),
        "--viz".as_ref(),
        matches_png.as_os_str(),
        "-v".as_ref(),
    ];
    mesa_step(&mesa, "area matching + A2PM point matching", &match_args)?;
    println!(
        "demo: done in {:.1} s; outputs in {}",
        t0.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(0)
}

fn mesa_step(mesa: &Path, what: &str, args: &[&OsStr]) -> Result<()> {
    println!("demo: {what}");
    let t = Instant::now();
    let status = Command::new(mesa)
        .args(args)
        .status()
        .with_context(|| format!("cannot run {}", mesa.display()))?;
    if !status.success() {
        bail!("{what} failed ({status})");
    }
    println!("demo:   {:.0} ms", t.elapsed().as_secs_f64() * 1e3);
    Ok(())
}

/// Renders the synthetic demo pair (medium viewpoint change) into `dir`, writes each view's
/// exact instance masks (objects and planar surfaces) to `out/masks{i}.json`, and returns the
/// two colour images' paths.
fn render_synthetic_pair(seed: u64, dir: &Path, out: &Path) -> Result<Vec<PathBuf>> {
    let params = mesa_synth::PairParams::new(mesa_synth::Viewpoint::Medium);
    let pair = mesa_synth::generate_pair(seed, &params)?;
    let views = pair.render(&mesa_synth::PhotoSet::default());
    let manifest = mesa_synth::io::write_pair(dir, &pair, &views)?;
    for (i, view) in views.iter().enumerate() {
        let (mut masks, surfaces) = mesa_synth::io::view_masks(&pair.scene, view);
        masks.entries.extend(surfaces.entries);
        mesa_masks::write_coco_rle_json(&out.join(format!("masks{i}.json")), &masks)?;
    }
    Ok(manifest.views.iter().map(|v| dir.join(&v.colour)).collect())
}
