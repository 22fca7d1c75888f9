//! The `mesa batch` runs of `cargo xtask eval`: the pairs file it reads, the per-pair output
//! files it writes, and the scoring of those outputs against the GT.
//!
//! The file layout is `mesa batch`'s (documented in mesa-cli's `cmd_batch` module): one pair per line of
//! the pairs file (`IMG0 IMG1 [MASKS0 MASKS1]`, paths with spaces in double quotes), and the
//! output of the pair on 1-based line `n` in `DIR/pair_<n:05>.json` ([`pair_output_path`]).
//! [`write_pairs_file`] puts `items[i]` on line `i + 1` ([`line_of`]), so the output of every
//! item is found from its index alone.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result};
use mesa_eval::area::{evaluate_area_pair, AreaPairMetrics};

use super::points::{self, PointPair};
use super::{Args, EvalItem};

/// The 1-based line of `items[index]` in the pairs file of [`write_pairs_file`].
pub(super) fn line_of(index: usize) -> usize {
    index + 1
}

/// The per-pair output file of `mesa batch --out-dir out_dir` for the pair on (1-based) line
/// `line` of its pairs file: `out_dir/pair_<line:05>.json`. The plain-matcher runs
/// ([`points::run_plain`]) lay out their `mesa points` outputs the same way.
pub(super) fn pair_output_path(out_dir: &Path, line: usize) -> PathBuf {
    out_dir.join(format!("pair_{line:05}.json"))
}

/// One path as a field of a pairs-file line: as it is, or in double quotes (with `\` and `"`
/// escaped) when it holds whitespace or a `"`, or starts with `#`.
fn pairs_file_field(path: &Path) -> String {
    let s = path.display().to_string();
    if s.chars().any(|c| c.is_whitespace() || c == '"') || s.starts_with('#') {
        format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\""))
    } else {
        s
    }
}

/// Writes the pairs file of `items` for `mesa batch --pairs`: `items[i]` on line
/// [`line_of`]`(i)`, its masks after its images when it has them.
pub(super) fn write_pairs_file(items: &[EvalItem], path: &Path) -> Result<()> {
    let mut pairs = String::new();
    for it in items {
        let mut fields = vec![pairs_file_field(&it.image0), pairs_file_field(&it.image1)];
        if let Some((m0, m1)) = &it.masks {
            fields.extend([pairs_file_field(m0), pairs_file_field(m1)]);
        }
        let _ = writeln!(pairs, "{}", fields.join(" "));
    }
    std::fs::write(path, pairs).with_context(|| format!("writing {}", path.display()))
}

/// One `mesa batch` run of a set: a similarity backend with a point matcher.
pub(super) struct Backend {
    /// `--similarity` of the run.
    pub similarity: String,
    /// `--matcher` of the run (MESA's A2PM point matcher).
    pub matcher: String,
    /// Its output folder under the set's: the similarity name for the first matcher,
    /// `<similarity>+<matcher>` for the others, `@<variant>` appended for a `--variant`.
    pub dir_name: String,
    /// The `--variant` of the run: its name and extra `mesa batch` arguments.
    pub variant: Option<Variant>,
}

/// `--variant NAME=ARGS`: one more `mesa batch` run per similarity and matcher with `ARGS`
/// (split at whitespace) after the common arguments; reported as `<similarity>@NAME`.
#[derive(Debug, Clone, PartialEq)]
pub struct Variant {
    /// The name in tables and folder names.
    pub name: String,
    /// Extra arguments of `mesa batch`.
    pub args: Vec<String>,
}

/// Parses `NAME=ARGS` (`NAME` of letters, digits, `-`, `_`, `.`; `ARGS` may be empty).
pub(super) fn parse_variant(s: &str) -> std::result::Result<Variant, String> {
    let (name, args) = s
        .split_once('=')
        .ok_or_else(|| format!("--variant {s:?}: expected NAME=ARGS, e.g. egam=\"--egam true\""))?;
    if name.is_empty()
        || !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
    {
        return Err(format!(
            "--variant {s:?}: the name must be letters, digits, '-', '_' or '.'"
        ));
    }
    Ok(Variant {
        name: name.to_string(),
        args: args.split_whitespace().map(str::to_string).collect(),
    })
}

