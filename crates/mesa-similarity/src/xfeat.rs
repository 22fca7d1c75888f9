//! The XFeat backbone (crate `mesa-xfeat`) behind [`DenseBackbone`]: frozen, batch norm folded
//! into the convolutions, dense 64-d descriptors at 1/8, L2-normalised.

use std::path::{Path, PathBuf};

use mesa_xfeat::{BatchNormMode, XFeat};
use tch::{Device, Tensor};

use crate::backbone::DenseBackbone;
use crate::SimilarityError;

/// Frozen XFeat giving its dense 64-d descriptors at 1/8.
#[derive(Debug)]
pub struct XFeatBackbone {
    xfeat: XFeat,
}

impl XFeatBackbone {
    /// The wrapped network.
    pub fn xfeat(&self) -> &XFeat {
        &self.xfeat
    }

    /// One pass on a blank `width × height` image (rounded up to multiples of 32), so that
    /// libtorch's one-time set-up (≈ 25 ms on 2 CPU cores) is paid at load time, not by the
    /// first image pair.
    pub fn warm_up(&self, width: u32, height: u32) -> Result<(), SimilarityError> {
        let (w, h) = (
            width.div_ceil(32).max(1) * 32,
            height.div_ceil(32).max(1) * 32,
        );
        let blank = Tensor::zeros(
            [1, 1, h as i64, w as i64],
            (tch::Kind::Float, self.xfeat.device()),
        );
        self.dense(&blank).map(|_| ())
    }
}

/// The default weights path (`$MESA_WEIGHTS_DIR`, else the project's `weights/`).
pub fn default_weights() -> PathBuf {
    mesa_xfeat::resolve_weights_path(None)
}

/// Loads XFeat weights (safetensors) onto `device`; a missing file is
/// [`SimilarityError::WeightsMissing`] naming it.
pub fn load(weights: &Path, device: Device) -> Result<XFeatBackbone, SimilarityError> {
    if !weights.exists() {
        return Err(SimilarityError::WeightsMissing {
            path: weights.to_path_buf(),
        });
    }
    let xfeat = XFeat::load_with(Some(weights), device, BatchNormMode::Fused).map_err(|e| {
        SimilarityError::BadFile {
            path: weights.to_path_buf(),
            message: e.to_string(),
        }
    })?;
    Ok(XFeatBackbone { xfeat })
}

impl DenseBackbone for XFeatBackbone {
    fn name(&self) -> &str {
        "xfeat"
    }
    fn descriptor_dim(&self) -> i64 {
        64
    }
    fn device(&self) -> Device {
        self.xfeat.device()
    }
    fn dense(&self, gray: &Tensor) -> Result<Tensor, SimilarityError> {
        let feats = self
            .xfeat
            .forward_features(gray)
            .map_err(|e| SimilarityError::Backbone(e.to_string()))?;
        Ok(tch::no_grad(|| {
            let n = feats
                .norm_scalaropt_dim(2, [1i64].as_slice(), true)
                .clamp_min(1e-12);
            &feats / n
        }))
    }
}
