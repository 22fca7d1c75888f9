//! The workers of `mesa batch`: each takes the next pair, keeps a verified output (`--resume`)
//! or matches it with its own pipeline, and records what became of it in the summary. A pair
//! that fails or panics is recorded and the worker goes on (a panic with a fresh pipeline); a
//! worker whose pipeline cannot be set up stops.

use std::any::Any;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use crate::atomic_out::write_atomic;
use crate::cmd_match::MatchOptions;
use crate::pair_runner::PairRunner;
use crate::progress::Progress;
use crate::Internal;

use super::key::pair_key;
use super::pairs_file::PairSpec;
use super::resume::{check_output, output_path, Verdict};
use super::summary::{Failure, Summary};

/// What every worker needs to know about the batch.
pub struct BatchJob<'a> {
    /// Matcher options.
    pub options: &'a MatchOptions,
    /// [`super::key::options_key`] of `options`.
    pub options_key: &'a str,
    /// Output folder.
    pub out_dir: &'a Path,
    /// Folder of the segmented images' masks.
    pub mask_cache: PathBuf,
    /// Keep verified outputs.
    pub resume: bool,
}

/// What the workers left besides the summary.
pub struct PoolOutcome {
    /// The first pipeline set-up error (a worker that met one stopped).
    pub setup_error: Option<anyhow::Error>,
    /// Pairs matched (not kept, not failed).
    pub matched: usize,
}

/// What became of one pair.
enum PairDone {
    /// Matched and written: match count and total milliseconds.
    Matched(usize, f64),
    /// Its verified output was kept.
    Kept,
}

/// One pair's work, when it did not fail.
enum PairOutcome {
    /// The pair is finished.
    Done(PairDone),
    /// The worker's pipeline could not be set up (the pair was not run).
    SetupFailed(anyhow::Error),
}

/// Records finished pairs in the summary and on the progress bar.
struct Recorder<'a> {
    summary: &'a Mutex<Summary>,
    finished: AtomicUsize,
    total: usize,
    progress: Progress,
}

impl Recorder<'_> {
    fn record(&self, pair: &PairSpec, outcome: Result<PairDone, Failure>) {
        let n = self.finished.fetch_add(1, Ordering::SeqCst) + 1;
        let total = self.total;
        let Ok(mut s) = self.summary.lock() else {
            return;
        };
        let line = match outcome {
            Ok(PairDone::Matched(count, ms)) => {
                s.add_done(pair.line);
                format!(
                    "[{n}/{total}] line {}: {count} matches ({ms:.0} ms)",
                    pair.line
                )
            }
            Ok(PairDone::Kept) => {
                s.add_skipped(pair.line);
                format!("[{n}/{total}] line {}: finished output kept", pair.line)
            }
            Err(f) => {
                let line = format!(
                    "[{n}/{total}] line {} FAILED ({} / {}): {}",
                    pair.line,
                    pair.image0.display(),
                    pair.image1.display(),
                    f.error()
                );
                s.add_failure(f);
                line
            }
        };
        self.progress.finish_item(&line);
    }
}

/// Runs the pairs `todo` on `jobs` workers (at most one per pair), recording each in `summary`.
/// Each worker lets libtorch use its share of the cores (jobs × threads ≤ cores).
pub fn run_pairs(
    job: &BatchJob,
    todo: &[&PairSpec],
    jobs: usize,
    summary: &Mutex<Summary>,
) -> PoolOutcome {
    let jobs = jobs.max(1).min(todo.len());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads_per_job = (cores / jobs.max(1)).max(1);
    if jobs > 1 {
        eprintln!("batch: {jobs} workers × {threads_per_job} libtorch threads ({cores} cores)");
    }
    let recorder = Recorder {
        summary,
        finished: AtomicUsize::new(0),
        total: todo.len(),
        progress: Progress::new(todo.len(), "batch"),
    };
    let next = AtomicUsize::new(0);
    let matched = AtomicUsize::new(0);
    let setup_error: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| {
                if jobs > 1 {
                    // Per calling thread for libtorch's OpenMP pool.
                    tch::set_num_threads(threads_per_job as i32);
                }
                let stopped_by = work(job, todo, &next, &matched, &recorder);
                if let (Some(e), Ok(mut slot)) = (stopped_by, setup_error.lock()) {
                    slot.get_or_insert(e);
                }
            });
        }
    });
    recorder.progress.finish();
    PoolOutcome {
        setup_error: setup_error.into_inner().ok().flatten(),
        matched: matched.into_inner(),
    }
}