impl Backend {
    /// The run of `similarity` with the `index`-th point matcher `matcher` (and `variant`).
    pub(super) fn new(
        similarity: &str,
        matcher: &str,
        index: usize,
        variant: Option<&Variant>,
    ) -> Self {
        let mut dir_name = if index == 0 {
            similarity.to_string()
        } else {
            format!("{similarity}+{}", matcher.replace([':', '/', '\\'], "_"))
        };
        if let Some(v) = variant {
            dir_name = format!("{dir_name}@{}", v.name);
        }
        Self {
            similarity: similarity.to_string(),
            matcher: matcher.to_string(),
            dir_name,
            variant: variant.cloned(),
        }
    }

    /// The similarity as reported: `<similarity>@<variant>` for a variant.
    pub(super) fn label(&self) -> String {
        match &self.variant {
            Some(v) => format!("{}@{}", self.similarity, v.name),
            None => self.similarity.clone(),
        }
    }
}

/// Results of one backend on one set.
pub(super) struct Run {
    /// The similarity backend of the run.
    pub similarity: String,
    /// The A2PM point matcher of the run.
    pub matcher: String,
    /// Area metrics per pair with dense GT, by pair name.
    pub metrics: Vec<(String, AreaPairMetrics)>,
    /// Pairs without an output file (failed or unfinished).
    pub failed: usize,
    /// Similarity calls per finished pair.
    pub calls: Vec<f64>,
    /// Share of candidate pairs pruned before a similarity call, per pair with any.
    pub pruned_share: Vec<f64>,
    /// Stage times per finished pair, ms, by stage.
    pub timings: BTreeMap<String, Vec<f64>>,
    /// Point metrics per finished pair (with points).
    pub points: Vec<PointPair>,
    /// Area matches per finished pair (with or without dense GT).
    pub match_counts: Vec<usize>,
    /// EGAM's verdicts on the area matches of pairs with dense GT: `[right, wrong]` (AOR ≥ 0.6
    /// or not) × `[kept, rejected, unjudged (matches passed), skipped (crop too small)]`.
    pub egam_verdicts: [[usize; 4]; 2],
}

impl Run {
    /// The line of EGAM's verdicts against the GT, when EGAM judged any area with GT.
    pub fn egam_line(&self) -> Option<String> {
        let [r, w] = self.egam_verdicts;
        if r[1] + r[2] + w[1] + w[2] == 0 {
            return None;
        }
        Some(format!(
            "  EGAM ({}, {}): right areas (AOR ≥ 0.6) kept {} / rejected {} / unjudged {} / \
             skipped {}; wrong areas kept {} / rejected {} / unjudged {} / skipped {}",
            self.similarity, self.matcher, r[0], r[1], r[2], r[3], w[0], w[1], w[2], w[3]
        ))
    }
}

