//! Areas from masks (8-connected components) and pre-processing (screening, fusion,
//! near-duplicate removal), steps 1–3 of the construction in docs/area-graph.md.

use std::cmp::Ordering;

use mesa_core::{BoxF, Mask, PixelBox, Size};
use petgraph::unionfind::UnionFind;

use crate::AreaGraphConfig;

/// One area before it becomes a node: an integer-valued box in the graph frame, its mask when
/// kept, the ids (indices in the input [`mesa_core::Masks`]) of the masks it came from.
#[derive(Debug, Clone)]
pub(crate) struct Area {
    pub box_in_graph: BoxF,
    pub mask: Option<Mask>,
    pub mask_ids: Vec<usize>,
    pub fused: bool,
}

impl Area {
    pub fn size(&self) -> f32 {
        self.box_in_graph.area()
    }
}

/// Total order on boxes by (x0, y0, x1, y1): the tie-breaker of every deterministic choice.
pub(crate) fn cmp_box(a: &BoxF, b: &BoxF) -> Ordering {
    a.x0.total_cmp(&b.x0)
        .then(a.y0.total_cmp(&b.y0))
        .then(a.x1.total_cmp(&b.x1))
        .then(a.y1.total_cmp(&b.y1))
}

/// Canonical order of areas: box, then mask ids.
pub(crate) fn cmp_area(a: &Area, b: &Area) -> Ordering {
    cmp_box(&a.box_in_graph, &b.box_in_graph).then_with(|| a.mask_ids.cmp(&b.mask_ids))
}

/// Euclidean distance between box centres.
pub(crate) fn centre_distance(a: &BoxF, b: &BoxF) -> f32 {
    let (ax, ay) = a.centre();
    let (bx, by) = b.centre();
    (ax - bx).hypot(ay - by)
}

/// Mean of the top-left and bottom-right corner distances.
pub(crate) fn mean_corner_distance(a: &BoxF, b: &BoxF) -> f32 {
    let tl = (a.x0 - b.x0).hypot(a.y0 - b.y0);
    let br = (a.x1 - b.x1).hypot(a.y1 - b.y1);
    (tl + br) / 2.0
}

/// A horizontal run of set pixels `[start, end)` on `row` (box-local coordinates).
#[derive(Debug, Clone, Copy)]
struct Run {
    row: u32,
    start: u32,
    end: u32,
}

const ONES: u64 = 0x0101_0101_0101_0101;

fn word(row: &[u8], x: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&row[x..x + 8]);
    u64::from_le_bytes(a)
}

/// First index ≥ `x` of a set byte (bool bytes are 0 or 1), or `row.len()`; 8 bytes a step.
fn next_set(row: &[u8], mut x: usize) -> usize {
    while x + 8 <= row.len() {
        let v = word(row, x);
        if v != 0 {
            return x + (v.trailing_zeros() / 8) as usize;
        }
        x += 8;
    }
    while x < row.len() && row[x] == 0 {
        x += 1;
    }
    x
}

/// First index ≥ `x` of a clear byte, or `row.len()`.
fn next_clear(row: &[u8], mut x: usize) -> usize {
    while x + 8 <= row.len() {
        let v = word(row, x) ^ ONES;
        if v != 0 {
            return x + (v.trailing_zeros() / 8) as usize;
        }
        x += 8;
    }
    while x < row.len() && row[x] != 0 {
        x += 1;
    }
    x
}

