//! The matcher on real `mesa_area_graph::AreaGraph`s built from rectangle masks.

use mesa_area_graph::{AreaGraph, AreaGraphConfig};
use mesa_core::{Affine2, BoxF, Mask, Masks, PixelBox, Size};
use mesa_energy::{
    AreaGraphView, BoxOverlapSimilarity, Directions, GraphMatcher, MatcherConfig, NodeLevel,
};

const FRAME: Size = Size::new(640, 480);

fn masks(rects: &[(u32, u32, u32, u32)], dx: u32, dy: u32) -> Masks {
    let mut set = Masks::new(FRAME);
    for (i, &(x0, y0, x1, y1)) in rects.iter().enumerate() {
        let b = PixelBox {
            x0: x0 + dx,
            y0: y0 + dy,
            x1: x1 + dx,
            y1: y1 + dy,
        };
        set.push(
            Mask::from_fn(FRAME, b, |_, _| true),
            None,
            Some(format!("m{i}")),
        );
    }
    set
}

/// A nested scene of rectangles (x0, y0, x1, y1) that stays inside the frame when shifted.
const RECTS: [(u32, u32, u32, u32); 12] = [
    (10, 10, 460, 420),   // level 3
    (30, 30, 300, 290),   // level 2
    (320, 150, 600, 440), // level 2
    (40, 40, 200, 190),   // level 1
    (160, 140, 290, 280), // level 1
    (340, 170, 500, 320), // level 1
    (450, 20, 600, 140),  // level 1
    (50, 50, 140, 140),   // level 0
    (200, 150, 285, 240), // level 0
    (360, 200, 450, 290), // level 0
    (480, 330, 580, 425), // level 0
    (100, 320, 200, 410), // level 0
];

#[test]
fn matches_translated_area_graphs() {
    let cfg = AreaGraphConfig::default();
    let (dx, dy) = (20u32, 12u32);
    let g0 = AreaGraph::build(&masks(&RECTS, 0, 0), &cfg).unwrap();
    let g1 = AreaGraph::build(&masks(&RECTS, dx, dy), &cfg).unwrap();
    let warp = Affine2::new(1.0, 1.0, dx as f64, dy as f64);
    let out = GraphMatcher::new(MatcherConfig::indoor())
        .unwrap()
        .match_graphs(&g0, &g1, &mut BoxOverlapSimilarity::from_affine(warp))
        .unwrap();
    assert_eq!(out.stats.nodes0, g0.node_count());
    assert_eq!(
        out.stats.sources0,
        g0.nodes_at_level(MatcherConfig::default().source_level)
            .len()
    );
    assert!(out.stats.sources0 >= 4, "{:?}", out.stats);
    // Every source whose shifted box exists in G¹ finds it.
    let boxes1: Vec<BoxF> = g1
        .node_ids()
        .iter()
        .map(|&id| AreaGraphView::box_in_graph(&g1, id))
        .collect();
    let mut expected = 0;
    for src in g0.nodes_at_level(MatcherConfig::default().source_level) {
        let truth = warp.apply_box(&g0.node(src).box_in_graph);
        if !boxes1.iter().any(|b| b.iou(&truth) > 0.99) {
            continue;
        }
        expected += 1;
        let m = out
            .forward
            .iter()
            .find(|m| m.source == src.index())
            .unwrap_or_else(|| panic!("source {src:?} unmatched: {:?}", out.forward));
        assert!(m.box_target.iou(&truth) > 0.9, "{m:?} vs {truth:?}");
    }
    assert!(expected >= 4);
    assert!(out.matches.len() >= expected.min(out.stats.sources1));
    for m in &out.matches {
        assert_eq!(m.directions, Directions::Both);
        assert!(warp.apply_box(&m.box0).iou(&m.box1) > 0.9, "{m:?}");
    }
    // The view reports the builder's levels, the root on top.
    assert_eq!(
        AreaGraphView::level(&g0, g0.root().index()),
        NodeLevel::Root
    );
}
