//! The segmenter options of `mesa segment`, `mesa match` and `mesa batch`: SAM (MobileSAM's
//! automatic mask generator, what the paper uses) or the built-in multi-scale
//! Felzenszwalb–Huttenlocher segmenter (`mesa::SegmenterOptions`).

use std::path::PathBuf;

use mesa::{SegmenterKind, SegmenterOptions};

/// Segmenter options shared by `mesa segment`, `mesa match` and `mesa batch`.
#[derive(clap::Args, Debug, Clone)]
pub struct SegmenterArgs {
    /// Segmenter for images without masks: `sam` (MobileSAM automatic mask generator, as in the
    /// paper; the default when its weights are installed) or `builtin` (Felzenszwalb–Huttenlocher,
    /// no weights; the default otherwise). Ignored for images whose masks are given.
    #[arg(long, value_enum)]
    pub segmenter: Option<SegmenterKind>,
    /// SAM: `exact` (SAM's full grid of --sam-points-per-side², the reference's masks; the
    /// default) or `fast` (a coarse grid, then prompts where no mask covers the image yet;
    /// about 6× faster, fewer areas matched).
    #[arg(long, default_value_t = mesa::defaults::SAM_MODE)]
    pub sam_mode: mesa_sam::SamMode,
    /// SAM, exact mode: prompt points per side of the grid (SAM's default 32).
    #[arg(long, default_value_t = mesa::defaults::SAM_POINTS_PER_SIDE,
          value_parser = clap::value_parser!(u32).range(1..=128))]
    pub sam_points_per_side: u32,
    /// SAM weights (safetensors). Default: `mobile_sam.safetensors` looked up in
    /// $MESA_WEIGHTS_DIR, $MESA_HOME/weights, the XDG data folder, next to the executable and
    /// the project's `weights/` (see `mesa doctor`).
    #[arg(long)]
    pub sam_weights: Option<PathBuf>,
}

impl SegmenterArgs {
    /// The library's segmenter options.
    pub fn options(&self) -> SegmenterOptions {
        SegmenterOptions {
            kind: self.segmenter,
            sam_points_per_side: self.sam_points_per_side,
            sam_mode: self.sam_mode,
            sam_weights: self.sam_weights.clone(),
        }
    }
}
