//! Synthetic piecewise-planar indoor scenes with exact ground truth (docs/synthetic-scenes.md).
//!
//! A small ray caster renders a textured room (floor, ceiling, four walls) holding boxes,
//! slabs and panels from two pinhole cameras, giving per pixel the colour, the depth along the
//! optical axis and the id of the surface hit; from those come exact instance masks (a SAM
//! stand-in), and [`gt`] warps pixels and boxes between the views (docs/evaluation.md).
//!
//! * Geometry is the workspace's one `mesa-geometry` ([`Vec3`], [`Mat3`], rigid transforms
//!   `b_from_a`, [`Intrinsics`] in the OpenCV convention; camera axes +z forward, x right,
//!   y down). Cameras are placed with a corner-origin principal point (the image centre
//!   `(w/2, h/2)` of the mesa-core image frame, [`Intrinsics::from_hfov`]) and the files write
//!   `K` in that convention, both through the named conversions of `mesa-geometry`.
//! * [`scene`]: the scene model and its id scheme; [`texture`]: procedural textures.
//! * [`render`]: [`render_view`]; [`generate`]: [`generate_pair`] from a seed.
//! * [`gt`]: ground-truth warps; [`masks`]: masks from id maps; [`io`]: the output folder;
//!   [`viz`]: side-by-side quick looks.
#![warn(missing_docs)]
#![forbid(unsafe_code)]

pub mod error;
pub mod generate;
pub mod gt;
pub mod io;
pub mod masks;
pub mod photos;
mod pinhole;
pub mod render;
pub mod scene;
pub mod texture;
pub mod viz;

pub use error::SynthError;
pub use generate::{generate_pair, PairParams, SyntheticPair, Viewpoint, ViewpointRanges};
pub use mesa_core::Size;
pub use mesa_geometry::{Intrinsics, Mat3, RigidTransform, Vec3};
pub use render::{
    blur_colour, render_view, Camera, DepthMap, IdMap, Lighting, Raster, RenderMode, RenderedView,
};
pub use scene::Scene;
pub use texture::{PhotoSet, Texture};
