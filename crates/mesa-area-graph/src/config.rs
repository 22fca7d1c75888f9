//! [`AreaGraphConfig`]: every threshold of Area Graph construction as a named field.

use std::path::Path;

use mesa_core::Size;
use serde::{Deserialize, Serialize};

use crate::AreaGraphError;

/// Largest accepted width or height of [`AreaGraphConfig::graph_frame`] (every mask, the
/// graph-frame images and the backbone's feature maps live in that frame: beyond this they do not
/// fit in memory).
pub const MAX_GRAPH_FRAME_SIDE: u32 = 4096;
/// Largest accepted [`AreaGraphConfig::kmeans_max_k`].
pub const MAX_KMEANS_K: usize = 1024;
/// Largest accepted [`AreaGraphConfig::kmeans_max_iterations`].
pub const MAX_KMEANS_ITERATIONS: usize = 100_000;

/// Parameters of Area Graph construction. Sizes are box areas in graph-frame px².
///
/// Loadable from JSON or TOML; missing fields take the defaults below.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AreaGraphConfig {
    /// Frame in which masks, areas and the graph live (default 640×480; each side at most
    /// [`MAX_GRAPH_FRAME_SIDE`]).
    pub graph_frame: Size,
    /// T_s: an area whose box is smaller than this is screened out (default 80² = 6400).
    pub min_area_size: f32,
    /// T_r: an area whose aspect max(w,h)/min(w,h) exceeds this is screened out (default 4).
    pub max_aspect: f32,
    /// Connected components whose box is smaller than this are dropped before screening
    /// (default 30² = 900).
    pub tiny_component_size: f32,
    /// TL: level i holds sizes in `[TL_i, TL_{i+1})`, i = 0..3
    /// (default [80², 130², 256², 390², 560²]). Areas of size ≥ TL_4 are merged into the root.
    pub level_thresholds: [f32; 5],
    /// δ_l: adjacency needs δ > δ_l (default 0.1).
    pub delta_low: f32,
    /// δ_h: inclusion needs δ ≥ δ_h (default 0.8).
    pub delta_high: f32,
    /// A screened-out area is fused into its nearest area only when their centres are closer
    /// than this, in px (default 100); otherwise it is dropped.
    pub fusion_max_centre_distance: f32,
    /// Two areas whose mean corner distance is below this (px) are near-duplicates; the larger
    /// is kept (default 50).
    pub duplicate_corner_distance: f32,
    /// Largest k tried by the completion k-means (default 16).
    pub kmeans_max_k: usize,
    /// Lloyd iterations at most per k-means run (default 100).
    pub kmeans_max_iterations: usize,
    /// Elbow rule: when the RMS distance of the orphan centres to their mean is below this (px),
    /// they form one cluster (default 50).
    pub elbow_min_spread: f32,
    /// Elbow rule: the knee k is accepted only when inertia(k) ≤ this · inertia(k−1); otherwise
    /// the curve has no knee and k = 1 (default 0.5).
    pub elbow_max_drop_ratio: f32,
    /// Keep each area's pixel mask (its component; the union for fused areas) in its node
    /// (default false: later stages use boxes only, and copying and unioning the bits costs
    /// about 2–3× the rest of the build; see docs/area-graph.md).
    pub keep_masks: bool,
}

impl Default for AreaGraphConfig {
    fn default() -> Self {
        Self {
            graph_frame: mesa_core::DEFAULT_GRAPH_FRAME,
            min_area_size: 80.0 * 80.0,
            max_aspect: 4.0,
            tiny_component_size: 30.0 * 30.0,
            level_thresholds: [
                80.0 * 80.0,
                130.0 * 130.0,
                256.0 * 256.0,
                390.0 * 390.0,
                560.0 * 560.0,
            ],
            delta_low: 0.1,
            delta_high: 0.8,
            fusion_max_centre_distance: 100.0,
            duplicate_corner_distance: 50.0,
            kmeans_max_k: 16,
            kmeans_max_iterations: 100,
            elbow_min_spread: 50.0,
            elbow_max_drop_ratio: 0.5,
            keep_masks: false,
        }
    }
}

impl AreaGraphConfig {
    /// Parses a JSON configuration.
    pub fn from_json_str(text: &str) -> Result<Self, AreaGraphError> {
        let c: Self =
            serde_json::from_str(text).map_err(|e| AreaGraphError::Config(e.to_string()))?;
        c.validate()?;
        Ok(c)
    }

    /// Parses a TOML configuration.
    pub fn from_toml_str(text: &str) -> Result<Self, AreaGraphError> {
        let c: Self = toml::from_str(text).map_err(|e| AreaGraphError::Config(e.to_string()))?;
        c.validate()?;
        Ok(c)
    }

