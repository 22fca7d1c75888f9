//! `mesa batch --pairs FILE --out-dir DIR`: `mesa match` over many pairs; `mesa batch --merge DIR`
//! joins the summaries of `--shard i/n` runs that shared `DIR`.
//!
//! The pairs file has one pair per line: `IMG0 IMG1 [MASKS0 MASKS1]`, whitespace-separated; a
//! path with spaces is written in double quotes (`"my dir/a.png"`, `\"` and `\\` inside quotes
//! stand for `"` and `\`). A `#` at the start of a line or after whitespace (outside quotes)
//! starts a comment; a `#` inside a path is part of it. Relative paths are taken from the folder
//! of the pairs file's real location (symbolic links resolved). A malformed line is reported as
//! a failed line of the batch; the other lines run.
//!
//! Each finished pair is written atomically (temporary file + rename, [`crate::atomic_out`]) to
//! `DIR/pair_<line>.json` with a `batch_key` field: a hash of the pair's paths, the contents of
//! its images and masks, and every option that changes results (`key.rs`). `--resume` skips a
//! pair only when its file parses and holds the pair's key; anything else (missing, empty,
//! half-written, made from other inputs or options, or from another pair after the pairs file
//! was edited) is computed again. Stale temporary files of the run's pairs are removed at the
//! start. A pair that fails or panics is reported (which pair, why) and the run goes on; the
//! summary (`DIR/batch_summary.json`, or `DIR/batch_summary.shard-<i>-of-<n>.json` with
//! `--shard`) lists the done, skipped and failed lines and is always written once the pairs
//! start. Exit: 0 when every line finished, 2 when any failed, 1 when any failure was internal
//! (a panic). Images without masks are segmented once each: their masks are kept in
//! `DIR/masks/` under the image file's content hash (and reused by `--resume`).
//!
//! Modules: `pairs_file` (the lexer and `--shard`), `key` (content keys), `resume` (output
//! files, their verdicts, stale temporaries), `summary` (summaries and `--merge`), `pool` (the
//! workers).

mod key;
mod pairs_file;
mod pool;
mod resume;
mod summary;

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use crate::cmd_match::MatchOptions;
use crate::exit::InputContext;
use crate::Internal;

use pairs_file::{Entry, PairSpec, PairsFile};
use pool::{BatchJob, PoolOutcome};
use summary::{Failure, Summary};

/// Arguments of `mesa batch`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Pairs file: `IMG0 IMG1 [MASKS0 MASKS1]` per line (paths with spaces in double quotes,
    /// `#` comments).
    #[arg(long, required_unless_present = "merge")]
    pub pairs: Option<PathBuf>,
    /// Output folder (created).
    #[arg(long, required_unless_present = "merge")]
    pub out_dir: Option<PathBuf>,
    /// Worker threads, each with its own pipeline; each lets libtorch use cores / jobs threads.
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// Process only shard i of n (the i-th of every n lines), as `i/n`; writes
    /// `batch_summary.shard-<i>-of-<n>.json`, so shards can share one output folder (join their
    /// summaries with `--merge`).
    #[arg(long, value_parser = pairs_file::parse_shard_arg)]
    pub shard: Option<(usize, usize)>,
    /// Skip pairs whose output file is complete and was made from the same inputs and options.
    #[arg(long)]
    pub resume: bool,
    /// Folder of the segmented images' masks (default: `OUT_DIR/masks`); runs that share it
    /// segment each image once.
    #[arg(long)]
    pub mask_cache: Option<PathBuf>,
    /// Join the shard summaries in DIR (`batch_summary.shard-<i>-of-<n>.json`, all n of them)
    /// into `DIR/batch_summary.json`; nothing is matched.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["pairs", "out_dir", "shard", "resume"])]
    pub merge: Option<PathBuf>,
    /// Matcher options (as `mesa match`).
    #[command(flatten)]
    pub options: MatchOptions,
}

