//! The pipeline's policy in one place: every default that [`crate::Pipeline`], `mesa match`,
//! `mesa batch` and `cargo xtask eval` start from, and the rules of `auto`.
//!
//! Model cards describe models (shape, calibrations, measured figures); what the pipeline does
//! with a model is decided here. Library crates keep their own defaults for their own
//! parameters (the Area Graph's thresholds, the energy's λ, a crop's size); the values here are
//! the pipeline's choices among them, and each names where its figures are recorded
//! (`docs/results/`).

use mesa_energy::DirectionRule;

use crate::AreaMatcherConfig;

/// The matcher preset (`indoor`, `outdoor`, `driving`) of `mesa match --preset`.
pub const PRESET: &str = "indoor";

/// The learned-similarity model folder, below each search root (`mesa_core::weights`).
pub const MODEL_DIR: &str = mesa_core::DEFAULT_SIMILARITY_MODEL_DIR;

/// SAM's prompt grid of the exact mode: points per side (SAM's own default).
pub const SAM_POINTS_PER_SIDE: u32 = 32;

/// SAM's automatic mode: `exact` (SAM's 32×32 grid). `fast` (a 4×4 grid, then up to 96 prompts
/// where no kept mask covers the image) takes 5–7 s against 38 s per image on 2 cores and finds
/// 88 % of the exact mode's masks ≥ 1 % of the image at IoU ≥ 0.8, but MESA matches worse with
/// its masks: rgbd-kinect 2.0 against 2.9 areas per pair and AUC@5 57.2 against 61.8;
/// scannet-wide (640×480) AUC@5/10/20 12.9 / 20.8 / 29.6 against 18.4 / 31.6 / 37.2
/// (docs/sam.md, "Fast mode against exact").
#[cfg(feature = "models")]
pub const SAM_MODE: mesa_sam::SamMode = mesa_sam::SamMode::Exact;

/// Keypoints per crop of the A2PM point matcher (XFeat-based matchers).
pub const POINT_TOP_K: usize = 2048;

/// XFeat keypoints per graph-frame image of the whole-image LighterGlue evidence pass.
pub const EVIDENCE_TOP_K: u32 = 2048;

/// A2PM global match collection: also match the whole images when the matched areas cover less
/// than this share of either image (`docs/a2pm.md`, "Global match collection").
pub const GLOBAL_COLLECT_BELOW: f32 = mesa_a2pm::GLOBAL_COLLECT_BELOW;

/// A2PM: EGAM, geometric area matching (`docs/a2pm.md`, "EGAM"): off. By the LoFTR RANSAC pose
/// it loses AUC@5 on synthetic-wide (37.1 → 33.7) and AUC@20 on scannet-wide (19.4 → 12.5);
/// with a MAGSAC-class final estimator it is the best on synthetic-wide
/// (docs/results/2026-12-24-a2pm-protocol-egam.md).
pub const EGAM: bool = false;

/// EGAM's rejection factor α: the reference's 3.5.
pub const EGAM_ALPHA: f64 = mesa_a2pm::egam::DEFAULT_ALPHA;

/// Resolution policy (`docs/a2pm.md`, "Resolution policy"), part 1: the frame areas are found in
/// (Area Graph, similarity, graph cut). SAM sees the original image (its own 1024 resize); the
/// A2PM crops are cut from the original image; correspondences are in each image's own frame.
pub const GRAPH_FRAME: mesa_core::Size = mesa_core::DEFAULT_GRAPH_FRAME;

/// Resolution policy, part 2: the A2PM crop every point matcher is given (ARPM, from the
/// original pixels; ALIKED resizes it to its 1024 working size).
pub const CROP_SIZE: mesa_core::Size = mesa_a2pm::DEFAULT_CROP_SIZE;

/// `auto`'s wide attempt: the level of its source areas (level 0 smallest; the first attempt
/// keeps the preset's). Small areas seen tens of degrees apart rarely have a counterpart whose
/// box overlaps theirs well.
pub const WIDE_SOURCE_LEVEL: u8 = 2;

/// `auto`'s wide attempt: the direction rule, unless the caller chose one.
pub const WIDE_DIRECTIONS: DirectionRule = DirectionRule::Consistent;

