//! How many areas of a set's own masks could be matched at all ([`matchable_per_pair`]): the
//! ceiling the area table's match counts are read against.

use std::path::Path;

use mesa_core::{BoxF, Size};

use super::EvalItem;

/// Mean over the pairs with ground truth and given masks of [`mesa_eval::matchable_areas`] at
/// AOR ≥ 0.6 on the masks' boxes (image frame), and the number of pairs it is over (pairs
/// whose masks do not load are left out); `None` when no pair has both.
pub(super) fn matchable_per_pair(items: &[EvalItem]) -> Option<(f64, usize)> {
    // The masks resized to their image's frame (the ground truth's), boxes in image pixels.
    let boxes = |path: &Path, image_size: Size| -> Option<Vec<BoxF>> {
        let opts = mesa_masks::LoadOptions {
            graph_frame: Some(image_size),
            expected_image_size: Some(image_size),
            ..Default::default()
        };
        let loaded = mesa_masks::load(path, &opts).ok()?;
        Some(
            loaded
                .masks
                .entries
                .iter()
                .map(|e| e.mask.bbox().to_boxf())
                .collect(),
        )
    };
    let counts: Vec<f64> = items
        .iter()
        .filter_map(|it| {
            let gt = it.gt.as_deref()?;
            let (m0, m1) = it.masks.as_ref()?;
            let b0 = boxes(m0, gt.size0())?;
            let b1 = boxes(m1, gt.size1())?;
            Some(mesa_eval::matchable_areas(gt, &b0, &b1, 0.6) as f64)
        })
        .collect();
    (!counts.is_empty()).then(|| {
        (
            counts.iter().sum::<f64>() / counts.len() as f64,
            counts.len(),
        )
    })
}
