//! [`MatcherConfig`]: every threshold and switch of area matching, with the paper's presets.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::EnergyError;

/// Weights (μ, α, β, γ) of the global matching energy.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnergyWeights {
    /// μ: weight of `E_self` (paper: 4).
    #[serde(rename = "self")]
    pub self_term: f32,
    /// α: weight of `E_parent` (paper: 2).
    pub parent: f32,
    /// β: weight of `E_children` (paper: 2).
    pub children: f32,
    /// γ: weight of `E_neighbour` (paper: 2).
    pub neighbour: f32,
}

impl Default for EnergyWeights {
    fn default() -> Self {
        Self {
            self_term: 4.0,
            parent: 2.0,
            children: 2.0,
            neighbour: 2.0,
        }
    }
}

/// How ABN pruning treats a child pair that has several next-level parent pairs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AbnRule {
    /// Prune `(k, l)` only when **every** next-level parent pair `(i, j)` has `M_S[i,j] < T_as`
    /// (default: a child of two parents is kept when one parent pair is similar).
    #[default]
    AllParents,
    /// Prune `(k, l)` when **any** next-level parent pair has `M_S[i,j] < T_as` (the literal
    /// reading of the paper's rule applied parent pair by parent pair; prunes more).
    AnyParent,
}

/// How the matches of the two directions (G⁰→G¹ and G¹→G⁰) are combined.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DirectionRule {
    /// Only matches found in both directions (box IoU ≥ `mutual_iou` on both sides; the paper's
    /// rule, default).
    #[default]
    Both,
    /// The matches of either direction (the reference code's behaviour).
    Union,
    /// The matches found in both directions, then the one-direction matches, best energy first,
    /// that neither repeat nor contradict a match already kept (see
    /// [`crate::combine_directions`]).
    Consistent,
}

impl std::str::FromStr for DirectionRule {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "both" => Ok(DirectionRule::Both),
            "union" => Ok(DirectionRule::Union),
            "consistent" => Ok(DirectionRule::Consistent),
            _ => Err(format!(
                "unknown direction rule '{s}' (both|union|consistent)"
            )),
        }
    }
}

/// Which entries of the similarity matrix are filled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SimilarityFill {
    /// Only the entries the cuts and energies need, plus (with ABN) the parent pairs that decide
    /// whether an entry is pruned (default).
    #[default]
    Lazy,
    /// The whole `|V⁰| × |V¹|` matrix, top-down (every entry ends computed or pruned).
    Full,
}

/// All parameters of graphical area matching (docs/energy.md). Serde form: the JSON presets under
/// `crates/mesa-energy/presets/`; absent fields take the indoor defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MatcherConfig {
    /// Level `l*` of the source nodes (paper: 1, level 0 smallest).
    pub source_level: u8,
    /// λ of the AMRF pairwise term `λ·IoU(a_i, a_j)·[x_i ≠ x_j]` (paper: 0.1).
    pub lambda: f32,
    /// `T_as`: an entry below it prunes its next-level child pairs (paper: 0.05).
    pub abn_threshold: f32,
    /// Parent-pair rule of ABN pruning.
    pub abn_rule: AbnRule,
    /// (μ, α, β, γ) of the global energy.
    pub weights: EnergyWeights,
    /// `T_Emax`: a source whose best energy exceeds it has no match (indoor 0.35, outdoor 0.30,
    /// driving 0.25).
    pub max_energy: f32,
    /// `T_Er`: candidates whose energy is within this of the best are fused (paper: 0.1).
    pub energy_range: f32,
    /// Box IoU, on both sides, for a forward and a backward match to count as the same match.
    pub mutual_iou: f32,
    /// Ablation `--refine self`: rank candidates by `E_self` alone instead of `E_G`.
    pub refine_self: bool,
    /// Ablation `--no-abn`: no pruning; every needed entry is computed.
    pub no_abn: bool,
    /// Ablation `--dense-csd`: no graph; each source takes the best-similarity area among all
    /// non-root areas of the other image (no cut, no context energy, no pruning).
    pub dense_csd: bool,
    /// How the two directions' matches are combined (`--directions`).
    pub directions: DirectionRule,
    /// Which similarity entries are filled.
    pub fill: SimilarityFill,
    /// Whether the root (whole image) counts as a parent in `E_parent`. Off by default: the two
    /// roots are always "similar", so with it every `E_parent` is near 0 and carries nothing.
    pub root_in_energy: bool,
}

impl Default for MatcherConfig {
    fn default() -> Self {
        Self::indoor()
    }
}

impl MatcherConfig {
    /// Paper defaults with `T_Emax = 0.35` (indoor, ScanNet).
    pub fn indoor() -> Self {
        Self {
            source_level: 1,
            lambda: 0.1,
            abn_threshold: 0.05,
            abn_rule: AbnRule::AllParents,
            weights: EnergyWeights::default(),
            max_energy: 0.35,
            energy_range: 0.1,
            mutual_iou: 0.5,
            refine_self: false,
            no_abn: false,
            dense_csd: false,
            directions: DirectionRule::Both,
            fill: SimilarityFill::Lazy,
            root_in_energy: false,
        }
    }

    /// Paper defaults with `T_Emax = 0.30` (outdoor, MegaDepth).
    pub fn outdoor() -> Self {
        Self {
            max_energy: 0.30,
            ..Self::indoor()
        }
    }

    /// Paper defaults with `T_Emax = 0.25` (driving, KITTI).
    pub fn driving() -> Self {
        Self {
            max_energy: 0.25,
            ..Self::indoor()
        }
    }

