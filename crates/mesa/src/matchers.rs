//! One loaded point matcher per kind, shared by every consumer of a pipeline: the whole-image
//! evidence pass of the `lighterglue` similarity (and `combined`, `auto`'s wide attempt, a head
//! that reads point evidence) and A2PM's point matcher inside the crops.
//!
//! Each shared matcher also keeps the result of its last whole-image evidence pass: when A2PM
//! later hands it exactly the same two images with the same keypoint budget (its global match
//! collection on a pair whose graph frame is the matcher's input size), the matches are reused
//! instead of computed again. The key is the pixels themselves, so a reuse is always exact.

use std::cell::{OnceCell, RefCell};
use std::rc::Rc;

use mesa_core::{CoreError, Correspondence, PointMatcher, RgbImage, Size};
use mesa_lightglue::{AlikedLightGlue, XFeatLighterGlue};
use tch::Device;

use crate::MesaError;

/// The networks of one matcher kind.
enum Model {
    XFeatLighterGlue(Box<XFeatLighterGlue>),
    AlikedLightGlue(Box<AlikedLightGlue>),
}

impl Model {
    fn name(&self) -> &'static str {
        match self {
            Self::XFeatLighterGlue(_) => "xfeat-lighterglue",
            Self::AlikedLightGlue(_) => "aliked-lightglue",
        }
    }

    /// Matches two images; `top_k` keypoints per image for XFeat (ALIKED keeps every keypoint
    /// above its detection threshold).
    fn match_images(
        &mut self,
        image0: &RgbImage,
        image1: &RgbImage,
        top_k: usize,
    ) -> Result<Vec<Correspondence>, CoreError> {
        let name = self.name();
        match self {
            Self::XFeatLighterGlue(m) => {
                m.top_k = top_k;
                m.match_images(image0, image1)
            }
            Self::AlikedLightGlue(m) => m.match_images(image0, image1),
        }
        .map_err(|e| CoreError::backend(name, e))
    }
}

/// A whole-image pass kept for reuse: the two images, the keypoint budget, the matches.
struct KeptPass {
    image0: RgbImage,
    image1: RgbImage,
    top_k: usize,
    matches: Vec<Correspondence>,
}

/// One loaded matcher and its last evidence pass.
struct Shared {
    model: Model,
    kept: Option<KeptPass>,
}

impl Shared {
    fn run(
        &mut self,
        image0: &RgbImage,
        image1: &RgbImage,
        top_k: usize,
        keep: bool,
    ) -> Result<Vec<Correspondence>, CoreError> {
        if let Some(k) = &self.kept {
            if k.top_k == top_k && k.image0 == *image0 && k.image1 == *image1 {
                tracing::debug!(matcher = self.model.name(), "reused the evidence pass");
                return Ok(k.matches.clone());
            }
        }
        let matches = self.model.match_images(image0, image1, top_k)?;
        if keep {
            self.kept = Some(KeptPass {
                image0: image0.clone(),
                image1: image1.clone(),
                top_k,
                matches: matches.clone(),
            });
        }
        Ok(matches)
    }
}

/// Which shared matcher.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum SharedKind {
    /// XFeat + LighterGlue.
    XFeatLighterGlue,
    /// ALIKED + LightGlue.
    AlikedLightGlue,
}

/// The pipeline's matchers, each loaded (and warmed up for the graph frame) on first use.
pub(crate) struct SharedMatchers {
    device: Device,
    frame: Size,
    xfeat_lighterglue: OnceCell<Rc<RefCell<Shared>>>,
    aliked_lightglue: OnceCell<Rc<RefCell<Shared>>>,
}

impl SharedMatchers {
    /// No matcher loaded yet; they will run on `device` and be warmed up for `frame`.
    pub(crate) fn new(device: Device, frame: Size) -> Self {
        Self {
            device,
            frame,
            xfeat_lighterglue: OnceCell::new(),
            aliked_lightglue: OnceCell::new(),
        }
    }

    /// The shared matcher of `kind`, loaded and warmed up (with `top_k` XFeat keypoints, the
    /// first consumer's budget) on first use.
    fn get(&self, kind: SharedKind, top_k: usize) -> Result<Rc<RefCell<Shared>>, MesaError> {
        let cell = match kind {
            SharedKind::XFeatLighterGlue => &self.xfeat_lighterglue,
            SharedKind::AlikedLightGlue => &self.aliked_lightglue,
        };
        if let Some(s) = cell.get() {
            return Ok(Rc::clone(s));
        }
        let model = match kind {
            SharedKind::XFeatLighterGlue => {
                let mut m = XFeatLighterGlue::load(None, None, self.device)?;
                // Warmed up at the budget it will run with: libtorch's set-up (and its memory)
                // follows the keypoint count.
                m.top_k = top_k;
                m.warm_up(self.frame)?;
                Model::XFeatLighterGlue(Box::new(m))
            }
            SharedKind::AlikedLightGlue => {
                let m = AlikedLightGlue::load(None, None, self.device)?;
                m.warm_up(self.frame)?;
                Model::AlikedLightGlue(Box::new(m))
            }
        };
        let shared = Rc::new(RefCell::new(Shared { model, kept: None }));
        Ok(Rc::clone(cell.get_or_init(|| shared)))
    }

    /// A whole-image evidence pass with matcher `kind` (`top_k` XFeat keypoints per image),
    /// kept for reuse by the same matcher's A2PM.
    pub(crate) fn evidence_matcher(
        &self,
        kind: SharedKind,
        top_k: usize,
    ) -> Result<EvidenceMatcherFn, MesaError> {
        let shared = self.get(kind, top_k)?;
        Ok(Box::new(move |a: &RgbImage, b: &RgbImage| {
            shared
                .try_borrow_mut()
                .map_err(|_| CoreError::backend("matcher", "re-entrant use"))?
                .run(a, b, top_k, true)
        }))
    }

    /// The A2PM point matcher of `kind` (`top_k` XFeat keypoints per crop).
    pub(crate) fn point_matcher(
        &self,
        kind: SharedKind,
        top_k: usize,
    ) -> Result<Box<dyn PointMatcher>, MesaError> {
        Ok(Box::new(SharedPointMatcher {
            shared: self.get(kind, top_k)?,
            top_k,
            name: match kind {
                SharedKind::XFeatLighterGlue => "xfeat-lighterglue",
                SharedKind::AlikedLightGlue => "aliked-lightglue",
            },
        }))
    }
}

/// A loaded matcher on two images.
pub(crate) type EvidenceMatcherFn =
    Box<dyn Fn(&RgbImage, &RgbImage) -> Result<Vec<Correspondence>, CoreError>>;

/// A2PM's view of a shared matcher.
struct SharedPointMatcher {
    shared: Rc<RefCell<Shared>>,
    top_k: usize,
    name: &'static str,
}

impl PointMatcher for SharedPointMatcher {
    fn name(&self) -> &str {
        self.name
    }

    fn match_pair(
        &mut self,
        crop0: &RgbImage,
        crop1: &RgbImage,
    ) -> Result<Vec<Correspondence>, CoreError> {
        self.shared
            .try_borrow_mut()
            .map_err(|_| CoreError::backend(self.name, "re-entrant use"))?
            .run(crop0, crop1, self.top_k, false)
    }
}
