//! Exact instance masks (a SAM stand-in) from the renderer's id maps.

use mesa_core::{Mask, Masks, PixelBox};

use crate::render::IdMap;

/// One mask per id present in `ids` (ids ≥ 1, ascending), each covering exactly the pixels of
/// that id; `source_id` of each entry is `"<id>:<name>"`, score 1.
pub fn masks_from_ids(ids: &IdMap, name: impl Fn(u32) -> String) -> Masks {
    let _span = tracing::info_span!("masks_from_ids").entered();
    let size = ids.size();
    let max = ids.max_id() as usize;
    let mut boxes = vec![
        PixelBox {
            x0: u32::MAX,
            y0: u32::MAX,
            x1: 0,
            y1: 0
        };
        max + 1
    ];
    let w = size.width as usize;
    for (i, &id) in ids.as_slice().iter().enumerate() {
        if id == 0 {
            continue;
        }
        let (x, y) = ((i % w) as u32, (i / w) as u32);
        let b = &mut boxes[id as usize];
        b.x0 = b.x0.min(x);
        b.y0 = b.y0.min(y);
        b.x1 = b.x1.max(x + 1);
        b.y1 = b.y1.max(y + 1);
    }
    let mut masks = Masks::new(size);
    for (id, b) in boxes.iter().enumerate().skip(1) {
        if b.x1 == 0 {
            continue;
        }
        let id = id as u32;
        let mask = Mask::from_fn(size, *b, |x, y| ids.get(x, y) == id);
        masks.push(mask, Some(1.0), Some(format!("{id}:{}", name(id))));
    }
    masks
}

/// The id a mask made by [`masks_from_ids`] stands for (parsed from its `source_id`).
pub fn id_of_source(source_id: &str) -> Option<u32> {
    source_id.split(':').next()?.parse().ok()
}
