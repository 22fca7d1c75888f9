//! The match file: what `mesa match` and `mesa batch` write for one image pair and what
//! `mesa crop`, `cargo xtask eval` and library users read back — [`MatchFile`], tagged
//! `"format": "mesa-matches/1"`. Every field is documented in `docs/match-file.md`; the JSON
//! Schema is `docs/mesa-matches-1.schema.json`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mesa_core::{BoxF, Size};
use serde::{Deserialize, Serialize};

use crate::{Directions, MatchStats};

/// The format tag of [`MatchFile`] (`"format"` in the JSON).
pub const MATCH_FILE_FORMAT: &str = "mesa-matches/1";

/// Errors of reading a match file.
#[derive(Debug, thiserror::Error)]
pub enum MatchFileError {
    /// The file could not be read.
    #[error("{}: cannot read: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The text is not a match file (not JSON, a field missing or of the wrong type).
    #[error("{}: not a mesa match file: {message}", path.display())]
    Parse {
        /// The file (`-` for text given directly).
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The `format` tag is absent or names another format.
    #[error("{}: format {found:?}, expected {MATCH_FILE_FORMAT:?} (a file written by `mesa match` or `mesa batch`)", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// The tag found (`None` when absent).
        found: Option<String>,
    },
}

/// One image of a pair as the match file records it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImageInfo {
    /// The image file as given to `mesa match`, made absolute.
    pub path: String,
    /// Width in pixels (of the image as decoded, its **image** frame).
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
}

impl ImageInfo {
    /// The image's size (its image frame).
    pub fn size(&self) -> Size {
        Size::new(self.width, self.height)
    }
}

/// One area match with its boxes in each image's **image** frame (pixels of the decoded image,
/// `[x0, y0, x1, y1]`, `x1`/`y1` exclusive). The matcher's own [`crate::AreaMatch`] has its boxes
/// in the graph frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImageAreaMatch {
    /// The area in image 0 (image frame of image 0).
    pub box0: BoxF,
    /// The area in image 1 (image frame of image 1).
    pub box1: BoxF,
    /// Matching energy of the match (lower is better; mean of both directions for `both`).
    pub energy: f32,
    /// Calibrated similarity of the two areas, in [0, 1].
    pub similarity: f32,
    /// Which matching directions found it.
    pub directions: Directions,
}

/// Counters and timings of one pair (absent fields read as 0 / empty: statistics are
/// diagnostics, and hand-made match files may leave them out).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PairStats {
    /// Nodes of the Area Graph of image 0 (root included).
    pub nodes0: usize,
    /// Nodes of the Area Graph of image 1 (root included).
    pub nodes1: usize,
    /// Source areas (nodes of the source level) of graph 0.
    pub sources0: usize,
    /// Source areas of graph 1.
    pub sources1: usize,
    /// Area pairs scored by the similarity.
    pub similarity_calls: usize,
    /// Batched calls of the similarity backend that scored them.
    pub similarity_batches: usize,
    /// Area pairs the Area Bayesian Network pruned (set to 0 without scoring).
    pub pruned: usize,
    /// `nodes0 · nodes1`: pairs neither scored nor pruned were never needed.
    pub matrix_size: usize,
    /// Matches found from image 0 to image 1 before the two directions were combined.
    pub forward_matches: usize,
    /// Matches found from image 1 to image 0.
    pub backward_matches: usize,
    /// Milliseconds per stage: `graphs`, `similarity_prepare`, `similarity`, `cuts`,
    /// `refinement`, `total`; `segmentation` when the pipeline segmented the images,
    /// `first_attempt` when `auto` matched the pair twice, `points` with A2PM.
    pub timings_ms: BTreeMap<String, f64>,
    /// Why there are no matches, when that is known (e.g. "image 0 has no areas").
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub reason: Option<String>,
}

impl PairStats {
    /// The pair's statistics from the matcher's, with the pipeline's per-stage `timings_ms`.
    pub fn from_matcher(stats: &MatchStats, timings_ms: BTreeMap<String, f64>) -> Self {
        Self {
            nodes0: stats.nodes0,
            nodes1: stats.nodes1,
            sources0: stats.sources0,
            sources1: stats.sources1,
            similarity_calls: stats.computed,
            similarity_batches: stats.similarity_batches,
            pruned: stats.pruned,
            matrix_size: stats.matrix_size,
            forward_matches: stats.forward_matches,
            backward_matches: stats.backward_matches,
            timings_ms,
            reason: stats.reason.clone(),
        }
    }

