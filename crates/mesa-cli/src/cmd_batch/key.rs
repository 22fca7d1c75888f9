//! Content keys of `mesa batch`: a pair's output is reused by `--resume` only when it holds the
//! key of the same inputs (paths and file contents) and of the same results-relevant options.
//!
//! The options key is the content hash of a JSON document ([`ResultOptions`]) of the pipeline
//! options in effect: the graph and matcher configuration after `--preset`, `--config` and the
//! ablation flags, every other pipeline option (the device aside: it changes rounding, not the
//! method), the segmenter actually used, the contents of the model folder and of a TorchScript
//! point matcher, and the mesa version.

use std::path::Path;

use clap::ValueEnum;
use serde::Serialize;

use crate::cmd_match::MatchOptions;
use crate::exit::InputContext;
use crate::Internal;

use super::pairs_file::PairSpec;

/// Version of the key's document: raised when its meaning changes, so older outputs are redone.
const KEY_FORMAT: u32 = 4;

/// The options key's document: what changes a pair's result, serialised to JSON and hashed.
#[derive(Serialize, Debug, PartialEq)]
#[serde(rename_all = "snake_case")]
enum ResultOptions {
    /// The pipeline options in effect.
    Pipeline(Box<PipelineKey>),
    /// Options that do not make a pipeline (a bad `--config`): every pair fails at set-up and
    /// says why; the key only has to be deterministic.
    Unusable {
        /// The set-up error.
        error: String,
    },
}

/// The results-relevant fields of [`mesa::PipelineOptions`], by value or by content hash.
#[derive(Serialize, Debug, PartialEq)]
struct PipelineKey {
    key_format: u32,
    mesa_version: &'static str,
    config: mesa::AreaMatcherConfig,
    similarity: Option<&'static str>,
    /// Content hash of the similarity model folder (`unreadable`: set-up fails and says so).
    model: String,
    features: Option<mesa_similarity::FeatureMode>,
    gate_coverage: f32,
    head_top_k: usize,
    evidence_matcher: String,
    evidence_top_k: u32,
    evidence_weighted: bool,
    kappa: f32,
    wide_source_level: u8,
    wide_directions: Option<mesa::DirectionRule>,
    /// The segmenter actually used (`--segmenter` or the installed default).
    segmenter: String,
    sam_points_per_side: u32,
    sam_mode: String,
    sam_weights: Option<String>,
    points: Option<PointsKey>,
}

/// The results-relevant fields of [`mesa::PointOptions`].
#[derive(Serialize, Debug, PartialEq)]
struct PointsKey {
    matcher: String,
    /// Content hash of a TorchScript matcher's file.
    matcher_file: Option<String>,
    top_k: usize,
    global_collect: f32,
    egam: bool,
    egam_alpha: Option<f64>,
    wide_global_collect: f32,
}

/// The name a clap value enum is chosen by.
fn value_name(v: &impl ValueEnum) -> String {
    v.to_possible_value()
        .map_or_else(String::new, |p| p.get_name().to_string())
}

/// Content hash of `path`, or `unreadable` (the pipeline set-up then fails and says so).
fn hash_or_unreadable(path: &Path) -> String {
    hash_path(path).unwrap_or_else(|_| "unreadable".into())
}

impl ResultOptions {
    fn of(options: &MatchOptions) -> Self {
        let pipeline = match options.pipeline_options() {
            Ok(p) => p,
            Err(e) => {
                return Self::Unusable {
                    error: crate::exit::report(&e),
                }
            }
        };
        // Destructured whole: a new pipeline option must be placed in the key or named here.
        let mesa::PipelineOptions {
            config,
            similarity,
            model_dir,
            features,
            gate_coverage,
            head_top_k,
            evidence,
            wide_source_level,
            wide_directions,
            segmenter,
            device: _,
            points,
        } = pipeline;
        let model = mesa::pipeline::locate_model_dir(model_dir.as_deref()).path;
        Self::Pipeline(Box::new(PipelineKey {
            key_format: KEY_FORMAT,
            mesa_version: env!("CARGO_PKG_VERSION"),
            config,
            similarity: similarity.map(|s| s.name()),
            model: hash_or_unreadable(&model),
            features,
            gate_coverage,
            head_top_k,
            evidence_matcher: value_name(&evidence.matcher),
            evidence_top_k: evidence.top_k,
            evidence_weighted: evidence.weighted,
            kappa: evidence.kappa,
            wide_source_level,
            wide_directions,
            segmenter: value_name(&segmenter.kind()),
            sam_points_per_side: segmenter.sam_points_per_side,
            sam_mode: segmenter.sam_mode.to_string(),
            sam_weights: segmenter
                .sam_weights
                .as_ref()
                .map(|p| p.display().to_string()),
            points: points.map(|p| PointsKey {
                matcher_file: match &p.matcher {
                    mesa::PointMatcherKind::TorchScript(path) => Some(hash_or_unreadable(path)),
                    _ => None,
                },
                matcher: p.matcher.name(),
                top_k: p.top_k,
                global_collect: p.global_collect,
                egam: p.egam,
                egam_alpha: p.egam.then_some(p.egam_alpha),
                wide_global_collect: p.wide_global_collect,
            }),
        }))
    }
}

