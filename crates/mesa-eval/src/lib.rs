//! Evaluation of mesa-rs (docs/evaluation.md): whether area matches are right and whether MESA's
//! point matches give better relative poses.
//!
//! * [`geometry`]: the workspace's one 3-D geometry, `mesa-geometry` re-exported ([`Vec3`],
//!   [`Mat3`], [`Intrinsics`] in the OpenCV convention, [`RigidTransform`] `b_from_a`).
//! * [`five_point`]: the Stewénius–Engels–Nistér 5-point essential-matrix solver.
//! * [`pose`]: RANSAC essential matrix + `recoverPose` cheirality vote (LoFTR protocol) and the
//!   pose error `max(angle R, angle t folded to ≤ 90°)`.
//! * [`lo_msac`]: LO-MSAC essential matrix (the evaluation's second pose estimator).
//! * [`auc`]: SuperGlue's `pose_auc`.
//! * [`gt`]: ground-truth geometry ([`GtGeometry`]: [`Homography`], [`DepthPose`]).
//! * [`area`]: AOR (and the authors' `aor_ref`), AMP in both variants, AreaNum, ACR.
//! * [`mma`]: mean matching accuracy of point matches.
//! * [`datasets`]: loaders for homography sets, RGB-D sequences and ScanNet.
//!
//! Frames: every point and box is in the **image frame** of its image (mesa-core convention: pixel
//! (i, j) covers [i, i+1) × [j, j+1), centre (i + 0.5, j + 0.5)). Intrinsics and homographies read
//! from datasets use the OpenCV convention (centre of pixel (0, 0) at (0, 0)); the conversion is
//! done once, inside [`Intrinsics`] and [`Homography`]. See `docs/evaluation.md`.
#![forbid(unsafe_code)]
#![warn(missing_docs)]
// `!(x > t)` is used on purpose: it is also true for NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod area;
pub mod auc;
pub mod datasets;
pub mod error;
pub mod five_point;
pub mod gt;
pub mod lo_msac;
pub mod mma;
pub mod pose;
pub mod synthetic;

pub use area::{
    aor, evaluate_area_pair, matchable_areas, summarise_areas, AorResult, AreaPairMetrics,
    AreaSummary,
};
pub use auc::{pose_auc, PoseAuc};
pub use error::EvalError;
pub use gt::{DepthMap, DepthPose, GtGeometry, Homography};
pub use mesa_core::Correspondence;
pub use mesa_geometry as geometry;
pub use mesa_geometry::{Intrinsics, Mat3, RigidTransform, Vec3};
pub use mma::{mma, Mma};
pub use pose::{
    estimate_relative_pose, pose_error, EssentialEstimator, PoseConfig, PoseError, PoseEstimate,
};
