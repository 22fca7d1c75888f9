//! Errors of the matcher.

use mesa_core::CoreError;

/// Everything that can go wrong while matching two Area Graphs.
#[derive(Debug, thiserror::Error)]
pub enum EnergyError {
    /// A configuration value is out of its allowed range.
    #[error("matcher config: {field} = {value} is invalid: {reason}")]
    InvalidConfig {
        /// The field name (as in the JSON presets).
        field: &'static str,
        /// The offending value, formatted.
        value: String,
        /// What the field must satisfy.
        reason: &'static str,
    },
    /// A configuration file could not be read or parsed.
    #[error("matcher config file {path}: {message}")]
    ConfigFile {
        /// The file.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// An Area Graph is inconsistent (an edge to an unknown node, a bad box, …).
    #[error("area graph {side}: {message}")]
    InvalidGraph {
        /// `"0"` or `"1"`: which image's graph.
        side: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The similarity backend failed or returned something unusable.
    #[error("similarity backend {backend}: {message}")]
    Similarity {
        /// The backend's name.
        backend: String,
        /// What went wrong.
        message: String,
    },
    /// The similarity backend reported an error.
    #[error(transparent)]
    Core(#[from] CoreError),
    /// The graph cut rejected a term (a non-finite similarity slipped through).
    #[error("graph cut: {0}")]
    GraphCut(#[from] mesa_graphcut::MrfError),
}
