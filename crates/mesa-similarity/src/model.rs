//! The trained head on disk: `head.safetensors` (tch VarStore) + `card.json` (shape, area
//! config, calibration per backend, training record and measured figures).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tch::{nn, Device, Tensor};

use crate::area::AreaImageConfig;
use crate::backends::CoverageConfig;
use crate::calibration::Calibration;
use crate::head::{HeadConfig, SimilarityHead};
use crate::SimilarityError;

/// File name of the weights inside a model folder.
pub const WEIGHTS_FILE: &str = "head.safetensors";
/// File name of the card inside a model folder.
pub const CARD_FILE: &str = "card.json";
/// Card format tag.
pub const CARD_FORMAT: &str = "mesa-similarity-head/1";

/// Backbones a card may name (`random-projection` is the test backbone).
pub const KNOWN_BACKBONES: &[&str] = &["xfeat", "random-projection"];
/// Backends a card may name as `best_backend` (the `mesa match --similarity` values).
pub const KNOWN_BACKENDS: &[&str] = &[
    "learned",
    "coverage",
    "descriptor",
    "lighterglue",
    "combined",
    "auto",
];
/// Descriptor width of the XFeat backbone.
pub const XFEAT_DESCRIPTOR_DIM: i64 = 64;
/// Smallest `area.area_px`; every `area_px` is a multiple of it (the backbone's stride).
pub const MIN_AREA_PX: u32 = 32;
/// Largest `area.area_px` (a 128 × 128 patch grid).
pub const MAX_AREA_PX: u32 = 1024;
/// Largest `area.spread`.
pub const MAX_SPREAD: f32 = 10.0;
/// Largest `coverage.cover_radius` (patch steps).
pub const MAX_COVER_RADIUS: i64 = 16;

/// A calibration's parameters must be finite (`field` names the map, `key` its entry).
fn check_calibration(
    field: &'static str,
    key: &str,
    c: &Calibration,
) -> Result<(), SimilarityError> {
    let (a, b) = match *c {
        Calibration::Logistic { a, b } | Calibration::AnchoredLogistic { a, b } => (a, b),
        Calibration::Identity | Calibration::MinMax => return Ok(()),
    };
    if a.is_finite() && b.is_finite() {
        return Ok(());
    }
    let entry = if key.is_empty() {
        String::new()
    } else {
        format!("entry {key:?}: ")
    };
    Err(SimilarityError::BadParameter {
        name: field,
        message: format!("{entry}a = {a}, b = {b}: the parameters must be finite"),
    })
}

/// The model card (JSON): what the model is (backbone, area image, head shape), its
/// calibrations and its measured figures. Fields the runtime needs are typed; the training
/// record and measured figures are free-form JSON. Unknown keys are refused (a misspelt field
/// is an error, not a silent default). What the pipeline does with a model (its default
/// backend, feature mode, thresholds) is the pipeline's policy, not the card's.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelCard {
    /// Always [`CARD_FORMAT`].
    pub format: String,
    /// Backbone the head was trained on (`xfeat`).
    pub backbone: String,
    /// Area image settings used in training (and at inference).
    pub area: AreaImageConfig,
    /// Head shape.
    pub head: HeadConfig,
    /// Coverage settings the calibration of `coverage` was fitted for.
    pub coverage: CoverageConfig,
    /// Calibration per backend (`learned`, `coverage`, `descriptor`), fitted on validation pairs.
    pub calibration: BTreeMap<String, Calibration>,
    /// Calibrations chosen for the area matcher, which override [`ModelCard::calibration`]
    /// there (see [`ModelCard::matcher_calibration_for`]). The pair-classification fit is too
    /// steep for the matcher: its queries include nested areas of very different scale, which the
    /// validation pairs lack. Refitting (`train_similarity --eval-only`) leaves these untouched.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub matcher_calibration: BTreeMap<String, MatcherCalibration>,
    /// Backend that scored best on this model's held-out evaluation (a measured record; the
    /// pipeline's default backend is its own policy).
    pub best_backend: String,
    /// Feature mode the head was trained for (its area descriptors come from per-area passes or
    /// from the shared whole-image map).
    #[serde(default)]
    pub feature_mode: crate::backends::FeatureMode,
    /// Feature mode of the best backend on the held-out evaluation (a measured record).
    #[serde(default)]
    pub best_feature_mode: crate::backends::FeatureMode,
    /// Training record: data, steps, loss, wall time, machine, exact command …
    pub training: serde_json::Value,
    /// Validation figures (patch ROC-AUC, pair ROC-AUC, ranking accuracy, calibrated means).
    pub validation: serde_json::Value,
    /// Held-out evaluation per set and backend.
    pub evaluation: serde_json::Value,
    /// How the best backend was chosen (figures, date, machine); free-form.
    #[serde(default, skip_serializing_if = "serde_json::Value::is_null")]
    pub default_choice: serde_json::Value,
}

