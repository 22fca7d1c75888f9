//! `batch_summary.json` (or a shard's `batch_summary.shard-<i>-of-<n>.json`): the done, kept and
//! failed lines of a run, the exit code they give, and `mesa batch --merge`, which joins the
//! shard summaries.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::atomic_out::write_atomic;
use crate::exit::InputContext;
use crate::Internal;

use super::pairs_file::{BadLine, PairSpec};

/// `batch_summary.json` (or a shard's part of it).
#[derive(Serialize, Deserialize, Default, Debug, Clone, PartialEq)]
pub struct Summary {
    /// The pairs file (real path).
    pairs_file: String,
    /// Content hash of the pairs file.
    pairs_hash: String,
    /// Hash of the options that change results (see [`super::key::options_key`]).
    options_key: String,
    /// Which shard this summary covers (absent: every line).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    shard: Option<ShardInfo>,
    /// Lines matched by this run.
    done: Vec<usize>,
    /// Lines whose verified output was kept (`--resume`).
    skipped: Vec<usize>,
    /// Lines that failed.
    failed: Vec<Failure>,
}

/// Which shard a summary covers.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
struct ShardInfo {
    index: usize,
    count: usize,
}

/// A line that failed, and why.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct Failure {
    line: usize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    image0: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    image1: Option<String>,
    /// A malformed line as written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    text: Option<String>,
    error: String,
    /// A panic or another internal error (not the input's fault).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    internal: bool,
}

impl Failure {
    /// The pair `pair` failed with `error` (`internal`: a panic or another internal error).
    pub fn of_pair(pair: &PairSpec, error: String, internal: bool) -> Self {
        Self {
            line: pair.line,
            image0: Some(pair.image0.display().to_string()),
            image1: Some(pair.image1.display().to_string()),
            text: None,
            error,
            internal,
        }
    }

    /// A malformed line of the pairs file (the input's fault).
    pub fn of_bad_line(bad: &BadLine) -> Self {
        Self {
            line: bad.line,
            image0: None,
            image1: None,
            text: Some(bad.text.clone()),
            error: bad.error.clone(),
            internal: false,
        }
    }

    /// What went wrong.
    pub fn error(&self) -> &str {
        &self.error
    }
}

impl Summary {
    /// An empty summary of the run over the pairs file `pairs_file` (real path) with content
    /// hash `pairs_hash`, under `options_key`, of shard `shard` = `(i, n)` or of every line.
    pub fn new(
        pairs_file: String,
        pairs_hash: String,
        options_key: String,
        shard: Option<(usize, usize)>,
    ) -> Self {
        Self {
            pairs_file,
            pairs_hash,
            options_key,
            shard: shard.map(|(index, count)| ShardInfo { index, count }),
            ..Self::default()
        }
    }

    /// Line `line` was matched.
    pub fn add_done(&mut self, line: usize) {
        self.done.push(line);
    }

    /// Line `line`'s verified output was kept.
    pub fn add_skipped(&mut self, line: usize) {
        self.skipped.push(line);
    }

    /// A line failed.
    pub fn add_failure(&mut self, failure: Failure) {
        self.failed.push(failure);
    }

    /// Every line the summary reports on (done, skipped or failed).
    pub fn reported_lines(&self) -> BTreeSet<usize> {
        self.done
            .iter()
            .chain(&self.skipped)
            .copied()
            .chain(self.failed.iter().map(|f| f.line))
            .collect()
    }

    /// `N done, M skipped, K failed`.
    pub fn tally(&self) -> String {
        format!(
            "{} done, {} skipped, {} failed",
            self.done.len(),
            self.skipped.len(),
            self.failed.len()
        )
    }

    /// Sorts every list by line (workers finish in any order).
    pub fn sort(&mut self) {
        self.done.sort_unstable();
        self.skipped.sort_unstable();
        self.failed.sort_by_key(|f| f.line);
    }

