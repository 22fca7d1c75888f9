//! Errors of the Area Graph stage.

use std::path::PathBuf;

use mesa_core::Size;

/// What can go wrong while configuring or building an Area Graph.
#[derive(Debug, thiserror::Error)]
pub enum AreaGraphError {
    /// A configuration value is out of range or inconsistent with another.
    #[error("invalid area-graph configuration: {0}")]
    Config(String),
    /// One field of the configuration is out of its range or inconsistent with another.
    #[error("invalid area-graph configuration: {field}: {message}")]
    InvalidField {
        /// The field, as spelled in the configuration file (`delta_low`, `graph_frame`, …).
        field: &'static str,
        /// What the field must satisfy, and the value it has.
        message: String,
    },
    /// A configuration file could not be read or parsed.
    #[error("cannot load area-graph configuration {path}: {message}")]
    ConfigFile {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The masks' frame cannot be mapped onto the graph frame (empty, or another aspect ratio).
    #[error(
        "masks of {}x{} cannot be resized to the graph frame {}x{} of an image of {}x{}: {reason}",
        masks.width, masks.height, graph.width, graph.height, image.width, image.height
    )]
    FrameMismatch {
        /// Frame of the masks.
        masks: Size,
        /// Graph frame of the configuration.
        graph: Size,
        /// Size of the image the masks belong to.
        image: Size,
        /// Why.
        reason: String,
    },
    /// One mask does not live in the frame its set declares.
    #[error("mask {index} has frame {}x{} but the mask set declares {}x{}", got.width, got.height, expected.width, expected.height)]
    MaskFrame {
        /// Index of the mask in the set.
        index: usize,
        /// Frame of that mask.
        got: Size,
        /// Frame of the set.
        expected: Size,
    },
    /// Writing an export failed.
    #[error("cannot serialise the area graph: {0}")]
    Serialise(String),
}
