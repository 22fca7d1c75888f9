//! `mesa features`: XFeat keypoints and descriptors of one image.

use std::path::{Path, PathBuf};

use anyhow::Context;
use mesa_core::RgbImage;
use mesa_xfeat::tch::Device;
use mesa_xfeat::XFeat;
use serde::Serialize;

/// Arguments of `mesa features`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Input image (PNG or JPEG).
    pub image: PathBuf,
    /// Number of keypoints to keep (best scores first), in 1..=16384.
    #[arg(long, default_value_t = mesa_xfeat::DEFAULT_TOP_K, value_parser = parse_top_k)]
    pub top_k: usize,
    /// Output JSON: {"keypoints": [[x, y, score], …], "descriptors": [[64 floats], …], "width", "height"}.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub net: NetArgs,
}

/// Largest `--top-k` of the keypoint commands (LighterGlue's attention and the mutual-NN
/// similarity matrix grow with its square).
pub(crate) const MAX_TOP_K: usize = 16384;

/// `--top-k`: keypoints per image, in `1..=MAX_TOP_K`.
pub(crate) fn parse_top_k(s: &str) -> Result<usize, String> {
    crate::cmd_crop::count_in(s, 1, MAX_TOP_K)
}

/// Options shared by the XFeat commands.
#[derive(clap::Args, Debug)]
pub struct NetArgs {
    /// XFeat weights (safetensors). Default: $MESA_WEIGHTS_DIR/xfeat.safetensors, else
    /// <project>/weights/xfeat.safetensors (made by `cargo xtask setup`).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// CPU threads for libtorch (default: all cores), in 1..=1024.
    #[arg(long, value_parser = |s: &str| crate::cmd_crop::count_in(s, 1, 1024))]
    pub threads: Option<usize>,
    /// Run on the GPU when one is available.
    #[arg(long)]
    pub cuda: bool,
}

impl NetArgs {
    /// Sets libtorch's thread count and returns the device asked for.
    pub(crate) fn device(&self) -> Device {
        let threads = self
            .threads
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
        mesa_xfeat::set_cpu_threads(threads);
        if self.cuda {
            Device::cuda_if_available()
        } else {
            Device::Cpu
        }
    }

    /// Loads XFeat as asked.
    pub(crate) fn load(&self) -> anyhow::Result<XFeat> {
        Ok(XFeat::load(self.weights.as_deref(), self.device())?)
    }
}

/// Reads a PNG/JPEG as RGB8 (strict: errors name the file and count as the user's input).
pub(crate) fn load_rgb(path: &Path) -> anyhow::Result<RgbImage> {
    Ok(mesa::load_rgb(path)?)
}

/// Writes `value` as JSON to `path`.
pub(crate) fn write_json<T: Serialize>(path: &Path, value: &T) -> anyhow::Result<()> {
    let file =
        std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    let mut w = std::io::BufWriter::new(file);
    serde_json::to_writer(&mut w, value).with_context(|| format!("writing {}", path.display()))?;
    std::io::Write::flush(&mut w).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

#[derive(Serialize)]
struct FeaturesJson {
    keypoints: Vec<[f32; 3]>,
    descriptors: Vec<Vec<f32>>,
    width: u32,
    height: u32,
}

/// Runs `mesa features`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let image = load_rgb(&args.image)?;
    let xfeat = args.net.load()?;
    let f = xfeat.detect_and_compute(&image, args.top_k)?;
    let json = FeaturesJson {
        keypoints: f
            .keypoints
            .iter()
            .zip(&f.scores)
            .map(|(p, &s)| [p[0], p[1], s])
            .collect(),
        descriptors: f.descriptor_rows()?.iter().map(|r| r.to_vec()).collect(),
        width: image.width(),
        height: image.height(),
    };
    write_json(&args.out, &json)?;
    tracing::info!(keypoints = json.keypoints.len(), out = %args.out.display(), "features written");
    Ok(())
}
