//! The similarity factories of the pipeline, built once from the model card and the loaded
//! models, and the per-pair memo they share ([`PairMemo`]).

use std::cell::RefCell;
use std::path::Path;
use std::rc::Rc;
use std::sync::Arc;

use mesa_core::{AreaSimilarity, CoreError, RgbImage, Size};
use mesa_similarity::backends::calibration_key;
use mesa_similarity::{
    CoverageConfig, CoverageSimilarity, DenseBackbone, DescriptorSimilarity, FeatureMode,
    LearnedModel, LearnedSimilarity, MatchShareConfig, MatchShareSimilarity, MaxSimilarity,
    ModelCard, PointMatchEvidence, RandomProjectionBackbone,
};
use tch::Device;

use crate::matchers::{SharedKind, SharedMatchers};
use crate::options::{EvidenceMatcher, PipelineOptions, SimilarityKind};
use crate::{MesaError, SimilarityFactory};

/// What the similarity factories of one pipeline share within one pair: the learned
/// similarity (its dense maps and per-area features) and the whole-image point-match
/// evidence, each made by the first consumer that needs it. [`crate::Pipeline`] clears it
/// before and after every pair.
#[derive(Default)]
pub(crate) struct PairMemo {
    learned: RefCell<Option<SharedSimilarityCell>>,
    evidence: RefCell<Option<PointMatchEvidence>>,
}

impl PairMemo {
    pub(crate) fn clear(&self) {
        self.learned.borrow_mut().take();
        self.evidence.borrow_mut().take();
    }

    /// The pair's learned similarity, made by `make` on first use.
    fn learned(
        &self,
        make: impl FnOnce() -> Result<Box<dyn AreaSimilarity>, CoreError>,
    ) -> Result<SharedSimilarityCell, CoreError> {
        if let Some(s) = self.learned.borrow().as_ref() {
            return Ok(Rc::clone(s));
        }
        let s = Rc::new(RefCell::new(make()?));
        *self.learned.borrow_mut() = Some(Rc::clone(&s));
        Ok(s)
    }

    /// The pair's point-match evidence, made by `make` on first use.
    fn evidence(
        &self,
        make: impl FnOnce() -> Result<PointMatchEvidence, CoreError>,
    ) -> Result<PointMatchEvidence, CoreError> {
        if let Some(e) = self.evidence.borrow().as_ref() {
            return Ok(e.clone());
        }
        let e = make()?;
        *self.evidence.borrow_mut() = Some(e.clone());
        Ok(e)
    }
}

/// One pair's similarity, held by every consumer that shares it.
type SharedSimilarityCell = Rc<RefCell<Box<dyn AreaSimilarity>>>;

/// A similarity shared by several consumers of one pair (`auto`'s two attempts).
struct SharedSimilarity(SharedSimilarityCell);

impl AreaSimilarity for SharedSimilarity {
    fn name(&self) -> &str {
        "learned"
    }

    fn score(
        &mut self,
        pairs: &[(mesa_core::AreaImageRef, mesa_core::AreaImageRef)],
    ) -> Result<Vec<f32>, CoreError> {
        let mut inner = self.0.try_borrow_mut().map_err(|_| {
            CoreError::backend("learned", "re-entrant use of the pair's similarity")
        })?;
        inner.score(pairs)
    }
}

/// What the similarity factories are built from.
pub(crate) struct Backends<'a> {
    pub(crate) model_dir: &'a Path,
    /// Whether the caller named the model folder.
    pub(crate) user_supplied: bool,
    pub(crate) card: &'a ModelCard,
    pub(crate) device: Device,
    pub(crate) mode: FeatureMode,
    pub(crate) frame: Size,
    pub(crate) options: &'a PipelineOptions,
    /// The pipeline's per-pair memo (one learned similarity and one evidence pass per pair).
    pub(crate) memo: Rc<PairMemo>,
    /// One loaded point matcher per kind.
    pub(crate) matchers: &'a SharedMatchers,
}

