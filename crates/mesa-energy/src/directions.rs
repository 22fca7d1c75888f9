//! Combining the two matching directions (design §7.4).

use crate::energy::fuse_boxes;
use crate::output::{AreaMatch, DirectionalMatch, Directions};

/// Combines G⁰→G¹ matches (`forward`: source in G⁰) and G¹→G⁰ matches (`backward`: source in
/// G¹).
///
/// A forward and a backward match are the same match when their boxes have IoU ≥ `mutual_iou`
/// on **both** sides. Pairs are formed greedily, one-to-one, best first (score = the smaller of
/// the two IoUs; ties by forward then backward order); each pair is fused (weighted mean of
/// centres and half-extents with weights `1 − E` on each side; energy and similarity the plain
/// means) and reported as `both`. With `union`, the unpaired matches of either direction follow
/// (`forward`, then `backward`), unchanged; without it (the paper's rule) they are dropped.
/// Output order: paired matches in forward order, then unpaired forward, then unpaired backward.
pub fn combine_directions(
    forward: &[DirectionalMatch],
    backward: &[DirectionalMatch],
    mutual_iou: f32,
    union: bool,
) -> Vec<AreaMatch> {
    let mut pairs = Vec::new();
    for (fi, f) in forward.iter().enumerate() {
        for (bi, b) in backward.iter().enumerate() {
            let iou0 = f.box_source.iou(&b.box_target);
            let iou1 = f.box_target.iou(&b.box_source);
            if iou0 >= mutual_iou && iou1 >= mutual_iou {
                pairs.push((iou0.min(iou1), fi, bi));
            }
        }
    }
    pairs.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut partner_of_forward = vec![None; forward.len()];
    let mut backward_used = vec![false; backward.len()];
    for (_, fi, bi) in pairs {
        if partner_of_forward[fi].is_none() && !backward_used[bi] {
            partner_of_forward[fi] = Some(bi);
            backward_used[bi] = true;
        }
    }
    let mut out = Vec::new();
    for (f, partner) in forward.iter().zip(&partner_of_forward) {
        if let Some(bi) = *partner {
            let b = &backward[bi];
            let (wf, wb) = (1.0 - f.energy, 1.0 - b.energy);
            out.push(AreaMatch {
                box0: fuse_boxes(&[(f.box_source, wf), (b.box_target, wb)]),
                box1: fuse_boxes(&[(f.box_target, wf), (b.box_source, wb)]),
                energy: (f.energy + b.energy) / 2.0,
                similarity: (f.similarity + b.similarity) / 2.0,
                directions: Directions::Both,
                source0: Some(f.source),
                source1: Some(b.source),
            });
        }
    }
    if union {
        for (f, partner) in forward.iter().zip(&partner_of_forward) {
            if partner.is_none() {
                out.push(AreaMatch {
                    box0: f.box_source,
                    box1: f.box_target,
                    energy: f.energy,
                    similarity: f.similarity,
                    directions: Directions::Forward,
                    source0: Some(f.source),
                    source1: None,
                });
            }
        }
        for (b, used) in backward.iter().zip(&backward_used) {
            if !used {
                out.push(AreaMatch {
                    box0: b.box_target,
                    box1: b.box_source,
                    energy: b.energy,
                    similarity: b.similarity,
                    directions: Directions::Backward,
                    source0: None,
                    source1: Some(b.source),
                });
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use mesa_core::BoxF;

    fn dm(source: usize, src: BoxF, dst: BoxF, energy: f32) -> DirectionalMatch {
        DirectionalMatch {
            source,
            target: 0,
            box_source: src,
            box_target: dst,
            energy,
            similarity: 1.0 - energy,
            fused: vec![0],
        }
    }

    fn sq(x: f32, y: f32, s: f32) -> BoxF {
        BoxF::new(x, y, x + s, y + s)
    }

    #[test]
    fn intersection_keeps_mutual_matches_only() {
        // f0: A0 ↔ A1, mirrored by b0. f1: B0 ↔ C1, backward b1 says C1 ↔ D0 (elsewhere).
        let forward = [
            dm(0, sq(0., 0., 100.), sq(10., 0., 100.), 0.1),
            dm(1, sq(300., 0., 100.), sq(300., 300., 100.), 0.2),
        ];
        let backward = [
            dm(5, sq(12., 0., 100.), sq(4., 0., 100.), 0.3),
            dm(6, sq(300., 300., 100.), sq(0., 300., 100.), 0.2),
        ];
        let both = combine_directions(&forward, &backward, 0.5, false);
        assert_eq!(both.len(), 1);
        let m = &both[0];
        assert_eq!(m.directions, Directions::Both);
        assert_eq!((m.source0, m.source1), (Some(0), Some(5)));
        // box0: x0 = (0.9·0 + 0.7·4) / 1.6 = 1.75; box1: x0 = (0.9·10 + 0.7·12)/1.6 = 10.875.
        assert!((m.box0.x0 - 1.75).abs() < 1e-4, "{:?}", m.box0);
        assert!((m.box1.x0 - 10.875).abs() < 1e-4, "{:?}", m.box1);
        assert!((m.energy - 0.2).abs() < 1e-6);

        let all = combine_directions(&forward, &backward, 0.5, true);
        let dirs: Vec<_> = all.iter().map(|m| m.directions).collect();
        assert_eq!(
            dirs,
            vec![Directions::Both, Directions::Forward, Directions::Backward]
        );
        assert_eq!(all[1].box0, forward[1].box_source);
        assert_eq!(all[2].box1, backward[1].box_source);
        assert_eq!(all[2].box0, backward[1].box_target);
    }

    #[test]
    fn one_side_overlap_is_not_enough_and_pairing_is_one_to_one() {
        let forward = [dm(0, sq(0., 0., 100.), sq(0., 0., 100.), 0.1)];
        // Same image-0 box, image-1 box far away.
        let backward = [dm(1, sq(400., 0., 100.), sq(0., 0., 100.), 0.1)];
        assert!(combine_directions(&forward, &backward, 0.5, false).is_empty());
        // Two forward matches compete for one backward match: the better overlap wins.
        let forward = [
            dm(0, sq(20., 0., 100.), sq(20., 0., 100.), 0.1),
            dm(1, sq(0., 0., 100.), sq(0., 0., 100.), 0.1),
        ];
        let backward = [dm(2, sq(0., 0., 100.), sq(0., 0., 100.), 0.1)];
        let out = combine_directions(&forward, &backward, 0.5, false);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].source0, Some(1));
    }
}