/// Content hash of a file, or of a folder (names and contents of everything in it, sorted).
pub fn hash_path(path: &Path) -> anyhow::Result<String> {
    let meta = std::fs::metadata(path).input_context(|| format!("reading {}", path.display()))?;
    if !meta.is_dir() {
        let bytes = std::fs::read(path).input_context(|| format!("reading {}", path.display()))?;
        return Ok(crate::content_hash(&bytes));
    }
    let mut names: Vec<_> = std::fs::read_dir(path)
        .input_context(|| format!("reading {}", path.display()))?
        .map(|e| e.map(|e| e.file_name()))
        .collect::<Result<_, _>>()
        .input_context(|| format!("reading {}", path.display()))?;
    names.sort();
    let mut listing = String::new();
    for name in names {
        let h = hash_path(&path.join(&name))?;
        listing.push_str(&format!("{}\0{h}\n", name.to_string_lossy()));
    }
    Ok(crate::content_hash(listing.as_bytes()))
}

/// Hash of everything in `options` that changes a pair's result (the module docs list it).
pub fn options_key(options: &MatchOptions) -> anyhow::Result<String> {
    let json = serde_json::to_string(&ResultOptions::of(options))
        .map_err(|e| Internal(format!("serialising the batch options key: {e}")))?;
    Ok(crate::content_hash(json.as_bytes()))
}

/// The key of one pair under `options_key`: its paths and the contents of its images and masks.
pub fn pair_key(options_key: &str, pair: &PairSpec) -> anyhow::Result<String> {
    let mut text = format!("{options_key}\n");
    let mut files = vec![&pair.image0, &pair.image1];
    if let Some((m0, m1)) = &pair.masks {
        files.extend([m0, m1]);
    }
    for f in files {
        text.push_str(&format!("{}\0{}\n", f.display(), hash_path(f)?));
    }
    Ok(crate::content_hash(text.as_bytes()))
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;
    use crate::atomic_out::scratch_dir;

    #[test]
    fn keys_follow_paths_and_contents() {
        let dir = scratch_dir("batch-keys");
        let (a, b) = (dir.join("a.png"), dir.join("b.png"));
        std::fs::write(&a, "A").unwrap();
        std::fs::write(&b, "B").unwrap();
        let spec = |i0: &Path, i1: &Path| PairSpec {
            line: 1,
            image0: i0.to_path_buf(),
            image1: i1.to_path_buf(),
            masks: None,
        };
        let k = pair_key("opts", &spec(&a, &b)).unwrap();
        assert_eq!(k, pair_key("opts", &spec(&a, &b)).unwrap());
        assert_ne!(k, pair_key("opts2", &spec(&a, &b)).unwrap());
        assert_ne!(k, pair_key("opts", &spec(&b, &a)).unwrap());
        std::fs::write(&b, "B2").unwrap();
        assert_ne!(k, pair_key("opts", &spec(&a, &b)).unwrap());
        let e = pair_key("opts", &spec(&a, &dir.join("missing.png"))).unwrap_err();
        assert!(crate::exit::report(&e).contains("missing.png"), "{e:#}");
        // Folders (SAM mask folders) hash their files' names and contents.
        let m = dir.join("masks");
        std::fs::create_dir_all(&m).unwrap();
        std::fs::write(m.join("0.png"), "x").unwrap();
        let h = hash_path(&m).unwrap();
        std::fs::write(m.join("0.png"), "y").unwrap();
        assert_ne!(h, hash_path(&m).unwrap());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// `mesa batch`'s matcher options parsed from `args`.
    fn options(args: &[&str]) -> MatchOptions {
        #[derive(Parser)]
        struct Cli {
            #[command(flatten)]
            options: MatchOptions,
        }
        let argv = std::iter::once("mesa").chain(args.iter().copied());
        Cli::try_parse_from(argv).unwrap().options
    }

    fn key(args: &[&str]) -> String {
        options_key(&options(args)).unwrap()
    }

    #[test]
    fn options_key_follows_the_options_that_change_results() {
        let base = ["--similarity", "coverage", "--segmenter", "builtin"];
        let k = key(&base);
        assert_eq!(k, key(&base), "stable");
        assert_eq!(k.len(), 16);
        // The device changes rounding, not the method.
        assert_eq!(k, key(&[&base[..], &["--device", "cpu"]].concat()));
        // The preset's values spelled out are the same configuration.
        assert_eq!(k, key(&[&base[..], &["--preset", "indoor"]].concat()));
        for other in [
            &["--similarity", "descriptor", "--segmenter", "builtin"][..],
            &[&base[..], &["--preset", "outdoor"]].concat(),
            &[&base[..], &["--no-abn"]].concat(),
            &[&base[..], &["--directions", "union"]].concat(),
            &[&base[..], &["--gate-coverage", "0.5"]].concat(),
            &[&base[..], &["--kappa", "3"]].concat(),
            &[&base[..], &["--points"]].concat(),
            &[&base[..], &["--points", "--top-k", "512"]].concat(),
            &["--similarity", "coverage", "--segmenter", "sam"][..],
        ] {
            assert_ne!(k, key(other), "{other:?}");
        }
    }

    #[test]
    fn options_key_reads_the_config_in_effect() {
        let dir = scratch_dir("batch-config");
        let (same, other, bad) = (dir.join("s.json"), dir.join("o.json"), dir.join("b.json"));
        std::fs::write(&same, "{}").unwrap();
        std::fs::write(&other, r#"{"matcher": {"no_abn": true}}"#).unwrap();
        std::fs::write(&bad, "{not json").unwrap();
        let with = |p: &Path| key(&["--similarity", "coverage", "--config", p.to_str().unwrap()]);
        let plain = key(&["--similarity", "coverage"]);
        // An empty --config is the preset: the same results, the same key.
        assert_eq!(with(&same), plain);
        assert_ne!(with(&other), plain);
        assert_eq!(
            with(&other),
            key(&["--similarity", "coverage", "--no-abn"]),
            "the same configuration reached two ways"
        );
        // A --config that does not load still has a (deterministic) key.
        assert_eq!(with(&bad), with(&bad));
        assert_ne!(with(&bad), plain);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
