//! The segmenter used when no masks are given: SAM (MobileSAM's automatic mask generator, what
//! the paper uses) or the built-in multi-scale Felzenszwalb–Huttenlocher segmenter.

use std::path::PathBuf;

use mesa_core::{Segment, Size};
use mesa_segment::{Segmenter, SegmenterConfig};

/// Segmenters.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum SegmenterKind {
    /// MobileSAM "segment everything" (SAM's automatic mask generator); needs
    /// `weights/mobile_sam.safetensors` from `cargo xtask setup`.
    Sam,
    /// Built-in multi-scale Felzenszwalb–Huttenlocher segments (no weights).
    Builtin,
}

/// Segmenter options shared by `mesa segment`, `mesa match` and `mesa batch`.
#[derive(clap::Args, Debug, Clone)]
pub struct SegmenterOptions {
    /// Segmenter for images without masks: `sam` (MobileSAM automatic mask generator, as in the
    /// paper; the default when its weights are installed) or `builtin` (Felzenszwalb–Huttenlocher,
    /// no weights; the default otherwise). Ignored for images whose masks are given.
    #[arg(long, value_enum)]
    pub segmenter: Option<SegmenterKind>,
    /// SAM: prompt points per side of the grid (SAM's default 32; 16 is about 4× faster).
    #[arg(long, default_value_t = 32, value_parser = clap::value_parser!(u32).range(1..=128))]
    pub sam_points_per_side: u32,
    /// SAM weights (safetensors). Default: $MESA_WEIGHTS_DIR/mobile_sam.safetensors, else
    /// <project>/weights/mobile_sam.safetensors (made by `cargo xtask setup`).
    #[arg(long)]
    pub sam_weights: Option<PathBuf>,
}

impl SegmenterOptions {
    /// The segmenter asked for, or the default: SAM when its weights file exists, else built-in.
    pub fn kind(&self) -> SegmenterKind {
        self.segmenter.unwrap_or_else(|| {
            if sam_weights_present(self.sam_weights.as_deref()) {
                SegmenterKind::Sam
            } else {
                SegmenterKind::Builtin
            }
        })
    }

    /// Loads the segmenter for masks in `graph_frame`.
    pub fn load(&self, graph_frame: Size, device: tch::Device) -> anyhow::Result<Box<dyn Segment>> {
        Ok(match self.kind() {
            SegmenterKind::Builtin => Box::new(Segmenter::new(SegmenterConfig {
                graph_frame,
                ..SegmenterConfig::default()
            })),
            SegmenterKind::Sam => {
                let options = mesa_sam::AmgOptions {
                    points_per_side: self.sam_points_per_side as usize,
                    ..mesa_sam::AmgOptions::default()
                };
                Box::new(mesa_sam::SamSegmenter::load(
                    self.sam_weights.as_deref(),
                    device,
                    options,
                    graph_frame,
                )?)
            }
        })
    }

    /// A short tag of the settings that change the masks (for mask caches).
    pub fn cache_tag(&self, graph_frame: Size) -> String {
        match self.kind() {
            SegmenterKind::Builtin => {
                format!("builtin-{}x{}", graph_frame.width, graph_frame.height)
            }
            SegmenterKind::Sam => format!(
                "sam{}-{}x{}",
                self.sam_points_per_side, graph_frame.width, graph_frame.height
            ),
        }
    }
}

fn sam_weights_present(explicit: Option<&std::path::Path>) -> bool {
    mesa_sam::resolve_weights_path(explicit).is_file()
}