/// The 8-connected components of `mask` whose box area is at least `min_box_area`, in order of
/// their first pixel (row-major). Works on the mask's box bits only, run by run.
pub(crate) fn components(
    mask: &Mask,
    min_box_area: f32,
    keep_masks: bool,
) -> Vec<(PixelBox, Option<Mask>)> {
    if mask.is_empty() {
        return Vec::new();
    }
    let bbox = mask.bbox();
    let w = bbox.width() as usize;
    let bits = mask.box_bits();
    let mut runs: Vec<Run> = Vec::new();
    let mut components: UnionFind<u32> = UnionFind::with_capacity(0);
    let mut prev_row = 0..0usize;
    let bytes: &[u8] = bytemuck::cast_slice(bits);
    for (y, row) in bytes.chunks_exact(w).enumerate() {
        let first = runs.len();
        let mut p = prev_row.start;
        let mut x = next_set(row, 0);
        while x < w {
            let start = x;
            x = next_clear(row, x);
            let (start, end) = (start as u32, x as u32);
            runs.push(Run {
                row: y as u32,
                start,
                end,
            });
            let idx = components.new_set();
            // 8-connected to a previous-row run [ps, pe) iff pe ≥ start and ps ≤ end.
            while p < prev_row.end && runs[p].end < start {
                p += 1;
            }
            let mut q = p;
            while q < prev_row.end && runs[q].start <= end {
                components.union(idx, q as u32);
                q += 1;
            }
            x = next_set(row, x);
        }
        prev_row = first..runs.len();
    }
    // Label runs by component in the order of their first run (so labels follow first pixels,
    // whichever run the union-find keeps as a set's representative).
    let mut label_of_root = vec![u32::MAX; runs.len()];
    let mut boxes: Vec<PixelBox> = Vec::new();
    let mut run_label = Vec::with_capacity(runs.len());
    for (i, run) in runs.iter().enumerate() {
        let r = components.find_mut(i as u32) as usize;
        if label_of_root[r] == u32::MAX {
            label_of_root[r] = boxes.len() as u32;
            boxes.push(PixelBox {
                x0: u32::MAX,
                y0: u32::MAX,
                x1: 0,
                y1: 0,
            });
        }
        let l = label_of_root[r];
        run_label.push(l);
        let b = &mut boxes[l as usize];
        b.x0 = b.x0.min(run.start);
        b.x1 = b.x1.max(run.end);
        b.y0 = b.y0.min(run.row);
        b.y1 = b.y1.max(run.row + 1);
    }
    let to_frame = |b: &PixelBox| PixelBox {
        x0: bbox.x0 + b.x0,
        y0: bbox.y0 + b.y0,
        x1: bbox.x0 + b.x1,
        y1: bbox.y0 + b.y1,
    };
    let big_enough = |b: &PixelBox| (b.width() as f32) * (b.height() as f32) >= min_box_area;
    if boxes.len() == 1 {
        return if big_enough(&bbox) {
            vec![(bbox, keep_masks.then(|| mask.clone()))]
        } else {
            Vec::new()
        };
    }
    let frame = mask.frame();
    let mut out = Vec::new();
    for (l, local) in boxes.iter().enumerate() {
        let global = to_frame(local);
        if !big_enough(&global) {
            continue;
        }
        let comp_mask = keep_masks.then(|| {
            let cw = local.width() as usize;
            let mut cbits = vec![false; cw * local.height() as usize];
            for (run, &rl) in runs.iter().zip(&run_label) {
                if rl as usize == l {
                    let off = (run.row - local.y0) as usize * cw;
                    let s = (run.start - local.x0) as usize;
                    let e = (run.end - local.x0) as usize;
                    cbits[off + s..off + e].fill(true);
                }
            }
            // The box is inside the frame and the buffer has its size, so this cannot fail;
            // fall back to an empty mask rather than panicking.
            Mask::from_box_bits(frame, global, cbits).unwrap_or_else(|_| Mask::empty(frame))
        });
        out.push((global, comp_mask));
    }
    out
}

/// The union of two masks of one frame, row by row over the union box.
pub(crate) fn union_mask(a: &Mask, b: &Mask) -> Mask {
    let frame = a.frame();
    let u = a.bbox().union(&b.bbox());
    if u.is_empty() {
        return Mask::empty(frame);
    }
    let uw = u.width() as usize;
    let mut bits = vec![false; uw * u.height() as usize];
    for m in [a, b] {
        let mb = m.bbox();
        let mw = mb.width() as usize;
        if mw == 0 {
            continue;
        }
        for (dy, row) in m.box_bits().chunks_exact(mw).enumerate() {
            let off = (mb.y0 - u.y0) as usize + dy;
            let start = off * uw + (mb.x0 - u.x0) as usize;
            for (dst, &src) in bits[start..start + mw].iter_mut().zip(row) {
                *dst |= src;
            }
        }
    }
    Mask::from_box_bits(frame, u, bits).unwrap_or_else(|_| Mask::empty(frame))
}

fn screened(a: &Area, cfg: &AreaGraphConfig) -> bool {
    a.size() < cfg.min_area_size || a.box_in_graph.aspect() > cfg.max_aspect
}

/// Screening and fusion loop: while some area is screened out (size < T_s or
/// aspect > T_r), take the smallest such (ties: canonical order), remove it and fuse it into the
/// nearest remaining area (centre distance, ties: canonical order) when that is closer than the
/// fusion distance, else drop it. Each step removes one area, so the loop ends. The choice
/// depends only on the areas, never on their input order.
pub(crate) fn screen_and_fuse(mut areas: Vec<Area>, cfg: &AreaGraphConfig) -> Vec<Area> {
    loop {
        let pick = areas
            .iter()
            .enumerate()
            .filter(|(_, a)| screened(a, cfg))
            .min_by(|(_, a), (_, b)| a.size().total_cmp(&b.size()).then_with(|| cmp_area(a, b)))
            .map(|(i, _)| i);
        let Some(i) = pick else { break };
        let x = areas.swap_remove(i);
        let nearest = areas
            .iter()
            .enumerate()
            .map(|(j, a)| (j, centre_distance(&x.box_in_graph, &a.box_in_graph)))
            .min_by(|(ja, da), (jb, db)| {
                da.total_cmp(db)
                    .then_with(|| cmp_area(&areas[*ja], &areas[*jb]))
            });
        match nearest {
            Some((j, d)) if d < cfg.fusion_max_centre_distance => {
                let t = &mut areas[j];
                t.box_in_graph = t.box_in_graph.union_box(&x.box_in_graph);
                t.mask = match (t.mask.take(), &x.mask) {
                    (Some(a), Some(b)) => Some(union_mask(&a, b)),
                    _ => None,
                };
                t.mask_ids.extend_from_slice(&x.mask_ids);
                t.mask_ids.sort_unstable();
                t.mask_ids.dedup();
                t.fused = true;
            }
            _ => tracing::debug!(
                box_in_graph = ?x.box_in_graph,
                "screened-out area dropped: no area within the fusion distance"
            ),
        }
    }
    areas
}