    /// Writes the summary to `path` atomically (pretty JSON).
    pub fn write(&self, path: &Path) -> anyhow::Result<()> {
        let json = serde_json::to_string_pretty(self).map_err(|e| Internal(e.to_string()))?;
        write_atomic(path, (json + "\n").as_bytes())
    }

    /// Ok when every line finished; else the error that gives the exit code (1 when any failure
    /// was internal, else 2).
    pub fn outcome(&self, path: &Path) -> anyhow::Result<()> {
        if self.failed.is_empty() {
            return Ok(());
        }
        let lines = self.done.len() + self.skipped.len() + self.failed.len();
        let message = format!(
            "{} of {lines} lines failed (see {})",
            self.failed.len(),
            path.display()
        );
        if self.failed.iter().any(|f| f.internal) {
            Err(Internal(message).into())
        } else {
            // Every failure was a pair's input (a bad image, mask file or line).
            Err(crate::exit::UserInput(message).into())
        }
    }
}

/// The summary file of a run (`shard` = `(i, n)`).
pub fn summary_path(out_dir: &Path, shard: Option<(usize, usize)>) -> PathBuf {
    match shard {
        None => out_dir.join("batch_summary.json"),
        Some((i, n)) => out_dir.join(format!("batch_summary.shard-{i}-of-{n}.json")),
    }
}

/// `(i, n)` of a file named `batch_summary.shard-<i>-of-<n>.json`.
fn parse_shard_summary_name(name: &str) -> Option<(usize, usize)> {
    let rest = name
        .strip_prefix("batch_summary.shard-")?
        .strip_suffix(".json")?;
    let (i, n) = rest.split_once("-of-")?;
    Some((i.parse().ok()?, n.parse().ok()?))
}