    /// Loads a `.json` or `.toml` file (by extension; anything else is tried as TOML then JSON).
    pub fn load(path: &Path) -> Result<Self, AreaGraphError> {
        let file_err = |message: String| AreaGraphError::ConfigFile {
            path: path.to_path_buf(),
            message,
        };
        let text = std::fs::read_to_string(path).map_err(|e| file_err(e.to_string()))?;
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase());
        let parsed = match ext.as_deref() {
            Some("json") => Self::from_json_str(&text),
            Some("toml") => Self::from_toml_str(&text),
            _ => Self::from_toml_str(&text).or_else(|_| Self::from_json_str(&text)),
        };
        parsed.map_err(|e| file_err(e.to_string()))
    }

    /// Checks ranges and consistency; the error names the offending field
    /// ([`AreaGraphError::InvalidField`]).
    pub fn validate(&self) -> Result<(), AreaGraphError> {
        fn bad(field: &'static str, message: String) -> Result<(), AreaGraphError> {
            Err(AreaGraphError::InvalidField { field, message })
        }
        let f = self.graph_frame;
        if f.width == 0
            || f.height == 0
            || f.width > MAX_GRAPH_FRAME_SIDE
            || f.height > MAX_GRAPH_FRAME_SIDE
        {
            return bad(
                "graph_frame",
                format!(
                    "{}x{}: width and height must be in 1..={MAX_GRAPH_FRAME_SIDE}",
                    f.width, f.height
                ),
            );
        }
        let non_negative = [
            ("min_area_size", self.min_area_size),
            ("max_aspect", self.max_aspect),
            ("tiny_component_size", self.tiny_component_size),
            ("delta_low", self.delta_low),
            ("delta_high", self.delta_high),
            (
                "fusion_max_centre_distance",
                self.fusion_max_centre_distance,
            ),
            ("duplicate_corner_distance", self.duplicate_corner_distance),
            ("elbow_min_spread", self.elbow_min_spread),
            ("elbow_max_drop_ratio", self.elbow_max_drop_ratio),
        ];
        for (field, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, format!("{v}: must be a finite number >= 0"));
            }
        }
        // From here on every value is finite (and the checked ones >= 0).
        let tl = &self.level_thresholds;
        if tl.iter().any(|v| !v.is_finite()) || tl[0] <= 0.0 || tl.windows(2).any(|w| w[0] >= w[1])
        {
            return bad(
                "level_thresholds",
                format!("{tl:?}: must be finite, positive and increasing"),
            );
        }
        if self.min_area_size < tl[0] {
            return bad(
                "min_area_size",
                format!(
                    "{} must be at least level_thresholds[0] ({}): every area needs a level",
                    self.min_area_size, tl[0]
                ),
            );
        }
        if self.max_aspect < 1.0 {
            return bad("max_aspect", format!("{}: must be >= 1", self.max_aspect));
        }
        if self.delta_high > 1.0 || self.delta_high <= 0.0 {
            return bad(
                "delta_high",
                format!("{}: must be in (0, 1]", self.delta_high),
            );
        }
        if self.delta_low >= self.delta_high {
            return bad(
                "delta_low",
                format!(
                    "{}: must be below delta_high ({}): need 0 <= delta_low < delta_high <= 1",
                    self.delta_low, self.delta_high
                ),
            );
        }
        if !(1..=MAX_KMEANS_K).contains(&self.kmeans_max_k) {
            return bad(
                "kmeans_max_k",
                format!("{}: must be in 1..={MAX_KMEANS_K}", self.kmeans_max_k),
            );
        }
        if !(1..=MAX_KMEANS_ITERATIONS).contains(&self.kmeans_max_iterations) {
            return bad(
                "kmeans_max_iterations",
                format!(
                    "{}: must be in 1..={MAX_KMEANS_ITERATIONS}",
                    self.kmeans_max_iterations
                ),
            );
        }
        Ok(())
    }

    /// The level of a box of `size` px², or `None` below TL_0 or at/above TL_4.
    pub fn level_of_size(&self, size: f32) -> Option<u8> {
        let tl = &self.level_thresholds;
        (0..4)
            .find(|&i| tl[i] <= size && size < tl[i + 1])
            .map(|i| i as u8)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers() {
        let c = AreaGraphConfig::default();
        c.validate().unwrap();
        assert_eq!(c.min_area_size, 6400.0);
        assert_eq!(c.level_thresholds[3], 152_100.0);
        assert_eq!(c.level_of_size(6399.0), None);
        assert_eq!(c.level_of_size(6400.0), Some(0));
        assert_eq!(c.level_of_size(16_900.0), Some(1));
        assert_eq!(c.level_of_size(313_599.0), Some(3));
        assert_eq!(c.level_of_size(313_600.0), None);
    }

    #[test]
    fn loads_partial_json_and_toml() {
        let j = AreaGraphConfig::from_json_str(
            r#"{"delta_high": 0.9, "graph_frame": {"width": 320, "height": 240}}"#,
        )
        .unwrap();
        assert_eq!(j.delta_high, 0.9);
        assert_eq!(j.graph_frame, Size::new(320, 240));
        assert_eq!(j.max_aspect, 4.0);
        let t = AreaGraphConfig::from_toml_str("max_aspect = 3.0\nkeep_masks = true\n").unwrap();
        assert_eq!(t.max_aspect, 3.0);
        assert!(t.keep_masks);
        let round = toml::to_string(&AreaGraphConfig::default()).unwrap();
        assert_eq!(
            AreaGraphConfig::from_toml_str(&round).unwrap(),
            AreaGraphConfig::default()
        );
    }

    #[test]
    fn rejects_bad_values() {
        assert!(AreaGraphConfig::from_json_str(r#"{"delta_low": 0.9}"#).is_err());
        assert!(AreaGraphConfig::from_json_str(r#"{"min_area_size": 10}"#).is_err());
        assert!(AreaGraphConfig::from_json_str(r#"{"level_thresholds": [1,2,2,4,5]}"#).is_err());
        assert!(AreaGraphConfig::from_json_str(r#"{"no_such_field": 1}"#).is_err());
        assert!(AreaGraphConfig::load(Path::new("/nonexistent/x.toml")).is_err());
    }

    /// The field each bad value is refused for (`(json, field)`), and the value in the message.
    #[test]
    fn every_refusal_names_its_field() {
        let cases = [
            (
                r#"{"graph_frame": {"width": 0, "height": 480}}"#,
                "graph_frame",
            ),
            (
                r#"{"graph_frame": {"width": 20000, "height": 20000}}"#,
                "graph_frame",
            ),
            (
                r#"{"graph_frame": {"width": 640, "height": 4097}}"#,
                "graph_frame",
            ),
            (r#"{"min_area_size": -1}"#, "min_area_size"),
            (r#"{"max_aspect": 0.5}"#, "max_aspect"),
            (r#"{"tiny_component_size": -5}"#, "tiny_component_size"),
            (r#"{"delta_low": 0.9, "delta_high": 0.8}"#, "delta_low"),
            (r#"{"delta_low": -0.1}"#, "delta_low"),
            (r#"{"delta_high": 1.5}"#, "delta_high"),
            (r#"{"delta_high": 0}"#, "delta_high"),
            (
                r#"{"fusion_max_centre_distance": -1}"#,
                "fusion_max_centre_distance",
            ),
            (
                r#"{"duplicate_corner_distance": -1}"#,
                "duplicate_corner_distance",
            ),
            (r#"{"elbow_min_spread": -1}"#, "elbow_min_spread"),
            (r#"{"elbow_max_drop_ratio": -1}"#, "elbow_max_drop_ratio"),
            (
                r#"{"level_thresholds": [0, 2, 3, 4, 5]}"#,
                "level_thresholds",
            ),
            (r#"{"kmeans_max_k": 0}"#, "kmeans_max_k"),
            (r#"{"kmeans_max_k": 100000}"#, "kmeans_max_k"),
            (r#"{"kmeans_max_iterations": 0}"#, "kmeans_max_iterations"),
        ];
        for (json, field) in cases {
            match AreaGraphConfig::from_json_str(json) {
                Err(AreaGraphError::InvalidField { field: f, message }) => {
                    assert_eq!(f, field, "{json}: {message}")
                }
                other => panic!("{json}: expected InvalidField({field}), got {other:?}"),
            }
        }
        // The largest frame is accepted.
        let c = AreaGraphConfig {
            graph_frame: Size::new(MAX_GRAPH_FRAME_SIDE, MAX_GRAPH_FRAME_SIDE),
            ..Default::default()
        };
        c.validate().unwrap();
    }

    #[test]
    fn file_errors_name_the_file_and_the_field() {
        let dir = std::env::temp_dir().join(format!("mesa-ag-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("g.json");
        std::fs::write(&p, r#"{"graph_frame": {"width": 20000, "height": 20000}}"#).unwrap();
        let e = AreaGraphConfig::load(&p).unwrap_err().to_string();
        assert!(e.contains("g.json") && e.contains("graph_frame"), "{e}");
        assert!(e.contains("4096"), "the bound is in the message: {e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
