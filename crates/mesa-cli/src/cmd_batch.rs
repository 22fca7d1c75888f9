//! `mesa batch --pairs FILE --out-dir DIR`: `mesa match` over many pairs.
//!
//! The pairs file has one pair per line: `IMG0 IMG1 [MASKS0 MASKS1]`, whitespace-separated,
//! relative paths taken from the pairs file's folder; blank lines and `#` comments are ignored.
//! Each finished pair is written atomically (temporary file + rename) to
//! `DIR/pair_<line>.json`, so a kill loses nothing that was finished and `--resume` skips every
//! pair whose file exists. A pair that fails is reported (which pair, why) and skipped; the run
//! goes on and exits 2 at the end when any pair failed. `DIR/batch_summary.json` lists the done,
//! skipped and failed pairs. Images without masks are segmented once each: their masks are kept
//! in `DIR/masks/` under the image file's content hash (and reused by `--resume`).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use anyhow::{bail, Context};
use serde::Serialize;

use crate::cmd_match::{MatchOptions, Pipeline};

/// Arguments of `mesa batch`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Pairs file: `IMG0 IMG1 [MASKS0 MASKS1]` per line.
    #[arg(long)]
    pub pairs: PathBuf,
    /// Output folder (created).
    #[arg(long)]
    pub out_dir: PathBuf,
    /// Worker threads, each with its own pipeline.
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// Process only shard i of n (pairs whose index ≡ i mod n), as `i/n`.
    #[arg(long)]
    pub shard: Option<String>,
    /// Skip pairs whose output file exists.
    #[arg(long)]
    pub resume: bool,
    /// Folder of the segmented images' masks (default: `OUT_DIR/masks`); runs that share it
    /// segment each image once.
    #[arg(long)]
    pub mask_cache: Option<PathBuf>,
    /// Matcher options (as `mesa match`).
    #[command(flatten)]
    pub options: MatchOptions,
}

/// One line of the pairs file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PairSpec {
    /// 1-based line number in the pairs file (the pair's name).
    pub line: usize,
    /// First image.
    pub image0: PathBuf,
    /// Second image.
    pub image1: PathBuf,
    /// Optional masks of both images.
    pub masks: Option<(PathBuf, PathBuf)>,
}

/// Parses a pairs file's text; relative paths are joined to `base`.
pub fn parse_pairs(text: &str, base: &Path, file: &Path) -> anyhow::Result<Vec<PairSpec>> {
    let mut pairs = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split_whitespace().collect();
        let p = |s: &str| {
            let path = PathBuf::from(s);
            if path.is_absolute() {
                path
            } else {
                base.join(path)
            }
        };
        let masks = match fields.len() {
            2 => None,
            4 => Some((p(fields[2]), p(fields[3]))),
            n => bail!(
                "{}:{}: expected `IMG0 IMG1 [MASKS0 MASKS1]`, found {n} fields",
                file.display(),
                i + 1
            ),
        };
        pairs.push(PairSpec {
            line: i + 1,
            image0: p(fields[0]),
            image1: p(fields[1]),
            masks,
        });
    }
    if pairs.is_empty() {
        bail!("{}: no pairs", file.display());
    }
    Ok(pairs)
}

/// Parses `i/n`.
pub fn parse_shard(s: &str) -> anyhow::Result<(usize, usize)> {
    let (i, n) = s
        .split_once('/')
        .with_context(|| format!("--shard {s}: expected i/n"))?;
    let i: usize = i
        .trim()
        .parse()
        .with_context(|| format!("--shard {s}: bad index"))?;
    let n: usize = n
        .trim()
        .parse()
        .with_context(|| format!("--shard {s}: bad count"))?;
    if n == 0 || i >= n {
        bail!("--shard {s}: need 0 ≤ i < n");
    }
    Ok((i, n))
}

/// Output file of a pair.
pub fn output_path(out_dir: &Path, pair: &PairSpec) -> PathBuf {
    out_dir.join(format!("pair_{:05}.json", pair.line))
}

/// Writes `contents` to `path` atomically (temporary file in the same folder, then rename).
pub fn write_atomic(path: &Path, contents: &str) -> anyhow::Result<()> {
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, contents).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path)
        .with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))
}

#[derive(Serialize, Default)]
struct Summary {
    done: Vec<usize>,
    skipped: Vec<usize>,
    failed: Vec<Failure>,
}

#[derive(Serialize)]
struct Failure {
    line: usize,
    image0: String,
    image1: String,
    error: String,
}