/// Runs `mesa batch` of `backend` over the pairs file of `items` into `out/<dir_name>` (the
/// masks cached in `out/masks`) and scores every pair it finished.
pub(super) fn run_backend(
    args: &Args,
    mesa: &Path,
    items: &[EvalItem],
    pairs_file: &Path,
    out: &Path,
    backend: &Backend,
) -> Result<Run> {
    let Backend {
        similarity,
        matcher,
        dir_name,
        variant,
    } = backend;
    let out_dir = out.join(dir_name);
    if out_dir.exists() {
        std::fs::remove_dir_all(&out_dir)?;
    }
    let status = Command::new(mesa)
        .arg("batch")
        .arg("--pairs")
        .arg(pairs_file)
        .arg("--out-dir")
        .arg(&out_dir)
        .args(["--similarity", similarity, "--features", &args.features])
        .args(["--jobs", &args.jobs.to_string()])
        .arg("--mask-cache")
        .arg(out.join("masks"))
        .args(if args.no_points {
            vec![]
        } else {
            vec!["--points", "--matcher", matcher]
        })
        .args(
            args.segmenter
                .iter()
                .flat_map(|s| ["--segmenter", s.as_str()]),
        )
        .args(&args.mesa_args)
        .args(variant.iter().flat_map(|v| v.args.iter()))
        .status()
        .with_context(|| format!("starting {}", mesa.display()))?;
    if !status.success() {
        eprintln!("mesa batch ({similarity}) exited with {status}; scoring the pairs it finished");
    }
    let mut run = Run {
        similarity: backend.label(),
        matcher: matcher.clone(),
        metrics: Vec::new(),
        failed: 0,
        calls: Vec::new(),
        pruned_share: Vec::new(),
        timings: Default::default(),
        points: Vec::new(),
        match_counts: Vec::new(),
        egam_verdicts: [[0; 4]; 2],
    };
    for (i, item) in items.iter().enumerate() {
        let path = pair_output_path(&out_dir, line_of(i));
        if !path.exists() {
            run.failed += 1;
            continue;
        }
        let file = mesa::MatchFile::load(&path)?;
        let matches = file.boxes();
        run.match_counts.push(matches.len());
        if let Some(gt) = &item.gt {
            let metrics = evaluate_area_pair(gt.as_ref(), &matches);
            if let Some(points) = &file.points {
                for (i, a) in metrics.aors.iter().enumerate() {
                    let verdict = if points.rejected_areas.contains(&i) {
                        1
                    } else if points.unjudged_areas.contains(&i) {
                        2
                    } else if points.skipped_areas.contains(&i) {
                        3
                    } else {
                        0
                    };
                    run.egam_verdicts[usize::from(a.aor < 0.6)][verdict] += 1;
                }
            }
            run.metrics.push((item.name.clone(), metrics));
        }
        let stats = &file.stats;
        let calls = stats.similarity_calls as f64;
        let pruned = stats.pruned as f64;
        run.calls.push(calls);
        if calls + pruned > 0.0 {
            run.pruned_share.push(pruned / (calls + pruned));
        }
        for (k, ms) in &stats.timings_ms {
            run.timings.entry(k.clone()).or_default().push(*ms);
        }
        if !args.no_points {
            let stage = |k: &str| stats.timings_ms.get(k).copied().unwrap_or(f64::NAN);
            let ms = stage("total") + stage("points");
            let c: Vec<_> = file
                .correspondences
                .iter()
                .flatten()
                .map(|c| mesa_core::Correspondence {
                    x0: c[0],
                    y0: c[1],
                    x1: c[2],
                    y1: c[3],
                    score: c[4],
                })
                .map(|c| match &item.eval_frame {
                    Some(frame) => frame.eval_from_image(c),
                    None => c,
                })
                .collect();
            run.points.push(points::point_metrics(
                &item.name,
                &c,
                item.gt.as_deref(),
                item.pose.as_ref(),
                ms,
            ));
        }
    }
    Ok(run)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn item(image0: &str, image1: &str, masks: Option<(&str, &str)>) -> EvalItem {
        EvalItem {
            name: "p".into(),
            image0: image0.into(),
            image1: image1.into(),
            masks: masks.map(|(a, b)| (a.into(), b.into())),
            gt: None,
            pose: None,
            eval_frame: None,
        }
    }

    /// Line `i + 1` holds `items[i]`; paths with spaces, quotes or a leading `#` are quoted as
    /// `mesa batch` reads them; the output names follow `mesa batch`'s `pair_<line:05>.json`.
    #[test]
    fn pairs_file_lines_and_output_names_follow_mesa_batch() {
        let tmp = tempfile::tempdir().unwrap();
        let file = tmp.path().join("pairs.txt");
        let items = [
            item("/d/a.png", "/d/b.png", None),
            item(
                "/my dir/a.png",
                "/d/say \"hi\".png",
                Some(("/m/a.json", "#m/b.json")),
            ),
        ];
        write_pairs_file(&items, &file).unwrap();
        let text = std::fs::read_to_string(&file).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(
            lines,
            [
                "/d/a.png /d/b.png",
                r##""/my dir/a.png" "/d/say \"hi\".png" /m/a.json "#m/b.json""##,
            ]
        );
        assert_eq!(line_of(1), 2);
        assert_eq!(
            pair_output_path(Path::new("/o"), line_of(1)),
            Path::new("/o/pair_00002.json")
        );
        assert_eq!(Backend::new("auto", "xfeat", 0, None).dir_name, "auto");
        assert_eq!(
            Backend::new("auto", "a/b:c", 1, None).dir_name,
            "auto+a_b_c"
        );
        let v = parse_variant("egam=--egam true  --global-collect 0").unwrap();
        assert_eq!(v.args, ["--egam", "true", "--global-collect", "0"]);
        let b = Backend::new("auto", "xfeat", 1, Some(&v));
        assert_eq!(b.dir_name, "auto+xfeat@egam");
        assert_eq!(b.label(), "auto@egam");
        assert_eq!(parse_variant("plain=").unwrap().args, Vec::<String>::new());
        for bad in ["noequals", "=x", "a b=c", "x/y=1"] {
            assert!(parse_variant(bad).is_err(), "{bad}");
        }
    }
}
