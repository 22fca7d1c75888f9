//! Exact instance masks (a SAM stand-in) from the renderer's id maps.

use mesa_core::{Mask, Masks};

use crate::render::IdMap;

/// One mask per id present in `ids` (ids ≥ 1, ascending), each covering exactly the pixels of
/// that id; `source_id` of each entry is `"<id>:<name>"`, score 1.
pub fn masks_from_ids(ids: &IdMap, name: impl Fn(u32) -> String) -> Masks {
    let _span = tracing::info_span!("masks_from_ids").entered();
    let size = ids.size();
    let extents = mesa_segment::label_extents(ids.as_slice(), size.width as usize);
    let mut masks = Masks::new(size);
    for (id, extent) in extents.iter().enumerate().skip(1) {
        if extent.pixels == 0 {
            continue;
        }
        let id = id as u32;
        let mask = Mask::from_fn(size, extent.bbox, |x, y| ids.get(x, y) == id);
        masks.push(mask, Some(1.0), Some(format!("{id}:{}", name(id))));
    }
    masks
}

/// The id a mask made by [`masks_from_ids`] stands for (parsed from its `source_id`).
pub fn id_of_source(source_id: &str) -> Option<u32> {
    source_id.split(':').next()?.parse().ok()
}
