//! `cargo xtask synth`: render synthetic pairs with exact ground truth (crate `mesa-synth`).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use mesa_synth::{generate_pair, gt, io, photos, PairParams, PhotoSet, Viewpoint};

/// Arguments of `cargo xtask synth`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Seed of the first pair (pair i uses seed + i).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder (pairs go to `<out>/pair_<i>`; `<out>/manifest.json` lists them).
    #[arg(long)]
    pub out: PathBuf,
    /// Number of pairs.
    #[arg(long, default_value_t = 1)]
    pub count: usize,
    /// Viewpoint change between the two views: small, medium, large or wide.
    #[arg(long, default_value = "medium")]
    pub viewpoint: Viewpoint,
    /// Image width.
    #[arg(long, default_value_t = 640)]
    pub width: u32,
    /// Image height.
    #[arg(long, default_value_t = 480)]
    pub height: u32,
    /// Horizontal field of view, degrees.
    #[arg(long, default_value_t = 60.0)]
    pub hfov: f64,
    /// Change the lighting of view 1 (position, strength, tint).
    #[arg(long)]
    pub lighting_change: bool,
    /// Folder of photos (.png/.jpg) to tile onto some surfaces.
    #[arg(long)]
    pub photos: Option<PathBuf>,
}

/// Runs `cargo xtask synth`; returns the process exit code.
pub fn run(args: Args) -> anyhow::Result<u8> {
    let photo_set = match &args.photos {
        Some(dir) => photos::load_photo_folder(dir)?,
        None => PhotoSet::default(),
    };
    let mut params = PairParams::new(args.viewpoint);
    params.size = mesa_synth::Size::new(args.width, args.height);
    params.hfov_deg = args.hfov;
    params.lighting_change = args.lighting_change;
    params.photo_count = photo_set.photos.len();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut pairs = Vec::new();
    let mut failed = 0;
    for i in 0..args.count {
        let seed = args.seed.wrapping_add(i as u64);
        let t = Instant::now();
        let pair = generate_pair(seed, &params)?;
        let t_gen = t.elapsed();
        let t = Instant::now();
        let views = pair.render(&photo_set);
        let t_render = t.elapsed();
        let dir = io::pair_dir(&args.out, i);
        let manifest = io::write_pair(&dir, &pair, &views)?;
        let check = gt::check_pair(&pair.cameras, &views, 1, 0.01);
        let ok = check.surface_id_agreement >= 0.99 && check.covisible_fraction > 0.0;
        failed += (!ok) as usize;
        println!(
            "{}: seed {seed}, {} objects, baseline {:.2} m, rotation {:.1}°, co-visible {:.1} % of view 0; \
             GT check (depth+K+pose warp, |d1-z|/z<0.01): surface ids agree {:.2} %, object ids {:.2} % {}; \
             generate {:.0} ms, render 2 views {:.0} ms",
            dir.display(),
            pair.scene.objects.len(),
            manifest.baseline_m,
            manifest.rotation_deg,
            100.0 * check.covisible_fraction,
            100.0 * check.surface_id_agreement,
            100.0 * check.object_id_agreement,
            if ok { "OK" } else { "FAILED" },
            t_gen.as_secs_f64() * 1e3,
            t_render.as_secs_f64() * 1e3,
        );
        pairs.push(serde_json::json!({
            "dir": dir.strip_prefix(&args.out).unwrap_or(&dir).display().to_string(),
            "manifest": format!("{}/manifest.json", dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()),
            "seed": seed,
            "check": check,
        }));
    }
    let top = args.out.join("manifest.json");
    let json = serde_json::json!({ "format": "mesa-synth-set/1", "pairs": pairs });
    std::fs::write(&top, serde_json::to_string_pretty(&json)? + "\n")
        .with_context(|| format!("writing {}", top.display()))?;
    println!("wrote {} pair(s); index {}", args.count, top.display());
    Ok(if failed == 0 { 0 } else { 1 })
}