    /// Adds `ms` to stage `stage` and to `total`.
    pub fn add_stage_ms(&mut self, stage: &str, ms: f64) {
        *self.timings_ms.entry(stage.to_string()).or_default() += ms;
        *self.timings_ms.entry("total".to_string()).or_default() += ms;
    }

    /// The `total` time in ms (0 when absent).
    pub fn total_ms(&self) -> f64 {
        self.timings_ms.get("total").copied().unwrap_or(0.0)
    }
}

/// How the point matches of a pair were made (A2PM, `mesa match --points`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointsInfo {
    /// Share of image 0 covered by the matched area boxes.
    pub cover0: f32,
    /// Share of image 1 covered by the matched area boxes.
    pub cover1: f32,
    /// Whole-image matches found (0 when the whole images were not matched); with EGAM only
    /// `collected_matches` of them joined.
    pub global_matches: usize,
    /// Matches found inside areas, before merging.
    pub area_matches: usize,
    /// Area matches EGAM rejected as geometrically inconsistent (indices into `matches`).
    pub rejected_areas: Vec<usize>,
    /// Area matches EGAM could not judge (no area had point matches enough for a geometry, or
    /// the area has none; their matches passed), indices into `matches`. Written only when not
    /// empty.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub unjudged_areas: Vec<usize>,
    /// Whole-image matches EGAM collected (written only with EGAM, when not 0).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub collected_matches: usize,
    /// Area matches not point-matched because a crop would be under 32 px on a side (indices
    /// into `matches`).
    pub skipped_areas: Vec<usize>,
}

/// Whether `n` is 0 (fields written only when set).
fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// Everything `mesa match` writes for one image pair (`"format": "mesa-matches/1"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MatchFile {
    /// Always [`MATCH_FILE_FORMAT`].
    pub format: String,
    /// The first image.
    pub image0: ImageInfo,
    /// The second image.
    pub image1: ImageInfo,
    /// The similarity backend that produced the matches (`learned`, `lighterglue`, …;
    /// `auto:learned` / `auto:combined` for the attempt of `auto` that did).
    pub similarity: String,
    /// The area matches, boxes in image frames.
    pub matches: Vec<ImageAreaMatch>,
    /// Counters and timings (absent: all zero).
    #[serde(default)]
    pub stats: PairStats,
    /// A2PM point matches `[x0, y0, x1, y1, score]` in image frames (with `--points`).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub correspondences: Option<Vec<[f32; 5]>>,
    /// How the point matches were made (with `--points`).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub points: Option<PointsInfo>,
    /// `mesa batch`: the key of the inputs and options that made this file (`--resume` keeps
    /// the file only when it matches).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub batch_key: Option<String>,
}

impl MatchFile {
    /// A match file of `matches` between the images at `path0` and `path1` (recorded as given).
    pub fn new(
        image0: ImageInfo,
        image1: ImageInfo,
        similarity: impl Into<String>,
        matches: Vec<ImageAreaMatch>,
        stats: PairStats,
    ) -> Self {
        Self {
            format: MATCH_FILE_FORMAT.to_string(),
            image0,
            image1,
            similarity: similarity.into(),
            matches,
            stats,
            correspondences: None,
            points: None,
            batch_key: None,
        }
    }

    /// Parses a match file's text; `path` names it in errors. The `format` tag is checked first,
    /// so a file of another format (or an older version) is named as such.
    pub fn from_json_str(text: &str, path: &Path) -> Result<Self, MatchFileError> {
        let parse = |message: String| MatchFileError::Parse {
            path: path.to_path_buf(),
            message,
        };
        let value: serde_json::Value =
            serde_json::from_str(text).map_err(|e| parse(format!("not JSON: {e}")))?;
        let Some(object) = value.as_object() else {
            return Err(parse("expected a JSON object".into()));
        };
        let found = object.get("format").map(|f| match f.as_str() {
            Some(s) => s.to_string(),
            None => f.to_string(),
        });
        if found.as_deref() != Some(MATCH_FILE_FORMAT) {
            return Err(MatchFileError::Format {
                path: path.to_path_buf(),
                found,
            });
        }
        serde_json::from_value(value).map_err(|e| parse(e.to_string()))
    }