/// A calibration chosen at the level of the area matcher, with how it was chosen.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MatcherCalibration {
    /// The map.
    pub calibration: Calibration,
    /// How it was chosen (data, sweep, figures).
    pub tuned_on: String,
}

impl ModelCard {
    /// The calibration the area matcher uses for `key` ([`crate::backends::calibration_key`]):
    /// the matcher-tuned one when present, else the fitted one, else identity.
    pub fn matcher_calibration_for(&self, key: &str) -> Calibration {
        self.matcher_calibration
            .get(key)
            .map(|m| m.calibration)
            .or_else(|| self.calibration.get(key).copied())
            .unwrap_or(Calibration::Identity)
    }

    /// Reads `dir/card.json` and validates every field ([`ModelCard::validate`]); errors name
    /// the card's path and the field.
    pub fn load(dir: &Path) -> Result<Self, SimilarityError> {
        let path = dir.join(CARD_FILE);
        if !path.exists() {
            return Err(SimilarityError::WeightsMissing { path });
        }
        let text = std::fs::read_to_string(&path).map_err(|e| SimilarityError::BadFile {
            path: path.clone(),
            message: e.to_string(),
        })?;
        Self::from_json_str(&text, &path)
    }

    /// Parses and validates the text of a card; `path` is only named in the errors
    /// ([`SimilarityError::BadFile`], whose message starts with the field at fault).
    pub fn from_json_str(text: &str, path: &Path) -> Result<Self, SimilarityError> {
        let card: ModelCard = serde_json::from_str(text).map_err(|e| SimilarityError::BadFile {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        card.validate().map_err(|e| SimilarityError::BadFile {
            path: path.to_path_buf(),
            message: match e {
                SimilarityError::BadParameter { name, message } => {
                    format!("field `{name}`: {message}")
                }
                other => other.to_string(),
            },
        })?;
        Ok(card)
    }

    /// Checks every field the runtime uses: the format tag, known backbone and backend names,
    /// the head's shape ([`HeadConfig::validate`]), the area image, the coverage settings and
    /// every calibration (finite). The error is [`SimilarityError::BadParameter`] naming the
    /// field (`head.n_heads`, `area.area_px`, `calibration.coverage.a`, …).
    pub fn validate(&self) -> Result<(), SimilarityError> {
        let bad = |name: &'static str, message: String| {
            Err(SimilarityError::BadParameter { name, message })
        };
        if self.format != CARD_FORMAT {
            return bad(
                "format",
                format!("{:?}, expected {CARD_FORMAT:?}", self.format),
            );
        }
        if !KNOWN_BACKBONES.contains(&self.backbone.as_str()) {
            return bad(
                "backbone",
                format!(
                    "unknown backbone {:?} (known: {})",
                    self.backbone,
                    KNOWN_BACKBONES.join(", ")
                ),
            );
        }
        if !KNOWN_BACKENDS.contains(&self.best_backend.as_str()) {
            return bad(
                "best_backend",
                format!(
                    "unknown backend {:?} (known: {})",
                    self.best_backend,
                    KNOWN_BACKENDS.join(", ")
                ),
            );
        }
        self.head.validate()?;
        if self.backbone == "xfeat" && self.head.descriptor_dim != XFEAT_DESCRIPTOR_DIM {
            return bad(
                "head.descriptor_dim",
                format!(
                    "{}: the xfeat backbone gives {XFEAT_DESCRIPTOR_DIM}-dimensional descriptors",
                    self.head.descriptor_dim
                ),
            );
        }
        let a = &self.area;
        if !(MIN_AREA_PX..=MAX_AREA_PX).contains(&a.area_px)
            || !a.area_px.is_multiple_of(MIN_AREA_PX)
        {
            return bad(
                "area.area_px",
                format!(
                    "{}: must be a multiple of {MIN_AREA_PX} in {MIN_AREA_PX}..={MAX_AREA_PX}",
                    a.area_px
                ),
            );
        }
        if !(a.spread.is_finite() && a.spread > 0.0 && a.spread <= MAX_SPREAD) {
            return bad(
                "area.spread",
                format!("{}: must be a finite number in (0, {MAX_SPREAD}]", a.spread),
            );
        }
        let c = &self.coverage;
        if !(c.min_cosine.is_finite() && (-1.0..=1.0).contains(&c.min_cosine)) {
            return bad(
                "coverage.min_cosine",
                format!("{}: must be a cosine, in [-1, 1]", c.min_cosine),
            );
        }
        if !(0..=MAX_COVER_RADIUS).contains(&c.cover_radius) {
            return bad(
                "coverage.cover_radius",
                format!("{}: must be in 0..={MAX_COVER_RADIUS}", c.cover_radius),
            );
        }
        check_calibration("coverage.calibration", "", &c.calibration)?;
        for (key, cal) in &self.calibration {
            check_calibration("calibration", key, cal)?;
        }
        for (key, m) in &self.matcher_calibration {
            check_calibration("matcher_calibration", key, &m.calibration)?;
        }
        Ok(())
    }

    /// Writes `dir/card.json` (pretty).
    pub fn save(&self, dir: &Path) -> Result<(), SimilarityError> {
        let path = dir.join(CARD_FILE);
        let text = serde_json::to_string_pretty(self).map_err(|e| SimilarityError::BadFile {
            path: path.clone(),
            message: e.to_string(),
        })?;
        std::fs::write(&path, text + "\n").map_err(|e| SimilarityError::BadFile {
            path,
            message: e.to_string(),
        })
    }
}

/// The first line of a libtorch error: its message without the C++ stack that follows it.
fn torch_message(message: &str) -> &str {
    let end = message
        .find("\nException raised from")
        .or_else(|| message.find('\n'))
        .unwrap_or(message.len());
    message[..end].trim_end()
}

/// A loaded (or freshly initialised) head with its card.
pub struct LearnedModel {
    /// The variables.
    pub vs: nn::VarStore,
    /// The head.
    pub head: SimilarityHead,
    /// The card.
    pub card: ModelCard,
}

impl std::fmt::Debug for LearnedModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LearnedModel")
            .field("card", &self.card)
            .finish()
    }
}