impl Backends<'_> {
    /// The similarity factory of `kind` (backbone and head warmed up for the graph frame).
    ///
    /// The backbone and model are shared by the factory's similarities within one thread (tch
    /// tensors are not `Sync`).
    #[allow(clippy::arc_with_non_send_sync)]
    pub(crate) fn factory(&self, kind: SimilarityKind) -> Result<SimilarityFactory, MesaError> {
        let (gate_coverage, head_top_k) = (self.options.gate_coverage, self.options.head_top_k);
        if !(0.0..=1.0).contains(&gate_coverage) {
            return Err(MesaError::InvalidOption {
                option: "gate_coverage",
                message: format!("{gate_coverage}: must lie in [0, 1]"),
            });
        }
        // Every backend's calibration (raw score → [0, 1] with true ≈ 1, false ≈ 0) is fitted on
        // validation pairs and stored in the model card.
        let (card, mode, device) = (self.card, self.mode, self.device);
        let area = card.area;
        let coverage = CoverageConfig {
            calibration: card.matcher_calibration_for(&calibration_key("coverage", mode)),
            ..card.coverage
        };
        let descriptor_calibration =
            card.matcher_calibration_for(&calibration_key("descriptor", mode));
        let frame = self.frame;
        // The dense backbone of the learned, coverage and descriptor backends, loaded only for
        // them; which one is the model's (its card's `backbone`).
        let load_backbone = || -> Result<Arc<dyn DenseBackbone>, MesaError> {
            if card.backbone == "random-projection" {
                // The training-free stand-in (tests, weight-free runs): nothing to load.
                let dim = card.head.descriptor_dim;
                return Ok(Arc::new(RandomProjectionBackbone::new(0, dim)));
            }
            let weights = mesa_similarity::xfeat::default_weights();
            let backbone = Arc::new(mesa_similarity::xfeat::load(&weights, device)?);
            // One-time libtorch set-up at load time rather than inside the first pair's timings.
            backbone.warm_up(frame.width, frame.height)?;
            Ok(backbone)
        };
        let backend = |e: mesa_similarity::SimilarityError| CoreError::backend("similarity", e);
        Ok(match kind {
            SimilarityKind::Lighterglue => self.lighterglue()?,
            // `Auto`'s two attempts are assembled by `Pipeline::new`; alone it scores as
            // `combined`.
            SimilarityKind::Auto | SimilarityKind::Combined => {
                let learned = self.factory(SimilarityKind::Learned)?;
                combined(Rc::new(learned), self.lighterglue()?)
            }
            SimilarityKind::Learned => {
                let backbone = load_backbone()?;
                let model = Arc::new(LearnedModel::load(self.model_dir, device).map_err(
                    |source| MesaError::Model {
                        path: self.model_dir.to_path_buf(),
                        user_supplied: self.user_supplied,
                        source: Box::new(source),
                    },
                )?);
                model.warm_up(16)?;
                // A head trained on LighterGlue evidence gets the pair's matches.
                let points = if model.card.head.point_evidence {
                    Some(self.lighterglue_evidence()?)
                } else {
                    None
                };
                let memo = Rc::clone(&self.memo);
                Box::new(move |i0: &RgbImage, i1: &RgbImage| {
                    let shared = memo.learned(|| {
                        let mut s = LearnedSimilarity::new(
                            Arc::clone(&backbone),
                            Arc::clone(&model),
                            i0,
                            i1,
                            mode,
                        )
                        .map_err(backend)?;
                        if let Some(points) = &points {
                            s = s.with_point_evidence(points(i0, i1)?);
                        }
                        s.gate_min_coverage = gate_coverage;
                        s.head_top_k = head_top_k;
                        Ok(Box::new(s) as Box<dyn AreaSimilarity>)
                    })?;
                    Ok(Box::new(SharedSimilarity(shared)) as Box<dyn AreaSimilarity>)
                })
            }
            SimilarityKind::Coverage => {
                let backbone = load_backbone()?;
                Box::new(move |i0: &RgbImage, i1: &RgbImage| {
                    let s = CoverageSimilarity::new(
                        Arc::clone(&backbone),
                        i0,
                        i1,
                        area,
                        mode,
                        coverage,
                    )
                    .map_err(backend)?;
                    Ok(Box::new(s) as Box<dyn AreaSimilarity>)
                })
            }
            SimilarityKind::Descriptor => {
                let backbone = load_backbone()?;
                Box::new(move |i0: &RgbImage, i1: &RgbImage| {
                    let s = DescriptorSimilarity::new(
                        Arc::clone(&backbone),
                        i0,
                        i1,
                        area,
                        mode,
                        descriptor_calibration,
                    )
                    .map_err(backend)?;
                    Ok(Box::new(s) as Box<dyn AreaSimilarity>)
                })
            }
        })
    }

    /// The `lighterglue` similarity: one XFeat + LighterGlue pass per pair on the graph-frame
    /// images (no dense backbone), scored by [`MatchShareSimilarity`].
    pub(crate) fn lighterglue(&self) -> Result<SimilarityFactory, MesaError> {
        let evidence = self.options.evidence;
        let config = MatchShareConfig {
            kappa: evidence.kappa,
            calibration: self.card.matcher_calibration_for("lighterglue"),
        };
        config.validate().map_err(|e| MesaError::InvalidOption {
            option: "evidence.kappa",
            message: format!("{}: {e}", evidence.kappa),
        })?;
        let points = self.lighterglue_evidence()?;
        Ok(Box::new(move |i0: &RgbImage, i1: &RgbImage| {
            let s = MatchShareSimilarity::new(points(i0, i1)?, config, "lighterglue")
                .map_err(|e| CoreError::backend("lighterglue", e))?;
            Ok(Box::new(s) as Box<dyn AreaSimilarity>)
        }))
    }

    /// The XFeat + LighterGlue pass of a pair on the graph-frame images, as point-match
    /// evidence (options `evidence.*`: matcher, top-k, weighting).
    fn lighterglue_evidence(&self) -> Result<EvidenceFn, MesaError> {
        let evidence = self.options.evidence;
        let kind = match evidence.matcher {
            EvidenceMatcher::XfeatLighterglue => SharedKind::XFeatLighterGlue,
            EvidenceMatcher::AlikedLightglue => SharedKind::AlikedLightGlue,
        };
        let matcher = self
            .matchers
            .evidence_matcher(kind, evidence.top_k as usize)?;
        let memo = Rc::clone(&self.memo);
        Ok(Box::new(move |i0: &RgbImage, i1: &RgbImage| {
            memo.evidence(|| {
                let _span = tracing::info_span!("lighterglue_evidence").entered();
                let m = matcher(i0, i1)?;
                PointMatchEvidence::from_correspondences(&m, evidence.weighted)
                    .map_err(|e| CoreError::backend("lighterglue", e))
            })
        }))
    }
}

/// One pair's point-match evidence from its two graph-frame images.
type EvidenceFn = Box<dyn Fn(&RgbImage, &RgbImage) -> Result<PointMatchEvidence, CoreError>>;

/// The `combined` similarity: the larger score of `learned` (shared, so that `auto` loads the
/// backbone and head once for both of its attempts) and `lighterglue`.
pub(crate) fn combined(
    learned: Rc<SimilarityFactory>,
    lighterglue: SimilarityFactory,
) -> SimilarityFactory {
    Box::new(move |i0: &RgbImage, i1: &RgbImage| {
        let parts = vec![(*learned)(i0, i1)?, lighterglue(i0, i1)?];
        Ok(Box::new(MaxSimilarity::new(parts, "combined")?) as Box<dyn AreaSimilarity>)
    })
}