    /// Reads and parses a match file.
    pub fn load(path: &Path) -> Result<Self, MatchFileError> {
        let text = std::fs::read_to_string(path).map_err(|source| MatchFileError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_json_str(&text, path)
    }

    /// The pretty-printed JSON text (ends with a newline).
    pub fn to_json_string(&self) -> String {
        // Serialising these types cannot fail: every map key is a string and every float is
        // written as a JSON number (serde_json writes non-finite floats as `null`).
        let mut text = serde_json::to_string_pretty(self).unwrap_or_default();
        text.push('\n');
        text
    }

    /// The `(box0, box1)` pairs of the matches, in image frames.
    pub fn boxes(&self) -> Vec<(BoxF, BoxF)> {
        self.matches.iter().map(|m| (m.box0, m.box1)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> MatchFile {
        let mut stats = PairStats {
            nodes0: 12,
            nodes1: 10,
            similarity_calls: 40,
            pruned: 8,
            ..PairStats::default()
        };
        stats.add_stage_ms("graphs", 2.5);
        let mut f = MatchFile::new(
            ImageInfo {
                path: "/data/a.png".into(),
                width: 640,
                height: 480,
            },
            ImageInfo {
                path: "/data/b.png".into(),
                width: 1296,
                height: 968,
            },
            "learned",
            vec![ImageAreaMatch {
                box0: BoxF::new(10.0, 20.0, 200.0, 300.0),
                box1: BoxF::new(50.0, 60.0, 500.0, 700.0),
                energy: 0.125,
                similarity: 0.75,
                directions: Directions::Both,
            }],
            stats,
        );
        f.correspondences = Some(vec![[1.0, 2.0, 3.0, 4.0, 0.5]]);
        f
    }

    #[test]
    fn round_trips_through_json() {
        let f = sample();
        let text = f.to_json_string();
        assert!(text.contains("\"format\": \"mesa-matches/1\""), "{text}");
        let back = MatchFile::from_json_str(&text, Path::new("m.json")).unwrap();
        assert_eq!(back, f);
        assert_eq!(back.stats.total_ms(), 2.5);
        assert_eq!(back.boxes()[0].1, BoxF::new(50.0, 60.0, 500.0, 700.0));
    }

    #[test]
    fn refuses_other_formats_naming_the_file() {
        let mut v = serde_json::to_value(sample()).unwrap();
        v["format"] = "mesa-matches/2".into();
        let e = MatchFile::from_json_str(&v.to_string(), Path::new("x/m.json")).unwrap_err();
        assert!(
            matches!(&e, MatchFileError::Format { found: Some(f), .. } if f == "mesa-matches/2")
        );
        assert!(e.to_string().contains("x/m.json"), "{e}");
        v.as_object_mut().unwrap().remove("format");
        let e = MatchFile::from_json_str(&v.to_string(), Path::new("m.json")).unwrap_err();
        assert!(
            matches!(e, MatchFileError::Format { found: None, .. }),
            "{e}"
        );
    }

    #[test]
    fn names_the_bad_field() {
        let mut v = serde_json::to_value(sample()).unwrap();
        v["matches"][0]["energy"] = "low".into();
        let e = MatchFile::from_json_str(&v.to_string(), Path::new("m.json")).unwrap_err();
        assert!(e.to_string().contains("m.json"), "{e}");
        let mut v = serde_json::to_value(sample()).unwrap();
        v["stats"]["nodes00"] = 3.into();
        let e = MatchFile::from_json_str(&v.to_string(), Path::new("m.json")).unwrap_err();
        assert!(e.to_string().contains("nodes00"), "{e}");
        for text in ["", "[1]", "{\"format\": 3}"] {
            assert!(MatchFile::from_json_str(text, Path::new("m.json")).is_err());
        }
        let e = MatchFile::load(Path::new("/nonexistent/m.json")).unwrap_err();
        assert!(matches!(e, MatchFileError::Read { .. }), "{e}");
    }
}
