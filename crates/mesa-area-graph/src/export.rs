//! Exports: the stable JSON form, Graphviz DOT, and a drawing of the boxes.

use std::collections::HashMap;
use std::fmt::Write as _;

use mesa_core::{BoxF, RgbImage, Size};
use petgraph::stable_graph::NodeIndex;
use petgraph::visit::{EdgeRef, IntoEdgeReferences};
use serde::{Deserialize, Serialize};

use crate::{AreaGraph, AreaGraphError, NodeLevel, Origin, Relation};

/// The stable JSON form of an Area Graph. Field names are part of the format.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AreaGraphJson {
    /// Size of the image (image frame).
    pub image: Size,
    /// Size of the graph frame all boxes live in.
    pub graph_frame: Size,
    /// The nodes, ids 0..n.
    pub nodes: Vec<NodeJson>,
    /// The edges (inclusion: child → parent).
    pub edges: Vec<EdgeJson>,
}

/// One node of [`AreaGraphJson`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NodeJson {
    /// Node id (position in `nodes`).
    pub id: usize,
    /// `[x0, y0, x1, y1]`, graph frame.
    #[serde(rename = "box")]
    pub box_in_graph: BoxF,
    /// Box area, graph-frame px².
    pub size: f32,
    /// 0..=3 or `"root"`.
    pub level: NodeLevel,
    /// `"mask"`, `"fused"`, `"expanded"` or `"root"`.
    pub origin: Origin,
}

/// One edge of [`AreaGraphJson`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EdgeJson {
    /// Source node id (the child for inclusion edges).
    pub from: usize,
    /// Target node id (the parent for inclusion edges).
    pub to: usize,
    /// `"inclusion"` or `"adjacency"`.
    pub kind: Relation,
}

/// Colour of a level in drawings: level 0..=3, then the root.
pub fn level_colour(level: NodeLevel) -> [u8; 3] {
    match level {
        NodeLevel::Area(0) => [0x2e, 0xcc, 0x40],
        NodeLevel::Area(1) => [0xff, 0xdc, 0x00],
        NodeLevel::Area(2) => [0xff, 0x85, 0x1b],
        NodeLevel::Area(_) => [0xf0, 0x12, 0xbe],
        NodeLevel::Root => [0xff, 0xff, 0xff],
    }
}

impl AreaGraph {
    /// Node index → compact export id (ascending node index order).
    fn export_ids(&self) -> (Vec<NodeIndex>, HashMap<NodeIndex, usize>) {
        let order = self.node_indices();
        let ids = order.iter().enumerate().map(|(i, &n)| (n, i)).collect();
        (order, ids)
    }

    /// The stable JSON form ([`AreaGraphJson`]).
    pub fn to_json(&self) -> AreaGraphJson {
        let (order, ids) = self.export_ids();
        let nodes = order
            .iter()
            .enumerate()
            .map(|(id, &n)| {
                let a = self.node(n);
                NodeJson {
                    id,
                    box_in_graph: a.box_in_graph,
                    size: a.size,
                    level: a.level,
                    origin: a.origin,
                }
            })
            .collect();
        let mut edges: Vec<EdgeJson> = self
            .graph()
            .edge_references()
            .map(|e| EdgeJson {
                from: ids[&e.source()],
                to: ids[&e.target()],
                kind: *e.weight(),
            })
            .collect();
        edges.sort_by_key(|e| (e.from, e.to, e.kind == Relation::Adjacency));
        AreaGraphJson {
            image: self.image_size(),
            graph_frame: self.graph_frame(),
            nodes,
            edges,
        }
    }

    /// The stable JSON form as text (pretty-printed).
    pub fn to_json_string(&self) -> Result<String, AreaGraphError> {
        serde_json::to_string_pretty(&self.to_json())
            .map_err(|e| AreaGraphError::Serialise(e.to_string()))
    }

