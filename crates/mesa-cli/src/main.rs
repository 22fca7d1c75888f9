//! `mesa`: area matching from the command line. Exit codes: 0 ok, 2 bad input or usage, 1 internal.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[cfg(feature = "torch")]
mod atomic_out;
#[cfg(feature = "torch")]
mod cmd_batch;
mod cmd_crop;
#[cfg(feature = "torch")]
mod cmd_doctor;
#[cfg(feature = "torch")]
mod cmd_features;
mod cmd_graph;
mod cmd_masks;
#[cfg(feature = "torch")]
mod cmd_match;
#[cfg(feature = "torch")]
mod cmd_points;
mod cmd_segment;
mod exit;
#[cfg(feature = "torch")]
mod pair_runner;
#[cfg(feature = "torch")]
mod progress;
#[cfg(feature = "torch")]
mod segmenters;
#[cfg(feature = "torch")]
mod viz;

pub use exit::Internal;

/// First 16 hex digits of the SHA-256 of `bytes` (cache keys of image contents).
pub fn content_hash(bytes: &[u8]) -> String {
    use sha2::Digest;
    let digest = sha2::Sha256::digest(bytes);
    digest.iter().take(8).map(|b| format!("{b:02x}")).collect()
}

/// MESA area matching (Rust).
#[derive(Parser, Debug)]
#[command(name = "mesa", version, about)]
struct Cli {
    /// More logging (-v: info with stage timings, -vv: debug with every span's time on close).
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    verbose: u8,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Load a mask file (any supported format), validate it and print a summary.
    Masks(cmd_masks::Args),
    /// Segment an image (SAM's automatic mask generator, or the built-in segmenter); writes COCO
    /// RLE JSON.
    Segment(cmd_segment::Args),
    /// Build the Area Graph of one image.
    Graph(cmd_graph::Args),
    /// Cut every area match of a `mesa match` output into crop PNGs + manifest.json (for an
    /// external point matcher).
    Crop(cmd_crop::CropArgs),
    /// Map an external matcher's crop-frame matches back to image frames (with a `mesa crop`
    /// manifest), merged and de-duplicated.
    Lift(cmd_crop::LiftArgs),
    /// Match the areas of two images (MESA), optionally with A2PM point matches.
    #[cfg(feature = "torch")]
    Match(Box<cmd_match::Args>),
    /// Match many pairs (`mesa match` per line of a pairs file); resumable, sharded, parallel;
    /// `--merge DIR` joins the summaries of shards that shared DIR.
    #[cfg(feature = "torch")]
    Batch(Box<cmd_batch::Args>),
    /// XFeat keypoints and descriptors of one image.
    #[cfg(feature = "torch")]
    Features(cmd_features::Args),
    /// Full-image XFeat point matching, LighterGlue or mutual NN (the plain-XFeat baselines).
    #[cfg(feature = "torch")]
    Points(cmd_points::Args),
    /// Where libtorch, the weights and the similarity model are found (exit 1 when one is
    /// missing).
    #[cfg(feature = "torch")]
    Doctor(cmd_doctor::Args),
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() {
                ExitCode::from(2)
            } else {
                ExitCode::SUCCESS
            };
        }
    };
    init_tracing(cli.verbose);
    let result = match cli.command {
        Command::Masks(a) => cmd_masks::run(a),
        Command::Segment(a) => cmd_segment::run(a),
        Command::Graph(a) => cmd_graph::run(a),
        Command::Crop(a) => cmd_crop::run_crop(a),
        Command::Lift(a) => cmd_crop::run_lift(a),
        #[cfg(feature = "torch")]
        Command::Match(a) => cmd_match::run(*a),
        #[cfg(feature = "torch")]
        Command::Batch(a) => cmd_batch::run(*a),
        #[cfg(feature = "torch")]
        Command::Features(a) => cmd_features::run(a),
        #[cfg(feature = "torch")]
        Command::Points(a) => cmd_points::run(a),
        #[cfg(feature = "torch")]
        Command::Doctor(a) => cmd_doctor::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", exit::report(&e));
            ExitCode::from(exit::code_for(&e))
        }
    }
}

fn init_tracing(verbose: u8) {
    let default = match verbose {
        0 => "warn",
        1 => "info",
        _ => "debug",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    // -vv also reports every span's busy/idle time when it closes (per-stage timings).
    let span_events = if verbose >= 2 {
        tracing_subscriber::fmt::format::FmtSpan::CLOSE
    } else {
        tracing_subscriber::fmt::format::FmtSpan::NONE
    };
    // Colour codes only for a person at a terminal: none in pipes and log files, nor when
    // `NO_COLOR` is set to anything but the empty string (https://no-color.org).
    let no_color = std::env::var_os("NO_COLOR").is_some_and(|v| !v.is_empty());
    let ansi = !no_color && std::io::IsTerminal::is_terminal(&std::io::stderr());
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_span_events(span_events)
        .with_writer(std::io::stderr)
        .with_ansi(ansi)
        .try_init();
}