/// One worker: takes pairs from `todo` (by `next`) until none is left or its pipeline cannot be
/// set up (returns that error).
fn work(
    job: &BatchJob,
    todo: &[&PairSpec],
    next: &AtomicUsize,
    matched: &AtomicUsize,
    recorder: &Recorder,
) -> Option<anyhow::Error> {
    // Built when the first pair needs it (a resumed, finished batch loads nothing); dropped and
    // built again after a panic.
    let mut pipeline: Option<PairRunner> = None;
    while let Some(&pair) = todo.get(next.fetch_add(1, Ordering::SeqCst)) {
        let outcome =
            match catch_unwind(AssertUnwindSafe(|| process_pair(job, pair, &mut pipeline))) {
                Ok(Ok(PairOutcome::Done(done))) => Ok(done),
                Ok(Ok(PairOutcome::SetupFailed(setup))) => {
                    // This worker cannot run pairs; the others (if any) go on, and pairs nobody ran
                    // are reported at the end.
                    let error = format!("setting up the pipeline: {}", crate::exit::report(&setup));
                    let internal = crate::exit::code_for(&setup) == 1;
                    recorder.record(pair, Err(Failure::of_pair(pair, error, internal)));
                    return Some(setup);
                }
                Ok(Err(e)) => {
                    let internal = crate::exit::code_for(&e) == 1;
                    Err(Failure::of_pair(pair, crate::exit::report(&e), internal))
                }
                Err(payload) => {
                    // The pipeline may be half-way through a pair: build a fresh one.
                    pipeline = None;
                    let error = format!("panicked: {}", panic_message(&*payload));
                    Err(Failure::of_pair(pair, error, true))
                }
            };
        if matches!(outcome, Ok(PairDone::Matched(..))) {
            matched.fetch_add(1, Ordering::SeqCst);
        }
        recorder.record(pair, outcome);
    }
    None
}

/// Keeps `pair`'s verified output (`--resume`) or matches it with `pipeline` (set up first when
/// there is none) and writes its output file.
fn process_pair(
    job: &BatchJob,
    pair: &PairSpec,
    pipeline: &mut Option<PairRunner>,
) -> anyhow::Result<PairOutcome> {
    let key = pair_key(job.options_key, pair)?;
    let out = output_path(job.out_dir, pair);
    if job.resume {
        match check_output(&out, &key) {
            Verdict::Finished => return Ok(PairOutcome::Done(PairDone::Kept)),
            Verdict::Missing => {}
            Verdict::Stale(why) => eprintln!(
                "batch: line {}: {} {why}; matching it again",
                pair.line,
                out.display()
            ),
        }
    }
    if pipeline.is_none() {
        match PairRunner::new(job.options) {
            Ok(p) => *pipeline = Some(p.with_mask_cache(job.mask_cache.clone())),
            Err(e) => return Ok(PairOutcome::SetupFailed(e)),
        }
    }
    let p = pipeline
        .as_ref()
        .ok_or_else(|| Internal("no pipeline".into()))?;
    inject_test_fault(pair);
    let masks = pair.masks.as_ref().map(|(a, b)| (a.as_path(), b.as_path()));
    let mut o = p.run_pair(&pair.image0, &pair.image1, masks)?;
    o.file.batch_key = Some(key);
    write_atomic(&out, o.file.to_json_string().as_bytes())?;
    Ok(PairOutcome::Done(PairDone::Matched(
        o.file.matches.len(),
        o.file.stats.total_ms(),
    )))
}

/// The message of a panic payload.
fn panic_message(payload: &(dyn Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(no message)".into())
}

/// Test-only fault injection, honoured by debug builds only (release builds ignore it):
/// `MESA_BATCH_TEST_PANIC=TEXT` makes every pair whose first image's path contains `TEXT` panic
/// in its worker, so tests can check that a panicking pair is reported and the batch goes on.
#[cfg_attr(not(debug_assertions), allow(unused_variables))]
fn inject_test_fault(pair: &PairSpec) {
    #[cfg(debug_assertions)]
    if let Some(text) = std::env::var_os("MESA_BATCH_TEST_PANIC") {
        let text = text.to_string_lossy();
        if !text.is_empty() && pair.image0.to_string_lossy().contains(&*text) {
            panic!(
                "MESA_BATCH_TEST_PANIC: injected panic for line {}",
                pair.line
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn panic_messages_of_str_and_string_payloads() {
        let p = catch_unwind(|| panic!("plain")).unwrap_err();
        assert_eq!(panic_message(&*p), "plain");
        let p = catch_unwind(|| panic!("formatted {}", 7)).unwrap_err();
        assert_eq!(panic_message(&*p), "formatted 7");
        let p = catch_unwind(|| std::panic::panic_any(7u8)).unwrap_err();
        assert_eq!(panic_message(&*p), "(no message)");
    }
}