impl LearnedModel {
    /// A randomly initialised head described by `card` on `device`.
    pub fn new(card: ModelCard, device: Device) -> Self {
        let vs = nn::VarStore::new(device);
        let head = SimilarityHead::new(&(vs.root() / "head"), card.head);
        Self { vs, head, card }
    }

    /// Loads `dir/card.json` and `dir/head.safetensors`; a missing file is
    /// [`SimilarityError::WeightsMissing`] naming it.
    pub fn load(dir: &Path, device: Device) -> Result<Self, SimilarityError> {
        let card = ModelCard::load(dir)?;
        let weights: PathBuf = dir.join(WEIGHTS_FILE);
        if !weights.exists() {
            return Err(SimilarityError::WeightsMissing { path: weights });
        }
        let mut model = Self::new(card, device);
        model
            .vs
            .load(&weights)
            .map_err(|e| SimilarityError::BadFile {
                path: weights.clone(),
                message: format!(
                    "{} (do the weights belong to this card.json?)",
                    torch_message(&e.to_string())
                ),
            })?;
        model.vs.freeze();
        Ok(model)
    }

    /// Saves weights and card into `dir` (created if needed).
    pub fn save(&self, dir: &Path) -> Result<(), SimilarityError> {
        std::fs::create_dir_all(dir).map_err(|e| SimilarityError::BadFile {
            path: dir.to_path_buf(),
            message: e.to_string(),
        })?;
        let weights = dir.join(WEIGHTS_FILE);
        self.vs
            .save(&weights)
            .map_err(|e| SimilarityError::BadFile {
                path: weights,
                message: e.to_string(),
            })?;
        self.card.save(dir)
    }

    /// The card's calibration for `backend` (identity when absent).
    pub fn calibration_for(&self, backend: &str) -> Calibration {
        self.card
            .calibration
            .get(backend)
            .copied()
            .unwrap_or(Calibration::Identity)
    }

    /// One forward on a blank batch of `batch` pairs at the card's grid, so that the one-time
    /// set-up is paid at load time.
    pub fn warm_up(&self, batch: i64) -> Result<(), SimilarityError> {
        let g = self.card.area.grid() as i64;
        let d = Tensor::ones(
            [batch.max(1), g * g, self.card.head.descriptor_dim],
            (tch::Kind::Float, self.vs.device()),
        ) / (self.card.head.descriptor_dim as f64).sqrt();
        self.raw_similarity(&d, &d, (g, g)).map(|_| ())
    }