/// Runs `mesa batch`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(dir) = &args.merge {
        return summary::merge(dir);
    }
    let (Some(pairs_path), Some(out_dir)) = (args.pairs.as_deref(), args.out_dir.as_deref()) else {
        crate::input_bail!("mesa batch: give --pairs FILE and --out-dir DIR, or --merge DIR");
    };
    let mut pairs = PairsFile::read(pairs_path)?;
    if let Some(shard) = args.shard {
        pairs.keep_shard(shard);
    }
    let options_key = key::options_key(&args.options)?;
    let summary_file = prepare_out_dir(out_dir, &pairs, args.shard)?;
    let (summary, todo) = start_summary(&pairs, options_key.clone(), args.shard);
    eprintln!(
        "batch: {} pairs{}",
        todo.len(),
        if args.resume {
            " (finished outputs are verified and kept)"
        } else {
            ""
        }
    );
    let job = BatchJob {
        options: &args.options,
        options_key: &options_key,
        out_dir,
        mask_cache: args
            .mask_cache
            .clone()
            .unwrap_or_else(|| out_dir.join("masks")),
        resume: args.resume,
    };
    let summary = Mutex::new(summary);
    let pool = pool::run_pairs(&job, &todo, args.jobs, &summary);
    let mut summary = summary
        .into_inner()
        .map_err(|_| Internal("the batch summary lock was poisoned".into()))?;
    report_pairs_not_run(&mut summary, &todo, &pool);
    summary.sort();
    summary.write(&summary_file)?;
    eprintln!("batch: {} -> {}", summary.tally(), summary_file.display());
    if let Some(e) = pool.setup_error {
        if pool.matched == 0 {
            // Nothing could run (a bad --config, a missing model): that error is the outcome.
            return Err(e);
        }
    }
    summary.outcome(&summary_file)
}

/// Creates `out_dir` and removes the temporary files a killed run left there (of this shard's
/// lines only, with `--shard`); returns the run's summary file.
fn prepare_out_dir(
    out_dir: &Path,
    pairs: &PairsFile,
    shard: Option<(usize, usize)>,
) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(out_dir).input_context(|| format!("creating {}", out_dir.display()))?;
    let summary_file = summary::summary_path(out_dir, shard);
    let lines: Vec<usize> = pairs.entries.iter().map(Entry::line).collect();
    let removed = resume::remove_stale_temporaries(
        out_dir,
        shard.is_some().then_some(lines.as_slice()),
        &summary_file,
    );
    if removed > 0 {
        eprintln!("batch: removed {removed} stale temporary file(s)");
    }
    Ok(summary_file)
}

/// The summary before any pair runs (malformed lines already failed, and said so) and the
/// pairs to run.
fn start_summary(
    pairs: &PairsFile,
    options_key: String,
    shard: Option<(usize, usize)>,
) -> (Summary, Vec<&PairSpec>) {
    let mut summary = Summary::new(
        pairs.real_path.display().to_string(),
        pairs.hash.clone(),
        options_key,
        shard,
    );
    let mut todo = Vec::new();
    for e in &pairs.entries {
        match e {
            Entry::Pair(p) => todo.push(p),
            Entry::Bad(b) => {
                eprintln!(
                    "batch: {} (reported as failed; the other lines run)",
                    b.error
                );
                summary.add_failure(Failure::of_bad_line(b));
            }
        }
    }
    (summary, todo)
}

/// Fails the pairs of `todo` that no worker reported on (every worker stopped before them).
fn report_pairs_not_run(summary: &mut Summary, todo: &[&PairSpec], pool: &PoolOutcome) {
    let reported = summary.reported_lines();
    for pair in todo.iter().filter(|p| !reported.contains(&p.line)) {
        let (why, internal) = match &pool.setup_error {
            Some(e) => (
                format!(
                    "not run: no worker could set up the pipeline ({})",
                    crate::exit::report(e)
                ),
                crate::exit::code_for(e) == 1,
            ),
            None => ("not run: every worker stopped".into(), true),
        };
        summary.add_failure(Failure::of_pair(pair, why, internal));
    }
}