/// Near-duplicate removal (after the screening loop) with the root taking part as the
/// largest area: area i goes when some other area j (or the whole-image root) has mean corner
/// distance < the duplicate distance and is larger (equal size: j first in canonical order;
/// the root wins every tie). Areas of size ≥ `root_limit` (TL_4 or the image area) always go to
/// the root. Decisions are made on the unchanged list; the mask ids of a removed area pass to
/// the area it is a duplicate of (following chains). Returns the kept areas (canonical order)
/// and the mask ids that went to the root.
pub(crate) fn remove_near_duplicates(
    mut areas: Vec<Area>,
    frame: Size,
    root_limit: f32,
    cfg: &AreaGraphConfig,
) -> (Vec<Area>, Vec<usize>) {
    areas.sort_by(cmp_area);
    let root_box = frame.full_box();
    let n = areas.len();
    // keeper[i]: None = kept, Some(n) = root, Some(j) = area j.
    let mut keeper: Vec<Option<usize>> = vec![None; n];
    for i in 0..n {
        let bi = &areas[i].box_in_graph;
        let si = areas[i].size();
        if si >= root_limit || mean_corner_distance(bi, &root_box) < cfg.duplicate_corner_distance {
            keeper[i] = Some(n);
            continue;
        }
        // Best keeper: the largest duplicate, ties to the canonical first.
        let mut best: Option<usize> = None;
        for j in 0..n {
            if j == i {
                continue;
            }
            let sj = areas[j].size();
            let beats = sj > si || (sj == si && j < i);
            if beats
                && mean_corner_distance(bi, &areas[j].box_in_graph) < cfg.duplicate_corner_distance
            {
                best = match best {
                    Some(b) if areas[b].size() >= sj => Some(b),
                    _ => Some(j),
                };
            }
        }
        keeper[i] = best;
    }
    // Resolve chains: keepers are strictly greater in (size desc, canonical) order, so this ends.
    let mut final_keeper = vec![None; n];
    for i in 0..n {
        let mut k = keeper[i];
        while let Some(j) = k {
            if j == n || keeper[j].is_none() {
                break;
            }
            k = keeper[j];
        }
        final_keeper[i] = k;
    }
    let mut root_ids = Vec::new();
    let mut moved: Vec<Vec<usize>> = vec![Vec::new(); n];
    for i in 0..n {
        match final_keeper[i] {
            Some(j) if j == n => root_ids.extend_from_slice(&areas[i].mask_ids),
            Some(j) => {
                let ids = areas[i].mask_ids.clone();
                moved[j].extend(ids);
            }
            None => {}
        }
    }
    let mut kept = Vec::new();
    for (i, mut a) in areas.into_iter().enumerate() {
        if final_keeper[i].is_none() {
            a.mask_ids.append(&mut moved[i]);
            a.mask_ids.sort_unstable();
            a.mask_ids.dedup();
            kept.push(a);
        }
    }
    root_ids.sort_unstable();
    root_ids.dedup();
    (kept, root_ids)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Brute-force 8-connected labelling by flood fill over the full frame.
    fn brute_components(mask: &Mask) -> Vec<PixelBox> {
        let f = mask.frame();
        let (w, h) = (f.width as i64, f.height as i64);
        let mut seen = vec![false; f.area()];
        let mut out = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) as usize;
                if seen[i] || !mask.get(x as u32, y as u32) {
                    continue;
                }
                let mut b = PixelBox {
                    x0: x as u32,
                    y0: y as u32,
                    x1: x as u32 + 1,
                    y1: y as u32 + 1,
                };
                let mut stack = vec![(x, y)];
                seen[i] = true;
                while let Some((cx, cy)) = stack.pop() {
                    b = b.union(&PixelBox {
                        x0: cx as u32,
                        y0: cy as u32,
                        x1: cx as u32 + 1,
                        y1: cy as u32 + 1,
                    });
                    for dy in -1..=1 {
                        for dx in -1..=1 {
                            let (nx, ny) = (cx + dx, cy + dy);
                            if nx < 0 || ny < 0 || nx >= w || ny >= h {
                                continue;
                            }
                            let j = (ny * w + nx) as usize;
                            if !seen[j] && mask.get(nx as u32, ny as u32) {
                                seen[j] = true;
                                stack.push((nx, ny));
                            }
                        }
                    }
                }
                out.push(b);
            }
        }
        out
    }

    fn key(b: &PixelBox) -> (u32, u32, u32, u32) {
        (b.x0, b.y0, b.x1, b.y1)
    }

    /// The mask of the pixels of frame `f` where `keep` holds.
    fn mask_where(f: Size, keep: impl FnMut(u32, u32) -> bool) -> Mask {
        let whole = PixelBox {
            x0: 0,
            y0: 0,
            x1: f.width,
            y1: f.height,
        };
        Mask::from_fn(f, whole, keep)
    }

    #[test]
    fn diagonal_pixels_are_one_component() {
        let m = mask_where(Size::new(6, 6), |x, y| x == y);
        let c = components(&m, 0.0, true);
        assert_eq!(c.len(), 1);
        assert_eq!(key(&c[0].0), (0, 0, 6, 6));
    }

    #[test]
    fn u_shape_merges_late() {
        // Two arms joined only at the bottom row: the run union-find must merge them.
        let m = mask_where(Size::new(7, 5), |x, y| {
            x == 1 || x == 5 || (y == 4 && (1..=5).contains(&x))
        });
        let c = components(&m, 0.0, true);
        assert_eq!(c.len(), 1);
        assert_eq!(c[0].1.as_ref().unwrap().pixel_count(), m.pixel_count());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn components_match_flood_fill(bits in proptest::collection::vec(proptest::bool::weighted(0.35), 12 * 9)) {
            let f = Size::new(12, 9);
            let m = Mask::from_full(f, &bits).unwrap();
            let mut got: Vec<_> = components(&m, 0.0, true);
            let mut want = brute_components(&m);
            got.sort_by_key(|c| key(&c.0));
            want.sort_by_key(key);
            prop_assert_eq!(got.iter().map(|c| key(&c.0)).collect::<Vec<_>>(), want.iter().map(key).collect::<Vec<_>>());
            // Component masks partition the mask's pixels.
            let total: u64 = got.iter().map(|c| c.1.as_ref().unwrap().pixel_count()).sum();
            prop_assert_eq!(total, m.pixel_count());
            let mut union = Mask::empty(f);
            for c in &got {
                let cm = c.1.as_ref().unwrap();
                prop_assert_eq!(key(&cm.bbox()), key(&c.0));
                union = union_mask(&union, cm);
            }
            prop_assert_eq!(union.to_full(), m.to_full());
        }
    }

    fn area(x0: f32, y0: f32, x1: f32, y1: f32, id: usize) -> Area {
        Area {
            box_in_graph: BoxF::new(x0, y0, x1, y1),
            mask: None,
            mask_ids: vec![id],
            fused: false,
        }
    }

    #[test]
    fn small_area_fuses_into_nearest_or_drops() {
        let cfg = AreaGraphConfig::default();
        let areas = vec![
            area(100.0, 100.0, 200.0, 200.0, 0),
            area(210.0, 100.0, 250.0, 140.0, 1), // small, centre 80 px away: fused
            area(500.0, 400.0, 540.0, 440.0, 2), // small, far from all: dropped
        ];
        let out = screen_and_fuse(areas, &cfg);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].box_in_graph, BoxF::new(100.0, 100.0, 250.0, 200.0));
        assert_eq!(out[0].mask_ids, vec![0, 1]);
        assert!(out[0].fused);
    }

    #[test]
    fn near_duplicates_keep_the_larger_and_root_absorbs_full_image() {
        let cfg = AreaGraphConfig::default();
        let frame = Size::new(640, 480);
        let areas = vec![
            area(100.0, 100.0, 200.0, 200.0, 0),
            area(110.0, 105.0, 215.0, 210.0, 1), // larger near-duplicate of 0
            area(0.0, 0.0, 630.0, 470.0, 2),     // near the whole image
            area(300.0, 100.0, 400.0, 200.0, 3),
        ];
        let (kept, root_ids) = remove_near_duplicates(areas, frame, 313_600.0, &cfg);
        let boxes: Vec<_> = kept.iter().map(|a| a.box_in_graph).collect();
        assert_eq!(
            boxes,
            vec![
                BoxF::new(110.0, 105.0, 215.0, 210.0),
                BoxF::new(300.0, 100.0, 400.0, 200.0)
            ]
        );
        assert_eq!(kept[0].mask_ids, vec![0, 1]);
        assert_eq!(root_ids, vec![2]);
    }
}