    /// Raw `mean(σ⁰)·mean(σ¹)` for batched descriptors `(B, N, C)` on a `grid` patch grid.
    pub fn raw_similarity(
        &self,
        desc0: &Tensor,
        desc1: &Tensor,
        grid: (i64, i64),
    ) -> Result<Vec<f32>, SimilarityError> {
        self.raw_similarity_with_points(desc0, desc1, grid, None)
    }

    /// [`Self::raw_similarity`] with per-patch point-match channels `(B, N, 3)` of both sides
    /// (used by a head with [`HeadConfig::point_evidence`](crate::HeadConfig)).
    pub fn raw_similarity_with_points(
        &self,
        desc0: &Tensor,
        desc1: &Tensor,
        grid: (i64, i64),
        points: Option<(&Tensor, &Tensor)>,
    ) -> Result<Vec<f32>, SimilarityError> {
        let dev = self.vs.device();
        let (_, _, sim) = tch::no_grad(|| {
            self.head.activity(
                &desc0.to_device(dev),
                &desc1.to_device(dev),
                grid,
                grid,
                points,
            )
        });
        Ok(Vec::try_from(sim.to_device(Device::Cpu))?)
    }
}

/// A card for a fresh, untrained head (training fills in the rest).
pub fn blank_card(backbone: &str, area: AreaImageConfig, head: HeadConfig) -> ModelCard {
    ModelCard {
        format: CARD_FORMAT.into(),
        backbone: backbone.into(),
        area,
        head,
        coverage: CoverageConfig::default(),
        calibration: BTreeMap::new(),
        matcher_calibration: BTreeMap::new(),
        best_backend: "coverage".into(),
        feature_mode: crate::backends::FeatureMode::PerArea,
        best_feature_mode: crate::backends::FeatureMode::PerArea,
        training: serde_json::Value::Null,
        validation: serde_json::Value::Null,
        evaluation: serde_json::Value::Null,
        default_choice: serde_json::Value::Null,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::{json, Value};

    fn temp_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("mesa-card-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn base_card() -> Value {
        let mut card = blank_card("xfeat", AreaImageConfig::default(), HeadConfig::default());
        card.calibration.insert(
            "coverage".into(),
            Calibration::AnchoredLogistic { a: 39.0, b: -2.1 },
        );
        card.matcher_calibration.insert(
            "learned_shared_map".into(),
            MatcherCalibration {
                calibration: Calibration::AnchoredLogistic { a: 12.0, b: -4.6 },
                tuned_on: "test".into(),
            },
        );
        serde_json::to_value(card).unwrap()
    }

    /// Writes `base_card()` with `pointer` set to `value` as `dir/card.json`.
    fn write_variant(dir: &Path, pointer: &str, value: Value) {
        let mut card = base_card();
        *card
            .pointer_mut(pointer)
            .unwrap_or_else(|| panic!("no {pointer} in the card")) = value;
        std::fs::write(dir.join(CARD_FILE), card.to_string()).unwrap();
    }

    #[test]
    fn a_valid_card_loads() {
        let dir = temp_dir("valid");
        std::fs::write(dir.join(CARD_FILE), base_card().to_string()).unwrap();
        let card = ModelCard::load(&dir).unwrap();
        assert_eq!(card.head, HeadConfig::default());
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn the_shipped_cards_are_valid() {
        let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models");
        // The cards are part of the repository: their absence is a failure, not a skip.
        let entries =
            std::fs::read_dir(&models).unwrap_or_else(|e| panic!("{}: {e}", models.display()));
        let mut cards = 0;
        for e in entries.flatten() {
            if e.path().join(CARD_FILE).is_file() {
                ModelCard::load(&e.path()).unwrap();
                cards += 1;
            }
        }
        assert!(cards >= 1, "no model card under {}", models.display());
    }

    /// A misspelt or unknown key, at the top of the card, is refused naming it.
    #[test]
    fn unknown_card_keys_are_refused() {
        let dir = temp_dir("unknown-key");
        let mut card = base_card();
        card["best_backnd"] = json!("learned");
        std::fs::write(dir.join(CARD_FILE), card.to_string()).unwrap();
        let e = ModelCard::load(&dir).unwrap_err().to_string();
        assert!(e.contains("best_backnd") && e.contains(CARD_FILE), "{e}");
        // Inside a section too.
        let mut card = base_card();
        card["head"]["n_layer"] = json!(2);
        std::fs::write(dir.join(CARD_FILE), card.to_string()).unwrap();
        let e = ModelCard::load(&dir).unwrap_err().to_string();
        assert!(e.contains("n_layer"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    /// Each bad card field → the error names the card file and the field (no panic).
    #[test]
    fn every_bad_field_is_refused_naming_path_and_field() {
        let cases: Vec<(&str, Value, &str)> = vec![
            ("/head/n_heads", json!(0), "head.n_heads"),
            ("/head/n_heads", json!(5), "head.n_heads"),
            ("/head/d_model", json!(31), "head.n_heads"),
            ("/head/d_model", json!(0), "head.d_model"),
            ("/head/n_layers", json!(-1), "head.n_layers"),
            ("/head/descriptor_dim", json!(128), "head.descriptor_dim"),
            (
                "/head/evidence_temperature",
                json!(0),
                "head.evidence_temperature",
            ),
            (
                "/head/evidence_temperature",
                json!(-1),
                "head.evidence_temperature",
            ),
            ("/area/area_px", json!(0), "area.area_px"),
            ("/area/area_px", json!(100000), "area.area_px"),
            ("/area/area_px", json!(100), "area.area_px"),
            ("/area/spread", json!(-1), "area.spread"),
            ("/area/spread", json!(0), "area.spread"),
            ("/area/spread", json!(1e30), "area.spread"),
            ("/coverage/min_cosine", json!(2), "coverage.min_cosine"),
            ("/coverage/cover_radius", json!(-1), "coverage.cover_radius"),
            (
                "/coverage/cover_radius",
                json!(1_000_000),
                "coverage.cover_radius",
            ),
            (
                "/coverage/calibration",
                json!({"kind": "logistic", "a": 1e39, "b": 0}),
                "coverage.calibration",
            ),
            (
                "/calibration/coverage",
                json!({"kind": "anchored_logistic", "a": 1, "b": -1e39}),
                "calibration",
            ),
            (
                "/matcher_calibration/learned_shared_map/calibration",
                json!({"kind": "logistic", "a": 1e39, "b": 0}),
                "matcher_calibration",
            ),
            ("/best_backend", json!("bogus"), "best_backend"),
            ("/backbone", json!("superpoint"), "backbone"),
            ("/format", json!("mesa-similarity-head/0"), "format"),
        ];
        let dir = temp_dir("bad");
        for (pointer, value, field) in cases {
            write_variant(&dir, pointer, value.clone());
            let e = match ModelCard::load(&dir) {
                Err(e) => e.to_string(),
                Ok(_) => panic!("{pointer} = {value} accepted"),
            };
            assert!(
                e.contains(&dir.join(CARD_FILE).display().to_string()),
                "{pointer} = {value}: the path is missing from {e}"
            );
            assert!(
                e.contains(&format!("`{field}`")),
                "{pointer} = {value}: the field {field} is missing from {e}"
            );
            assert!(e.len() < 400, "{pointer} = {value}: message too long: {e}");
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_card_that_is_not_a_card_names_the_file() {
        let dir = temp_dir("garbage");
        std::fs::write(dir.join(CARD_FILE), "{\"format\": 3").unwrap();
        let e = ModelCard::load(&dir).unwrap_err().to_string();
        assert!(e.contains(CARD_FILE), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    /// Weights of another shape than the card's: an error naming the weights file, one short
    /// message (no C++ stack).
    #[test]
    fn weights_of_another_shape_are_a_short_error() {
        let dir = temp_dir("shape");
        let small = HeadConfig {
            d_model: 16,
            n_heads: 2,
            ..Default::default()
        };
        let card = blank_card("random-projection", AreaImageConfig::default(), small);
        LearnedModel::new(card.clone(), Device::Cpu)
            .save(&dir)
            .unwrap();
        let mut bigger = card;
        bigger.head.d_model = 32;
        bigger.save(&dir).unwrap();
        let e = LearnedModel::load(&dir, Device::Cpu)
            .unwrap_err()
            .to_string();
        assert!(e.contains(WEIGHTS_FILE), "{e}");
        assert!(e.len() < 600, "{} chars: {e}", e.len());
        std::fs::remove_dir_all(&dir).ok();
    }
}