/// Runs `mesa batch`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&args.pairs)
        .with_context(|| format!("reading {}", args.pairs.display()))?;
    let base = args
        .pairs
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default();
    let mut pairs = parse_pairs(&text, &base, &args.pairs)?;
    if let Some(s) = &args.shard {
        let (i, n) = parse_shard(s)?;
        pairs = pairs
            .into_iter()
            .enumerate()
            .filter(|(k, _)| k % n == i)
            .map(|(_, p)| p)
            .collect();
    }
    std::fs::create_dir_all(&args.out_dir)
        .with_context(|| format!("creating {}", args.out_dir.display()))?;
    let summary = Mutex::new(Summary::default());
    let todo: Vec<&PairSpec> = pairs
        .iter()
        .filter(|p| {
            let skip = args.resume && output_path(&args.out_dir, p).exists();
            if skip {
                if let Ok(mut s) = summary.lock() {
                    s.skipped.push(p.line);
                }
            }
            !skip
        })
        .collect();
    let total = todo.len();
    eprintln!(
        "batch: {} pairs to match ({} skipped as finished)",
        total,
        pairs.len() - total
    );
    let next = AtomicUsize::new(0);
    let finished = AtomicUsize::new(0);
    let jobs = args.jobs.max(1).min(total.max(1));
    let setup_error: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| {
                let mut pipeline = match Pipeline::new(&args.options) {
                    Ok(p) => p.with_mask_cache(
                        args.mask_cache
                            .clone()
                            .unwrap_or_else(|| args.out_dir.join("masks")),
                    ),
                    Err(e) => {
                        if let Ok(mut slot) = setup_error.lock() {
                            slot.get_or_insert(e);
                        }
                        return;
                    }
                };
                loop {
                    let k = next.fetch_add(1, Ordering::SeqCst);
                    let Some(pair) = todo.get(k) else { break };
                    let masks = pair.masks.as_ref().map(|(a, b)| (a.as_path(), b.as_path()));
                    let outcome = pipeline
                        .run_pair(&pair.image0, &pair.image1, masks)
                        .and_then(|out| {
                            write_atomic(&output_path(&args.out_dir, pair), &out.json).map(|_| out)
                        });
                    let n = finished.fetch_add(1, Ordering::SeqCst) + 1;
                    let Ok(mut s) = summary.lock() else { break };
                    match outcome {
                        Ok(out) => {
                            eprintln!(
                                "[{n}/{total}] line {}: {} matches ({:.0} ms)",
                                pair.line,
                                out.result.matches.len(),
                                out.result
                                    .stats
                                    .timings_ms
                                    .get("total")
                                    .copied()
                                    .unwrap_or(0.0)
                            );
                            s.done.push(pair.line);
                        }
                        Err(e) => {
                            eprintln!(
                                "[{n}/{total}] line {} FAILED ({} / {}): {e:#}",
                                pair.line,
                                pair.image0.display(),
                                pair.image1.display()
                            );
                            s.failed.push(Failure {
                                line: pair.line,
                                image0: pair.image0.display().to_string(),
                                image1: pair.image1.display().to_string(),
                                error: format!("{e:#}"),
                            });
                        }
                    }
                }
            });
        }
    });
    if let Some(e) = setup_error.into_inner().ok().flatten() {
        return Err(e);
    }
    let mut s = summary
        .into_inner()
        .map_err(|_| crate::Internal("a worker panicked".into()))?;
    s.done.sort_unstable();
    s.skipped.sort_unstable();
    s.failed.sort_by_key(|f| f.line);
    let json = serde_json::to_string_pretty(&s).map_err(|e| crate::Internal(e.to_string()))?;
    write_atomic(&args.out_dir.join("batch_summary.json"), &(json + "\n"))?;
    eprintln!(
        "batch: {} done, {} skipped, {} failed",
        s.done.len(),
        s.skipped.len(),
        s.failed.len()
    );
    if !s.failed.is_empty() {
        bail!(
            "{} of {} pairs failed (see {})",
            s.failed.len(),
            total,
            args.out_dir.join("batch_summary.json").display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairs_file_parses_with_comments_and_masks() {
        let text = "# header\na.png b.png\n\n/abs/c.png d.png m0.json m1.json # trailing\n";
        let pairs = parse_pairs(text, Path::new("/base"), Path::new("pairs.txt")).unwrap();
        assert_eq!(pairs.len(), 2);
        assert_eq!(pairs[0].line, 2);
        assert_eq!(pairs[0].image0, PathBuf::from("/base/a.png"));
        assert_eq!(pairs[1].image0, PathBuf::from("/abs/c.png"));
        assert_eq!(
            pairs[1].masks,
            Some((
                PathBuf::from("/base/m0.json"),
                PathBuf::from("/base/m1.json")
            ))
        );
    }

    #[test]
    fn bad_pairs_lines_name_file_and_line() {
        let e = parse_pairs("a.png\n", Path::new("."), Path::new("p.txt"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("p.txt:1"), "{e}");
        assert!(parse_pairs("# only comments\n", Path::new("."), Path::new("p.txt")).is_err());
    }

    #[test]
    fn shards_partition() {
        assert_eq!(parse_shard("1/3").unwrap(), (1, 3));
        assert!(parse_shard("3/3").is_err());
        assert!(parse_shard("x").is_err());
    }

    #[test]
    fn atomic_write_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("mesa-batch-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("pair_00001.json");
        write_atomic(&p, "{}\n").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "{}\n");
        assert!(!p.with_extension("json.tmp").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