    /// Graphviz DOT: one node per area (label: id, level, box), inclusion edges solid
    /// (child → parent), adjacency edges dashed without arrow heads.
    pub fn to_dot(&self) -> String {
        let (order, ids) = self.export_ids();
        let mut s = String::from("digraph area_graph {\n  rankdir=BT;\n  node [shape=box, style=filled, fontname=\"monospace\"];\n");
        for &n in &order {
            let a = self.node(n);
            let [r, g, b] = level_colour(a.level);
            let level = match a.level {
                NodeLevel::Area(l) => format!("L{l}"),
                NodeLevel::Root => "root".into(),
            };
            let bx = a.box_in_graph;
            let _ = writeln!(
                s,
                "  n{} [label=\"{} {} {:?}\\n[{}, {}, {}, {}]\", fillcolor=\"#{r:02x}{g:02x}{b:02x}\"];",
                ids[&n], ids[&n], level, a.origin, bx.x0, bx.y0, bx.x1, bx.y1
            );
        }
        let json = self.to_json();
        for e in &json.edges {
            let style = match e.kind {
                Relation::Inclusion => "",
                Relation::Adjacency => " [style=dashed, dir=none, constraint=false]",
            };
            let _ = writeln!(s, "  n{} -> n{}{};", e.from, e.to, style);
        }
        s.push_str("}\n");
        s
    }

    /// A drawing of the graph in the graph frame: boxes coloured by level (the root as a white
    /// frame) and inclusion arrows from child centre to parent centre (edges into the root are
    /// left out). Drawn over `background` when given (resized to the graph frame, dimmed).
    pub fn render(&self, background: Option<&RgbImage>) -> RgbImage {
        let f = self.graph_frame();
        let mut img = match background {
            Some(bg) => dimmed_resized(bg, f),
            None => RgbImage::black(f.width, f.height),
        };
        // Large boxes first so small ones stay visible on top.
        let mut order = self.node_indices();
        order.sort_by(|&a, &b| self.node(b).size.total_cmp(&self.node(a).size));
        for &n in &order {
            let a = self.node(n);
            let thick = if a.level == NodeLevel::Root { 1 } else { 2 };
            draw_box(&mut img, &a.box_in_graph, level_colour(a.level), thick);
        }
        for e in self.graph().edge_references() {
            if *e.weight() != Relation::Inclusion || e.target() == self.root() {
                continue;
            }
            let (cx, cy) = self.node(e.source()).box_in_graph.centre();
            let (px, py) = self.node(e.target()).box_in_graph.centre();
            draw_arrow(&mut img, (cx, cy), (px, py), [0x7f, 0xdb, 0xff]);
        }
        img
    }
}

fn dimmed_resized(bg: &RgbImage, f: Size) -> RgbImage {
    let mut img = RgbImage::black(f.width, f.height);
    let (bw, bh) = (bg.width().max(1), bg.height().max(1));
    for y in 0..f.height {
        let sy = ((y as u64 * bh as u64) / f.height as u64) as u32;
        for x in 0..f.width {
            let sx = ((x as u64 * bw as u64) / f.width as u64) as u32;
            if let Some(p) = bg.get(sx, sy) {
                img.put(x, y, [p[0] / 2, p[1] / 2, p[2] / 2]);
            }
        }
    }
    img
}

fn draw_box(img: &mut RgbImage, b: &BoxF, c: [u8; 3], thick: i64) {
    let (x0, y0) = (b.x0.round() as i64, b.y0.round() as i64);
    let (x1, y1) = (b.x1.round() as i64 - 1, b.y1.round() as i64 - 1);
    mesa_image::draw_rect_outline(img, (x0, y0), (x1, y1), c, thick);
}

fn draw_line(img: &mut RgbImage, a: (f32, f32), b: (f32, f32), c: [u8; 3]) {
    let wide = |p: (f32, f32)| (f64::from(p.0), f64::from(p.1));
    mesa_image::draw_line(img, wide(a), wide(b), c);
}

fn draw_arrow(img: &mut RgbImage, from: (f32, f32), to: (f32, f32), c: [u8; 3]) {
    draw_line(img, from, to, c);
    let (dx, dy) = (to.0 - from.0, to.1 - from.1);
    let len = dx.hypot(dy);
    if len < 1.0 {
        return;
    }
    let (ux, uy) = (dx / len, dy / len);
    let head = 8.0f32.min(len / 2.0);
    for sign in [-1.0f32, 1.0] {
        // Rotate the reversed direction by ±30°.
        let (cos, sin) = (0.866f32, 0.5f32 * sign);
        let rx = -ux * cos + uy * sin;
        let ry = -ux * sin - uy * cos;
        draw_line(img, to, (to.0 + head * rx, to.1 + head * ry), c);
    }
}
