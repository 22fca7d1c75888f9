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

/// The model card (JSON). Fields the runtime needs are typed; the training record and measured
/// figures are free-form JSON.
#[derive(Debug, Clone, Serialize, Deserialize)]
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
    /// Backend that scored best on the held-out evaluation (the `mesa match` default).
    pub best_backend: String,
    /// Feature mode the head was trained for (its area descriptors come from per-area passes or
    /// from the shared whole-image map).
    #[serde(default)]
    pub feature_mode: crate::backends::FeatureMode,
    /// Feature mode of the best backend on the held-out evaluation (the `mesa match` default).
    #[serde(default)]
    pub best_feature_mode: crate::backends::FeatureMode,
    /// Training record: data, steps, loss, wall time, machine, exact command …
    pub training: serde_json::Value,
    /// Validation figures (patch ROC-AUC, pair ROC-AUC, ranking accuracy, calibrated means).
    pub validation: serde_json::Value,
    /// Held-out evaluation per set and backend.
    pub evaluation: serde_json::Value,
}

/// A calibration chosen at the level of the area matcher, with how it was chosen.
#[derive(Debug, Clone, Serialize, Deserialize)]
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

    /// Reads `dir/card.json`.
    pub fn load(dir: &Path) -> Result<Self, SimilarityError> {
        let path = dir.join(CARD_FILE);
        if !path.exists() {
            return Err(SimilarityError::WeightsMissing { path });
        }
        let text = std::fs::read_to_string(&path).map_err(|e| SimilarityError::BadFile {
            path: path.clone(),
            message: e.to_string(),
        })?;
        let card: ModelCard =
            serde_json::from_str(&text).map_err(|e| SimilarityError::BadFile {
                path: path.clone(),
                message: e.to_string(),
            })?;
        if card.format != CARD_FORMAT {
            return Err(SimilarityError::BadFile {
                path,
                message: format!("format {:?}, expected {CARD_FORMAT:?}", card.format),
            });
        }
        Ok(card)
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
                message: e.to_string(),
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
        let dev = self.vs.device();
        let (_, _, sim) = tch::no_grad(|| {
            self.head
                .activity(&desc0.to_device(dev), &desc1.to_device(dev), grid, grid)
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
    }
}
