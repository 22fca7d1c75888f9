//! Where `mesa batch` writes each pair, whether `--resume` may keep a pair's output, and the
//! clean-up of the temporary files a killed run left.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use crate::atomic_out::temporary_target;

use super::pairs_file::PairSpec;

/// Output file of a pair.
pub fn output_path(out_dir: &Path, pair: &PairSpec) -> PathBuf {
    line_output_path(out_dir, pair.line)
}

/// Output file of the pair on line `line`: `pair_<line>.json`.
pub fn line_output_path(out_dir: &Path, line: usize) -> PathBuf {
    out_dir.join(format!("pair_{line:05}.json"))
}

/// What a pair's output file holds.
#[derive(Debug, PartialEq)]
pub enum Verdict {
    /// Complete, and made from this pair with these options.
    Finished,
    /// No file.
    Missing,
    /// A file that cannot be reused, and why.
    Stale(String),
}

/// Whether the output file at `path` is complete and holds the pair key `key`.
pub fn check_output(path: &Path, key: &str) -> Verdict {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Verdict::Missing,
        Err(e) => return Verdict::Stale(format!("cannot be read ({e})")),
    };
    if text.trim().is_empty() {
        return Verdict::Stale("is empty".into());
    }
    let file = match mesa::MatchFile::from_json_str(&text, path) {
        Ok(f) => f,
        Err(e) => return Verdict::Stale(format!("is not a complete match file ({e})")),
    };
    match file.batch_key.as_deref() {
        None => Verdict::Stale("has no batch_key (not written by this mesa batch)".into()),
        Some(k) if k != key => {
            Verdict::Stale("was made from other inputs or options (batch_key differs)".into())
        }
        Some(_) => Verdict::Finished,
    }
}

/// The output file that the temporary file named `name` was writing: a
/// [`crate::atomic_out::temporary_path`] of any process, or `<target>.tmp` (the temporaries of
/// earlier versions of `mesa batch`).
fn temporary_file_target(name: &str) -> Option<String> {
    temporary_target(name).or_else(|| name.strip_suffix(".tmp").map(str::to_string))
}

/// Removes the temporary files a killed run left in `out_dir`: those of every `pair_*` and
/// `batch_summary*` file (`lines` = `None`), or only those of `lines` and of `summary` (a shard:
/// other shards writing into the same folder keep theirs). Returns how many it removed.
pub fn remove_stale_temporaries(out_dir: &Path, lines: Option<&[usize]>, summary: &Path) -> usize {
    let own: Option<BTreeSet<PathBuf>> = lines.map(|lines| {
        lines
            .iter()
            .map(|&l| line_output_path(out_dir, l))
            .chain([summary.to_path_buf()])
            .collect()
    });
    let is_stale = |name: &str| {
        temporary_file_target(name).is_some_and(|target| match &own {
            Some(own) => own.contains(&out_dir.join(target)),
            None => target.starts_with("pair_") || target.starts_with("batch_summary"),
        })
    };
    let candidates: Vec<PathBuf> = std::fs::read_dir(out_dir)
        .map(|it| {
            it.filter_map(Result::ok)
                .filter(|e| is_stale(&e.file_name().to_string_lossy()))
                .map(|e| e.path())
                .collect()
        })
        .unwrap_or_default();
    let mut removed = 0;
    for p in candidates {
        if p.is_file() {
            match std::fs::remove_file(&p) {
                Ok(()) => removed += 1,
                Err(e) => eprintln!("batch: cannot remove stale {}: {e}", p.display()),
            }
        }
    }
    removed
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::atomic_out::scratch_dir;
    use crate::atomic_out::temporary_path;
    use crate::cmd_batch::summary::summary_path;

    #[test]
    fn outputs_are_kept_only_when_complete_and_keyed() {
        let dir = scratch_dir("batch-verdict");
        let p = dir.join("pair_00001.json");
        assert_eq!(check_output(&p, "k"), Verdict::Missing);
        let info = |path: &str| mesa::ImageInfo {
            path: path.into(),
            width: 640,
            height: 480,
        };
        let mut file = mesa::MatchFile::new(
            info("a.png"),
            info("b.png"),
            "learned",
            Vec::new(),
            mesa::PairStats::default(),
        );
        file.batch_key = Some("k".into());
        let json = file.to_json_string();
        std::fs::write(&p, &json).unwrap();
        assert_eq!(check_output(&p, "k"), Verdict::Finished);
        assert!(matches!(check_output(&p, "other"), Verdict::Stale(w) if w.contains("other")));
        std::fs::write(&p, &json[..json.len() / 2]).unwrap();
        assert!(matches!(check_output(&p, "k"), Verdict::Stale(w) if w.contains("JSON")));
        std::fs::write(&p, "").unwrap();
        assert!(matches!(check_output(&p, "k"), Verdict::Stale(w) if w.contains("empty")));
        file.batch_key = None;
        std::fs::write(&p, file.to_json_string()).unwrap();
        assert!(matches!(check_output(&p, "k"), Verdict::Stale(w) if w.contains("batch_key")));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn stale_temporaries_of_own_lines_only() {
        let dir = scratch_dir("batch-tmp");
        // Temporaries of another (killed) process, and of an earlier mesa batch (`.json.tmp`).
        let t = |l: usize| dir.join(format!("pair_{l:05}.tmp99999999.json"));
        let legacy = |l: usize| dir.join(format!("pair_{l:05}.json.tmp"));
        for l in [1, 2, 3] {
            std::fs::write(t(l), "x").unwrap();
        }
        std::fs::write(legacy(3), "x").unwrap();
        std::fs::write(dir.join("keep.tmp"), "x").unwrap();
        std::fs::write(dir.join("keep.tmp1.json"), "x").unwrap();
        std::fs::write(line_output_path(&dir, 2), "{}").unwrap();
        let summary = summary_path(&dir, Some((0, 2)));
        std::fs::write(temporary_path(&summary), "x").unwrap();
        assert_eq!(remove_stale_temporaries(&dir, Some(&[1, 3]), &summary), 4);
        assert!(t(2).exists() && !t(1).exists() && !t(3).exists() && !legacy(3).exists());
        assert!(!temporary_path(&summary).exists());
        std::fs::write(temporary_path(&summary_path(&dir, None)), "x").unwrap();
        std::fs::write(legacy(4), "x").unwrap();
        assert_eq!(remove_stale_temporaries(&dir, None, &summary), 3);
        assert!(dir.join("keep.tmp").exists() && dir.join("keep.tmp1.json").exists());
        assert!(
            line_output_path(&dir, 2).exists(),
            "an output is no temporary"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