/// Joins the shard summaries `parts` (`(i, n, summary, file)`) into the summary of the whole
/// batch.
fn merge_summaries(parts: &[(usize, usize, Summary, PathBuf)]) -> anyhow::Result<Summary> {
    let Some((_, n, first, first_file)) = parts.first() else {
        crate::input_bail!("no shard summaries");
    };
    let counts: BTreeSet<usize> = parts.iter().map(|p| p.1).collect();
    if counts.len() > 1 {
        crate::input_bail!(
            "shard summaries of different shard counts ({}): remove the stale ones",
            counts
                .iter()
                .map(|c| format!("batch_summary.shard-*-of-{c}.json"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let present: BTreeSet<usize> = parts.iter().map(|p| p.0).collect();
    let missing: Vec<String> = (0..*n)
        .filter(|i| !present.contains(i))
        .map(|i| format!("batch_summary.shard-{i}-of-{n}.json"))
        .collect();
    if !missing.is_empty() {
        crate::input_bail!(
            "missing {} (run `mesa batch --shard i/{n}` for each)",
            missing.join(", ")
        );
    }
    let mut merged = Summary::new(
        first.pairs_file.clone(),
        first.pairs_hash.clone(),
        first.options_key.clone(),
        None,
    );
    let mut seen = BTreeSet::new();
    for (i, _, s, file) in parts {
        if s.shard.map(|x| (x.index, x.count)) != Some((*i, *n)) {
            crate::input_bail!(
                "{}: its `shard` field does not match its name",
                file.display()
            );
        }
        if s.pairs_hash != first.pairs_hash || s.pairs_file != first.pairs_file {
            crate::input_bail!(
                "{} and {} were made from different pairs files ({} vs {}); rerun the stale shard",
                file.display(),
                first_file.display(),
                s.pairs_file,
                first.pairs_file
            );
        }
        if s.options_key != first.options_key {
            crate::input_bail!(
                "{} and {} were made with different options; rerun the stale shard",
                file.display(),
                first_file.display()
            );
        }
        for line in s.reported_lines() {
            if !seen.insert(line) {
                crate::input_bail!("{}: line {line} is also in another shard", file.display());
            }
        }
        merged.done.extend(&s.done);
        merged.skipped.extend(&s.skipped);
        merged.failed.extend(s.failed.iter().cloned());
    }
    merged.sort();
    Ok(merged)
}

/// Runs `mesa batch --merge DIR`.
pub fn merge(dir: &Path) -> anyhow::Result<()> {
    let mut parts = Vec::new();
    for entry in std::fs::read_dir(dir).input_context(|| format!("reading {}", dir.display()))? {
        let entry = entry.input_context(|| format!("reading {}", dir.display()))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some((i, n)) = parse_shard_summary_name(&name) else {
            continue;
        };
        let path = entry.path();
        let text = std::fs::read_to_string(&path)
            .input_context(|| format!("reading {}", path.display()))?;
        let s: Summary = serde_json::from_str(&text)
            .input_context(|| format!("{}: not a mesa batch shard summary", path.display()))?;
        parts.push((i, n, s, path));
    }
    if parts.is_empty() {
        crate::input_bail!(
            "{}: no shard summaries (batch_summary.shard-<i>-of-<n>.json) to merge",
            dir.display()
        );
    }
    parts.sort_by_key(|p| (p.1, p.0));
    let merged =
        merge_summaries(&parts).input_context(|| format!("merging in {}", dir.display()))?;
    let file = summary_path(dir, None);
    merged.write(&file)?;
    eprintln!(
        "batch --merge: {} shards: {} -> {}",
        parts.len(),
        merged.tally(),
        file.display()
    );
    merged.outcome(&file)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shard_summary_names_read_back() {
        assert_eq!(
            parse_shard_summary_name("batch_summary.shard-1-of-3.json"),
            Some((1, 3))
        );
        assert_eq!(parse_shard_summary_name("batch_summary.json"), None);
        assert_eq!(
            parse_shard_summary_name("batch_summary.shard-1-of-3.json.tmp"),
            None
        );
        let tmp = crate::atomic_out::temporary_path(&summary_path(Path::new("/o"), Some((1, 3))));
        let tmp = tmp.file_name().unwrap().to_str().unwrap();
        assert_eq!(parse_shard_summary_name(tmp), None, "{tmp}");
        let p = summary_path(Path::new("/o"), Some((1, 3)));
        let name = p.file_name().unwrap().to_str().unwrap();
        assert_eq!(parse_shard_summary_name(name), Some((1, 3)));
        assert_eq!(
            summary_path(Path::new("/o"), None),
            Path::new("/o/batch_summary.json")
        );
    }

    #[test]
    fn merge_checks_shards_and_joins_them() {
        let part = |i: usize, n: usize, done: Vec<usize>, hash: &str| {
            let s = Summary {
                pairs_file: "/p.txt".into(),
                pairs_hash: hash.into(),
                options_key: "o".into(),
                shard: Some(ShardInfo { index: i, count: n }),
                done,
                ..Summary::default()
            };
            (i, n, s, PathBuf::from(format!("s{i}of{n}")))
        };
        let merged =
            merge_summaries(&[part(0, 2, vec![3, 1], "h"), part(1, 2, vec![2], "h")]).unwrap();
        assert_eq!(merged.done, vec![1, 2, 3]);
        assert_eq!(merged.shard, None);
        let e = merge_summaries(&[part(0, 2, vec![1], "h")]).unwrap_err();
        assert!(e.to_string().contains("shard-1-of-2"), "{e}");
        let e = merge_summaries(&[part(0, 2, vec![1], "h"), part(1, 2, vec![2], "x")]);
        assert!(e.unwrap_err().to_string().contains("different pairs files"));
        let e = merge_summaries(&[part(0, 2, vec![1], "h"), part(1, 2, vec![1], "h")]);
        assert!(e.unwrap_err().to_string().contains("also in another shard"));
        let e = merge_summaries(&[part(0, 1, vec![1], "h"), part(0, 2, vec![1], "h")]);
        assert!(e
            .unwrap_err()
            .to_string()
            .contains("different shard counts"));
    }
}
