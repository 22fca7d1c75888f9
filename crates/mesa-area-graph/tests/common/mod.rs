//! Mask builders shared by the integration tests.
#![allow(dead_code)]

use mesa_area_graph::{AreaGraph, NodeLevel, Origin, Relation};
use mesa_core::{BoxF, Mask, Masks, PixelBox, Size};
use petgraph::visit::{EdgeRef, IntoEdgeReferences};

pub const FRAME: Size = Size::new(640, 480);

/// A filled rectangle mask `[x0, x1) × [y0, y1)`.
pub fn rect(frame: Size, x0: u32, y0: u32, x1: u32, y1: u32) -> Mask {
    let b = PixelBox { x0, y0, x1, y1 };
    Mask::from_fn(frame, b, |_, _| true)
}

/// A filled ellipse inscribed in the box.
pub fn ellipse(frame: Size, x0: u32, y0: u32, x1: u32, y1: u32) -> Mask {
    let (cx, cy) = ((x0 + x1) as f32 / 2.0, (y0 + y1) as f32 / 2.0);
    let (rx, ry) = (
        ((x1 - x0) as f32 / 2.0).max(0.5),
        ((y1 - y0) as f32 / 2.0).max(0.5),
    );
    Mask::from_fn(frame, PixelBox { x0, y0, x1, y1 }, |x, y| {
        let dx = (x as f32 + 0.5 - cx) / rx;
        let dy = (y as f32 + 0.5 - cy) / ry;
        dx * dx + dy * dy <= 1.0
    })
}

pub fn masks_of(frame: Size, ms: Vec<Mask>) -> Masks {
    let mut set = Masks::new(frame);
    for (i, m) in ms.into_iter().enumerate() {
        set.push(m, None, Some(format!("m{i}")));
    }
    set
}

type BoxKey = [u32; 4];

fn key(b: &BoxF) -> BoxKey {
    [b.x0, b.y0, b.x1, b.y1].map(|v| v.to_bits())
}

/// A node-id-free form of a graph: sorted (box, level, origin) and edges between boxes
/// (adjacency with the two boxes sorted).
pub type Canonical = (Vec<(BoxKey, String, String)>, Vec<(BoxKey, BoxKey, String)>);

pub fn canonical(g: &AreaGraph) -> Canonical {
    let mut nodes: Vec<_> = g
        .node_indices()
        .into_iter()
        .map(|n| {
            let a = g.node(n);
            (
                key(&a.box_in_graph),
                format!("{:?}", a.level),
                format!("{:?}", a.origin),
            )
        })
        .collect();
    nodes.sort();
    let mut edges: Vec<_> = g
        .graph()
        .edge_references()
        .map(|e| {
            let (a, b) = (
                key(&g.node(e.source()).box_in_graph),
                key(&g.node(e.target()).box_in_graph),
            );
            match e.weight() {
                Relation::Inclusion => (a, b, "inclusion".to_string()),
                Relation::Adjacency => (a.min(b), a.max(b), "adjacency".to_string()),
            }
        })
        .collect();
    edges.sort();
    (nodes, edges)
}

pub fn count_origin(g: &AreaGraph, o: Origin) -> usize {
    g.node_indices()
        .into_iter()
        .filter(|&n| g.node(n).origin == o)
        .count()
}

pub fn find_box(g: &AreaGraph, b: BoxF) -> Option<petgraph::stable_graph::NodeIndex> {
    g.node_indices()
        .into_iter()
        .find(|&n| g.node(n).box_in_graph == b)
}

pub fn level_of(g: &AreaGraph, b: BoxF) -> Option<NodeLevel> {
    find_box(g, b).map(|n| g.level(n))
}