/// `auto`'s wide attempt: the global-collection threshold of the pairs it answers (1: always
/// match the whole images too: on pairs tens of degrees apart the area matches' points are too
/// few and too concentrated for a pose).
pub const WIDE_GLOBAL_COLLECT: f32 = 1.0;

/// `auto`'s trigger: a pair gets the wide attempt when the first attempt matched no area.
pub fn needs_wide_attempt(first_attempt_matches: usize) -> bool {
    first_attempt_matches == 0
}

/// `auto`'s wide attempt's configuration, from the first attempt's: source areas of level
/// [`WIDE_SOURCE_LEVEL`] (`wide_source_level` when given) and the direction rule
/// `directions` when the caller chose one, else [`WIDE_DIRECTIONS`].
pub fn wide_attempt_config(
    first: &AreaMatcherConfig,
    wide_source_level: u8,
    directions: Option<DirectionRule>,
) -> AreaMatcherConfig {
    let mut wide = first.clone();
    wide.matcher.source_level = wide_source_level;
    wide.matcher.directions = directions.unwrap_or(WIDE_DIRECTIONS);
    wide
}

/// The A2PM global-collection threshold of a pair; `answered_by_wide_attempt`: `auto`'s wide
/// attempt found its areas.
pub fn global_collect_for(
    global_collect: f32,
    wide_global_collect: f32,
    answered_by_wide_attempt: bool,
) -> f32 {
    if answered_by_wide_attempt {
        wide_global_collect
    } else {
        global_collect
    }
}

#[cfg(feature = "models")]
pub use models::*;

#[cfg(feature = "models")]
mod models {
    use crate::pipeline::{EvidenceMatcher, PointMatcherKind, SimilarityKind};
    use mesa_similarity::FeatureMode;

    /// The area similarity backend: `auto` (`learned`, then `combined` on pairs it leaves
    /// empty). Chosen on every set with pose GT (`docs/results/`).
    pub const SIMILARITY: SimilarityKind = SimilarityKind::Auto;

    /// Where area descriptors come from: one backbone pass per whole image.
    pub const FEATURE_MODE: FeatureMode = FeatureMode::SharedMap;

    /// Learned similarity: pairs whose calibrated coverage is below this skip the head.
    pub const GATE_COVERAGE: f32 = mesa_similarity::backends::DEFAULT_GATE_MIN_COVERAGE;

    /// Learned similarity: the head re-scores each area's this many best coverage candidates.
    pub const HEAD_TOP_K: usize = mesa_similarity::backends::DEFAULT_HEAD_TOP_K;

    /// Match-share pseudo-count κ of the `lighterglue` evidence.
    pub const EVIDENCE_KAPPA: f32 = mesa_similarity::point_matches::DEFAULT_MATCH_SHARE_KAPPA;

    /// The point matcher of the whole-image evidence pass.
    pub const EVIDENCE_MATCHER: EvidenceMatcher = EvidenceMatcher::XfeatLighterglue;

    /// The A2PM point matcher inside the matched areas (XFeat + LighterGlue; ALIKED + LightGlue
    /// loses inside MESA's crops on ScanNet, `docs/results/2026-12-24-point-matchers.md`).
    pub const POINT_MATCHER: PointMatcherKind = PointMatcherKind::XFeatLighterGlue;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_wide_attempt_changes_only_source_level_and_directions() {
        let first = AreaMatcherConfig::default();
        let wide = wide_attempt_config(&first, WIDE_SOURCE_LEVEL, None);
        assert_eq!(wide.matcher.source_level, WIDE_SOURCE_LEVEL);
        assert_eq!(wide.matcher.directions, WIDE_DIRECTIONS);
        let mut back = wide.clone();
        back.matcher.source_level = first.matcher.source_level;
        back.matcher.directions = first.matcher.directions;
        assert_eq!(back, first);
        let chosen = wide_attempt_config(&first, 0, Some(DirectionRule::Both));
        assert_eq!(chosen.matcher.directions, DirectionRule::Both);
        assert_eq!(chosen.matcher.source_level, 0);
    }

    #[test]
    fn only_empty_first_attempts_trigger_the_wide_one() {
        assert!(needs_wide_attempt(0));
        assert!(!needs_wide_attempt(1));
        assert_eq!(global_collect_for(0.6, 1.0, false), 0.6);
        assert_eq!(global_collect_for(0.6, 1.0, true), 1.0);
    }
}