    /// A preset by name: `indoor`, `outdoor` or `driving`.
    pub fn preset(name: &str) -> Result<Self, EnergyError> {
        match name {
            "indoor" => Ok(Self::indoor()),
            "outdoor" => Ok(Self::outdoor()),
            "driving" => Ok(Self::driving()),
            _ => Err(EnergyError::InvalidConfig {
                field: "preset",
                value: name.to_string(),
                reason: "must be indoor, outdoor or driving",
            }),
        }
    }

    /// Parses and validates a JSON config.
    pub fn from_json_str(text: &str) -> Result<Self, EnergyError> {
        let config: Self = serde_json::from_str(text).map_err(|e| EnergyError::ConfigFile {
            path: "<string>".into(),
            message: e.to_string(),
        })?;
        config.validate()?;
        Ok(config)
    }

    /// Reads, parses and validates a JSON config file.
    pub fn load(path: &Path) -> Result<Self, EnergyError> {
        let file_error = |message: String| EnergyError::ConfigFile {
            path: path.display().to_string(),
            message,
        };
        let text = std::fs::read_to_string(path).map_err(|e| file_error(e.to_string()))?;
        let config: Self = serde_json::from_str(&text).map_err(|e| file_error(e.to_string()))?;
        config.validate()?;
        Ok(config)
    }

    /// Checks every field's range.
    pub fn validate(&self) -> Result<(), EnergyError> {
        fn check(
            field: &'static str,
            value: f32,
            ok: bool,
            reason: &'static str,
        ) -> Result<(), EnergyError> {
            if ok && value.is_finite() {
                Ok(())
            } else {
                Err(EnergyError::InvalidConfig {
                    field,
                    value: value.to_string(),
                    reason,
                })
            }
        }
        if self.source_level > 3 {
            return Err(EnergyError::InvalidConfig {
                field: "source_level",
                value: self.source_level.to_string(),
                reason: "must be in 0..=3 (the graph has levels 0 to 3)",
            });
        }
        let unit = "must be a finite number in [0, 1]";
        let in_unit = |v: f32| (0.0..=1.0).contains(&v);
        check(
            "lambda",
            self.lambda,
            self.lambda >= 0.0,
            "must be finite and >= 0",
        )?;
        check(
            "abn_threshold",
            self.abn_threshold,
            in_unit(self.abn_threshold),
            unit,
        )?;
        check(
            "max_energy",
            self.max_energy,
            in_unit(self.max_energy),
            unit,
        )?;
        check(
            "energy_range",
            self.energy_range,
            in_unit(self.energy_range),
            unit,
        )?;
        check(
            "mutual_iou",
            self.mutual_iou,
            in_unit(self.mutual_iou),
            unit,
        )?;
        let w = &self.weights;
        for (field, v) in [
            ("weights.self", w.self_term),
            ("weights.parent", w.parent),
            ("weights.children", w.children),
            ("weights.neighbour", w.neighbour),
        ] {
            check(field, v, v >= 0.0, "must be finite and >= 0")?;
        }
        check(
            "weights.self",
            w.self_term,
            w.self_term > 0.0,
            "must be > 0 (E_self is the only term every candidate has)",
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_differ_only_in_max_energy() {
        let indoor = MatcherConfig::indoor();
        assert_eq!(indoor.max_energy, 0.35);
        assert_eq!(MatcherConfig::outdoor().max_energy, 0.30);
        assert_eq!(MatcherConfig::driving().max_energy, 0.25);
        assert_eq!(
            MatcherConfig {
                max_energy: 0.35,
                ..MatcherConfig::driving()
            },
            indoor
        );
        assert!(MatcherConfig::preset("moon").is_err());
    }

    #[test]
    fn preset_files_equal_constructors() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("presets");
        for name in ["indoor", "outdoor", "driving"] {
            let loaded = MatcherConfig::load(&dir.join(format!("{name}.json"))).unwrap();
            assert_eq!(loaded, MatcherConfig::preset(name).unwrap(), "{name}");
        }
    }

    #[test]
    fn json_round_trip_and_partial_files() {
        let c = MatcherConfig::outdoor();
        let text = serde_json::to_string(&c).unwrap();
        assert_eq!(MatcherConfig::from_json_str(&text).unwrap(), c);
        let partial =
            MatcherConfig::from_json_str(r#"{"max_energy": 0.2, "directions": "union"}"#).unwrap();
        assert_eq!(partial.max_energy, 0.2);
        assert_eq!(partial.directions, DirectionRule::Union);
        assert_eq!(partial.lambda, 0.1);
    }

    #[test]
    fn bad_values_are_named() {
        let err = MatcherConfig::from_json_str(r#"{"abn_threshold": 1.5}"#).unwrap_err();
        assert!(err.to_string().contains("abn_threshold"), "{err}");
        let err = MatcherConfig::from_json_str(
            r#"{"weights": {"self": 0, "parent": 2, "children": 2, "neighbour": 2}}"#,
        )
        .unwrap_err();
        assert!(err.to_string().contains("weights.self"), "{err}");
        let err = MatcherConfig::from_json_str(r#"{"lamda": 0.1}"#).unwrap_err();
        assert!(err.to_string().contains("lamda"), "{err}");
        let err = MatcherConfig::from_json_str(r#"{"source_level": 4}"#).unwrap_err();
        assert!(err.to_string().contains("source_level"), "{err}");
        let err = MatcherConfig::from_json_str(r#"{"lambda": -1}"#).unwrap_err();
        assert!(err.to_string().contains("lambda"), "{err}");
        let err = MatcherConfig::load(Path::new("/nonexistent/x.json")).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/x.json"), "{err}");
    }
}
