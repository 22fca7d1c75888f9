//! Property tests: the invariants of design §4 over random mask sets, and order independence.

mod common;

use common::*;
use mesa_area_graph::{AreaGraph, AreaGraphConfig, NodeLevel};
use mesa_core::{Mask, Masks};
use proptest::prelude::*;

/// A random mask: a rectangle, an ellipse, or two disjoint rectangles (two components).
fn mask_strategy() -> impl Strategy<Value = Mask> {
    (
        0u32..600,
        0u32..440,
        5u32..400,
        5u32..360,
        0u8..3,
        0u32..200,
        0u32..200,
    )
        .prop_map(|(x, y, w, h, kind, ox, oy)| {
            let (x1, y1) = ((x + w).min(640), (y + h).min(480));
            match kind {
                0 => rect(FRAME, x, y, x1, y1),
                1 => ellipse(FRAME, x, y, x1, y1),
                _ => {
                    let a = rect(FRAME, x, y, x1, y1);
                    let (bx, by) = ((x1 + 5 + ox).min(639), (y + oy).min(479));
                    let b = rect(
                        FRAME,
                        bx,
                        by,
                        (bx + w / 2 + 1).min(640),
                        (by + h / 2 + 1).min(480),
                    );
                    a.union(&b)
                }
            }
        })
}

fn masks_strategy() -> impl Strategy<Value = Vec<Mask>> {
    proptest::collection::vec(mask_strategy(), 0..30)
}

fn check(g: &AreaGraph) -> Result<(), TestCaseError> {
    let v = g.violations();
    prop_assert!(v.is_empty(), "violations: {v:#?}");
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn invariants_hold(ms in masks_strategy()) {
        let cfg = AreaGraphConfig::default();
        let g = AreaGraph::build(&masks_of(FRAME, ms), &cfg).unwrap();
        check(&g)?;
        // Spelled out once more, independently of `violations`.
        let root = g.root();
        for n in g.node_indices() {
            let a = g.node(n);
            prop_assert!(a.box_in_graph.is_inside(FRAME));
            if n == root {
                continue;
            }
            prop_assert!(a.size >= cfg.min_area_size && a.box_in_graph.aspect() <= cfg.max_aspect);
            let NodeLevel::Area(l) = a.level else { panic!("second root") };
            let tl = cfg.level_thresholds;
            prop_assert!(tl[l as usize] <= a.size && a.size < tl[l as usize + 1]);
            let parents = g.parents(n);
            prop_assert!(parents.iter().any(|&p| g.node(p).size > a.size && g.delta(n, p) >= cfg.delta_high));
            for m in g.neighbours(n) {
                let d = g.delta(n, m);
                prop_assert!(cfg.delta_low < d && d < cfg.delta_high);
            }
        }
    }

    #[test]
    fn order_does_not_matter(ms in proptest::collection::vec(mask_strategy(), 1..20), seed in any::<u64>()) {
        let cfg = AreaGraphConfig::default();
        let g1 = AreaGraph::build(&masks_of(FRAME, ms.clone()), &cfg).unwrap();
        // A seeded shuffle (Fisher–Yates with a xorshift).
        let mut shuffled = ms;
        let mut s = seed | 1;
        for i in (1..shuffled.len()).rev() {
            s ^= s << 13; s ^= s >> 7; s ^= s << 17;
            shuffled.swap(i, (s % (i as u64 + 1)) as usize);
        }
        let g2 = AreaGraph::build(&masks_of(FRAME, shuffled.clone()), &cfg).unwrap();
        prop_assert_eq!(canonical(&g1), canonical(&g2));
        shuffled.reverse();
        let g3 = AreaGraph::build(&masks_of(FRAME, shuffled), &cfg).unwrap();
        prop_assert_eq!(canonical(&g1), canonical(&g3));
    }
}

#[test]
fn reference_order_test_pair_is_inclusion_both_ways() {
    // reference-behaviour §18 "order test": the reference loses the inclusion in one order.
    let big = rect(FRAME, 100, 100, 400, 400);
    let small = rect(FRAME, 150, 150, 250, 250);
    let cfg = AreaGraphConfig::default();
    for ms in [vec![big.clone(), small.clone()], vec![small, big]] {
        let g = AreaGraph::build(&masks_of(FRAME, ms), &cfg).unwrap();
        let s = find_box(&g, mesa_core::BoxF::new(150.0, 150.0, 250.0, 250.0)).unwrap();
        let b = find_box(&g, mesa_core::BoxF::new(100.0, 100.0, 400.0, 400.0)).unwrap();
        assert!(g.parents(s).contains(&b));
        assert!(g.neighbours(s).is_empty());
        assert!(g.violations().is_empty());
    }
}

#[test]
fn all_screened_out_gives_just_the_root() {
    let ms = vec![
        rect(FRAME, 0, 0, 20, 20),
        rect(FRAME, 300, 300, 340, 330),
        rect(FRAME, 0, 470, 640, 478),
    ];
    let g = AreaGraph::build(&masks_of(FRAME, ms), &AreaGraphConfig::default()).unwrap();
    assert_eq!(g.node_count(), 1);
    assert_eq!(g.level(g.root()), NodeLevel::Root);
    assert!(g.violations().is_empty());
    let empty = AreaGraph::build(&Masks::new(FRAME), &AreaGraphConfig::default()).unwrap();
    assert_eq!(empty.node_count(), 1);
}
