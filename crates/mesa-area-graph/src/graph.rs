//! The Area Graph: nodes, relations, construction (docs/area-graph.md) and queries.

use std::borrow::Cow;
use std::collections::BTreeSet;

use mesa_core::{Affine2, BoxF, Mask, Masks, Size};
use petgraph::stable_graph::{NodeIndex, StableDiGraph};
use petgraph::visit::{EdgeRef, IntoEdgeReferences};
use petgraph::Direction;
use serde::{Deserialize, Serialize};

use crate::areas::{self, cmp_area, cmp_box, Area};
use crate::kmeans::{self, ElbowRule};
use crate::{AreaGraphConfig, AreaGraphError};

/// The level of a node: 0..=3 (0 smallest) or the whole-image root above level 3.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum NodeLevel {
    /// An area level, 0..=3.
    Area(u8),
    /// The whole-image root.
    Root,
}

impl NodeLevel {
    /// The area level, or `None` for the root.
    pub fn area_level(&self) -> Option<u8> {
        match self {
            NodeLevel::Area(l) => Some(*l),
            NodeLevel::Root => None,
        }
    }
    /// A rank that orders levels with the root on top (root = 4).
    pub fn rank(&self) -> u8 {
        match self {
            NodeLevel::Area(l) => *l,
            NodeLevel::Root => 4,
        }
    }
}

impl Serialize for NodeLevel {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            NodeLevel::Area(l) => s.serialize_u8(*l),
            NodeLevel::Root => s.serialize_str("root"),
        }
    }
}

impl<'de> Deserialize<'de> for NodeLevel {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            Num(u8),
            Text(String),
        }
        match Raw::deserialize(d)? {
            Raw::Num(l) if l <= 3 => Ok(NodeLevel::Area(l)),
            Raw::Text(t) if t == "root" => Ok(NodeLevel::Root),
            _ => Err(serde::de::Error::custom("level must be 0..=3 or \"root\"")),
        }
    }
}

/// Where a node came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Origin {
    /// A connected component of one mask.
    Mask,
    /// A union of areas: screened-out areas fused in pre-processing, or a common parent made
    /// by graph completion.
    Fused,
    /// An orphan grown to the next level's minimum size by graph completion.
    Expanded,
    /// The whole image.
    Root,
}

/// A relation between two nodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Relation {
    /// Edge from child to parent: δ ≥ δ_h and the parent is strictly larger.
    Inclusion,
    /// Undirected (stored once, from the lower node index): δ_l < δ < δ_h.
    Adjacency,
}

/// Which children [`AreaGraph::children`] returns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChildScope {
    /// Only children one level below (level 3 for the root).
    NextLevel,
    /// All children.
    All,
}

/// One node of the Area Graph.
#[derive(Debug, Clone)]
pub struct AreaNode {
    /// The area's box in the graph frame (integer-valued corners).
    pub box_in_graph: BoxF,
    /// Box area in graph-frame px² (the paper's "size").
    pub size: f32,
    /// Level (from the size) or root.
    pub level: NodeLevel,
    /// How the node was made.
    pub origin: Origin,
    /// Indices (into the input [`Masks`]) of the masks the node came from, sorted.
    pub mask_ids: Vec<usize>,
    /// The area's pixels (graph frame) for mask and pre-processing-fused areas, when
    /// [`AreaGraphConfig::keep_masks`]; `None` for generated nodes and the root.
    pub mask: Option<Mask>,
}

/// δ = overlap(box_a, box_b) / min(size_a, size_b) (0 when a size is 0).
pub fn delta(a: &BoxF, b: &BoxF) -> f32 {
    let m = a.area().min(b.area());
    if m <= 0.0 {
        0.0
    } else {
        a.overlap(b) / m
    }
}

/// The Area Graph of one image (MESA paper §3.1).
#[derive(Debug, Clone)]
pub struct AreaGraph {
    graph: StableDiGraph<AreaNode, Relation>,
    root: NodeIndex,
    image_size: Size,
    graph_frame: Size,
    graph_from_image: Affine2,
    config: AreaGraphConfig,
}

/// Link prediction for two non-root nodes: `(relation, from, to)`.
fn predict(
    a: (NodeIndex, &AreaNode),
    b: (NodeIndex, &AreaNode),
    cfg: &AreaGraphConfig,
) -> Option<(Relation, NodeIndex, NodeIndex)> {
    let d = delta(&a.1.box_in_graph, &b.1.box_in_graph);
    if d >= cfg.delta_high {
        match a.1.size.total_cmp(&b.1.size) {
            std::cmp::Ordering::Less => Some((Relation::Inclusion, a.0, b.0)),
            std::cmp::Ordering::Greater => Some((Relation::Inclusion, b.0, a.0)),
            // Equal sizes: neither can be the parent and δ is too high for adjacency.
            std::cmp::Ordering::Equal => None,
        }
    } else if d > cfg.delta_low {
        let (lo, hi) = if a.0 < b.0 { (a.0, b.0) } else { (b.0, a.0) };
        Some((Relation::Adjacency, lo, hi))
    } else {
        None
    }
}

/// Growth of a box to at least `target` px² (completion's expansion): keep the centre; if both
/// sides are below s = √target make it s×s, else keep the long side w and set the other to
/// target/w; a side longer than the frame is clipped and the other compensated; finally shifted
/// inside the frame. Integer corners, rounded so the result contains the input. `None` when it
/// cannot fit the frame.
pub(crate) fn expand_box(b: &BoxF, target: f32, frame: Size) -> Option<BoxF> {
    let (w, h) = (b.width(), b.height());
    let (fw, fh) = (frame.width as f32, frame.height as f32);
    let s = target.sqrt().ceil();
    let (mut nw, mut nh) = if w < s && h < s {
        (s, s)
    } else if w >= h {
        (w, (target / w).ceil().max(h))
    } else {
        ((target / h).ceil().max(w), h)
    };
    if nw > fw {
        nw = fw;
        nh = (target / nw).ceil().max(h);
    }
    if nh > fh {
        nh = fh;
        nw = (target / nh).ceil().max(w).min(fw);
    }
    if nw > fw || nh > fh || nw * nh < target || nw < w || nh < h {
        return None;
    }
    // Grow symmetrically: x0 − ⌈d/2⌉, x1 + ⌊d/2⌋ keeps the input inside.
    let dx = nw - w;
    let dy = nh - h;
    let grown = BoxF::new(
        b.x0 - (dx / 2.0).ceil(),
        b.y0 - (dy / 2.0).ceil(),
        b.x0 - (dx / 2.0).ceil() + nw,
        b.y0 - (dy / 2.0).ceil() + nh,
    );
    Some(grown.shift_inside(frame))
}

struct Builder<'c> {
    graph: StableDiGraph<AreaNode, Relation>,
    cfg: &'c AreaGraphConfig,
    frame: Size,
    /// Sizes at or above this belong to the root: min(TL_4, image area).
    root_limit: f32,
    /// Orphans whose expansion could not fit: children of the root.
    root_children: BTreeSet<NodeIndex>,
}

impl Builder<'_> {
    fn node_key_cmp(&self, a: NodeIndex, b: NodeIndex) -> std::cmp::Ordering {
        let (na, nb) = (&self.graph[a], &self.graph[b]);
        cmp_box(&na.box_in_graph, &nb.box_in_graph)
            .then_with(|| na.mask_ids.cmp(&nb.mask_ids))
            .then_with(|| a.cmp(&b))
    }

    /// Adds a node and links it to every existing non-root node by link prediction.
    fn add_linked(&mut self, node: AreaNode) -> NodeIndex {
        let others: Vec<NodeIndex> = self.graph.node_indices().collect();
        let n = self.graph.add_node(node);
        for m in others {
            if let Some((rel, from, to)) =
                predict((n, &self.graph[n]), (m, &self.graph[m]), self.cfg)
            {
                self.graph.add_edge(from, to, rel);
            }
        }
        n
    }

    /// A node for a generated box, or `None` when the box is unusable as a node: it would
    /// be screened out, belongs to the root, has no level above `level`, or duplicates an
    /// existing node.
    fn generated(
        &self,
        b: BoxF,
        level: u8,
        origin: Origin,
        mask_ids: Vec<usize>,
    ) -> Option<AreaNode> {
        let size = b.area();
        if size >= self.root_limit
            || size < self.cfg.min_area_size
            || b.aspect() > self.cfg.max_aspect
            || !b.is_inside(self.frame)
        {
            return None;
        }
        let l = self.cfg.level_of_size(size)?;
        if l <= level {
            return None;
        }
        if self
            .graph
            .node_weights()
            .any(|n| cmp_box(&n.box_in_graph, &b).is_eq())
        {
            return None;
        }
        Some(AreaNode {
            box_in_graph: b,
            size,
            level: NodeLevel::Area(l),
            origin,
            mask_ids,
            mask: None,
        })
    }

    fn has_higher_parent(&self, n: NodeIndex, level: u8) -> bool {
        self.graph.edges_directed(n, Direction::Outgoing).any(|e| {
            *e.weight() == Relation::Inclusion && self.graph[e.target()].level.rank() > level
        })
    }

    fn orphans(&self, level: u8) -> Vec<NodeIndex> {
        let mut v: Vec<NodeIndex> = self
            .graph
            .node_indices()
            .filter(|&n| self.graph[n].level == NodeLevel::Area(level))
            .filter(|&n| !self.has_higher_parent(n, level))
            .collect();
        v.sort_by(|&a, &b| self.node_key_cmp(a, b));
        v
    }

    /// Grows `box` to the next level's minimum size and adds the result (or nothing).
    fn try_expand(&mut self, b: &BoxF, level: u8, origin: Origin, ids: Vec<usize>) -> bool {
        let target = self.cfg.level_thresholds[level as usize + 1];
        let Some(e) = expand_box(b, target, self.frame) else {
            return false;
        };
        match self.generated(e, level, origin, ids) {
            Some(node) => {
                self.add_linked(node);
                true
            }
            None => false,
        }
    }

    /// Graph completion (supp. Alg. 1) for levels 0..=2, small to large.
    fn complete(&mut self) {
        let rule = ElbowRule {
            min_spread: self.cfg.elbow_min_spread as f64,
            max_drop_ratio: self.cfg.elbow_max_drop_ratio as f64,
        };
        for level in 0..=2u8 {
            let _span = tracing::debug_span!("completion_level", level).entered();
            let orphans = self.orphans(level);
            if orphans.is_empty() {
                continue;
            }
            let points: Vec<kmeans::Point> = orphans
                .iter()
                .map(|&n| {
                    let (cx, cy) = self.graph[n].box_in_graph.centre();
                    [cx as f64, cy as f64]
                })
                .collect();
            let km = kmeans::cluster(
                &points,
                self.cfg.kmeans_max_k,
                self.cfg.kmeans_max_iterations,
                rule,
            );
            // Clusters in order of first appearance in the (canonically sorted) orphan list.
            let mut order: Vec<usize> = Vec::new();
            for &l in &km.labels {
                if !order.contains(&l) {
                    order.push(l);
                }
            }
            tracing::debug!(
                orphans = orphans.len(),
                k = order.len(),
                "completion clusters"
            );
            for label in order {
                let members: Vec<usize> = (0..orphans.len())
                    .filter(|&i| km.labels[i] == label)
                    .collect();
                if members.len() < 2 {
                    continue; // singletons are expanded below
                }
                let mut fused = vec![false; members.len()];
                for a in 0..members.len() {
                    if fused[a] {
                        continue;
                    }
                    let pa = points[members[a]];
                    let Some(b) = (0..members.len()).filter(|&b| b != a).min_by(|&x, &y| {
                        let dx = dist2(&pa, &points[members[x]]);
                        let dy = dist2(&pa, &points[members[y]]);
                        dx.total_cmp(&dy).then(x.cmp(&y))
                    }) else {
                        continue;
                    };
                    fused[a] = true;
                    fused[b] = true;
                    let (na, nb) = (orphans[members[a]], orphans[members[b]]);
                    self.fuse(na, nb, level);
                }
            }
            // Every orphan still without a higher-level parent (singletons, members whose fusion
            // was unusable) is expanded; if that cannot fit, the root adopts it.
            for n in self.orphans(level) {
                if self.has_higher_parent(n, level) {
                    continue;
                }
                let node = &self.graph[n];
                let (b, ids) = (node.box_in_graph, node.mask_ids.clone());
                if !self.try_expand(&b, level, Origin::Expanded, ids) {
                    tracing::debug!(box_in_graph = ?b, "orphan cannot be expanded: child of the root");
                    self.root_children.insert(n);
                }
            }
        }
    }

    /// A common parent of two orphans of `level`: their union box; when that is still at
    /// `level`, the union grown to the next level. Unusable results add nothing.
    fn fuse(&mut self, a: NodeIndex, b: NodeIndex, level: u8) {
        let ub = self.graph[a]
            .box_in_graph
            .union_box(&self.graph[b].box_in_graph);
        let mut ids = self.graph[a].mask_ids.clone();
        ids.extend_from_slice(&self.graph[b].mask_ids);
        ids.sort_unstable();
        ids.dedup();
        if self.cfg.level_of_size(ub.area()) == Some(level) {
            if ub.aspect() <= self.cfg.max_aspect {
                self.try_expand(&ub, level, Origin::Fused, ids);
            }
        } else if let Some(node) = self.generated(ub, level, Origin::Fused, ids) {
            self.add_linked(node);
        }
    }
}

fn dist2(a: &kmeans::Point, b: &kmeans::Point) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

impl AreaGraph {
    /// Builds the graph of masks whose frame is also the image's (see [`Self::build_for_image`]).
    pub fn build(masks: &Masks, config: &AreaGraphConfig) -> Result<AreaGraph, AreaGraphError> {
        Self::build_for_image(masks, masks.frame, config)
    }

    /// Builds the graph of the image of `image_size` from its masks (docs/area-graph.md).
    ///
    /// Masks in the graph frame ([`AreaGraphConfig::graph_frame`]) are used as they are; masks in
    /// another frame are resized (nearest) to it when their aspect ratio matches the image's
    /// within 1%; otherwise, or for an empty frame, this is an error. Zero usable areas give a graph with just the root and a warning.
    pub fn build_for_image(
        masks: &Masks,
        image_size: Size,
        config: &AreaGraphConfig,
    ) -> Result<AreaGraph, AreaGraphError> {
        let _span = tracing::info_span!("area_graph", masks = masks.len()).entered();
        config.validate()?;
        let frame = config.graph_frame;
        let mismatch = |reason: &str| AreaGraphError::FrameMismatch {
            masks: masks.frame,
            graph: frame,
            image: image_size,
            reason: reason.to_string(),
        };
        if masks.frame.width == 0 || masks.frame.height == 0 {
            return Err(mismatch("the masks' frame is empty"));
        }
        if image_size.width == 0 || image_size.height == 0 {
            return Err(mismatch("the image is empty"));
        }
        // Masks already in the graph frame are taken as they are; masks in another frame must
        // be a resize of the image (aspect ratios within 1%) to be resized to the graph frame.
        let (am, ai) = (masks.frame.aspect_w_over_h(), image_size.aspect_w_over_h());
        if masks.frame != frame && ((am - ai) / ai).abs() > 0.01 {
            return Err(mismatch(
                "they are neither in the graph frame nor a resize of the image (aspect ratios differ by more than 1%)",
            ));
        }
        for (index, e) in masks.entries.iter().enumerate() {
            if e.mask.frame() != masks.frame {
                return Err(AreaGraphError::MaskFrame {
                    index,
                    got: e.mask.frame(),
                    expected: masks.frame,
                });
            }
        }
        let masks_in_graph: Cow<Masks> = if masks.frame == frame {
            Cow::Borrowed(masks)
        } else {
            let _s = tracing::info_span!("resize_masks").entered();
            Cow::Owned(masks.resized(frame))
        };

        let raw: Vec<Area> = {
            let _s = tracing::info_span!("components").entered();
            let mut v = Vec::new();
            for (id, e) in masks_in_graph.entries.iter().enumerate() {
                for (pbox, mask) in
                    areas::components(&e.mask, config.tiny_component_size, config.keep_masks)
                {
                    v.push(Area {
                        box_in_graph: pbox.to_boxf(),
                        mask,
                        mask_ids: vec![id],
                        fused: false,
                    });
                }
            }
            v
        };
        let n_components = raw.len();
        let screened = {
            let _s = tracing::info_span!("screen_and_fuse").entered();
            areas::screen_and_fuse(raw, config)
        };
        let root_limit = config.level_thresholds[4].min(frame.area() as f32);
        let (mut kept, root_ids) = {
            let _s = tracing::info_span!("near_duplicates").entered();
            areas::remove_near_duplicates(screened, frame, root_limit, config)
        };
        kept.sort_by(cmp_area);

        let mut b = Builder {
            graph: StableDiGraph::with_capacity(kept.len() * 2 + 1, kept.len() * 4),
            cfg: config,
            frame,
            root_limit,
            root_children: BTreeSet::new(),
        };
        {
            let _s = tracing::info_span!("link_prediction", areas = kept.len()).entered();
            let mut ids = Vec::with_capacity(kept.len());
            for a in kept {
                let size = a.size();
                let Some(level) = config.level_of_size(size) else {
                    // Unreachable after screening (T_s ≥ TL_0) and root merging; skip safely.
                    continue;
                };
                ids.push(b.graph.add_node(AreaNode {
                    box_in_graph: a.box_in_graph,
                    size,
                    level: NodeLevel::Area(level),
                    origin: if a.fused { Origin::Fused } else { Origin::Mask },
                    mask_ids: a.mask_ids,
                    mask: a.mask,
                }));
            }
            for i in 0..ids.len() {
                for j in i + 1..ids.len() {
                    let (ni, nj) = (ids[i], ids[j]);
                    if let Some((rel, from, to)) =
                        predict((ni, &b.graph[ni]), (nj, &b.graph[nj]), config)
                    {
                        b.graph.add_edge(from, to, rel);
                    }
                }
            }
        }
        let n_areas = b.graph.node_count();
        if n_areas == 0 {
            tracing::warn!(
                masks = masks.len(),
                components = n_components,
                "no usable area (all screened out): the area graph is just the root"
            );
        }
        {
            let _s = tracing::info_span!("completion").entered();
            b.complete();
        }
        let root = b.graph.add_node(AreaNode {
            box_in_graph: frame.full_box(),
            size: frame.area() as f32,
            level: NodeLevel::Root,
            origin: Origin::Root,
            mask_ids: root_ids,
            mask: None,
        });
        let children: Vec<NodeIndex> = b
            .graph
            .node_indices()
            .filter(|&n| n != root)
            .filter(|&n| {
                b.graph[n].level == NodeLevel::Area(3)
                    || b.root_children.contains(&n)
                    || !b
                        .graph
                        .edges_directed(n, Direction::Outgoing)
                        .any(|e| *e.weight() == Relation::Inclusion)
            })
            .collect();
        for c in children {
            b.graph.add_edge(c, root, Relation::Inclusion);
        }
        tracing::info!(
            areas = n_areas,
            nodes = b.graph.node_count(),
            edges = b.graph.edge_count(),
            "area graph built"
        );
        Ok(AreaGraph {
            graph: b.graph,
            root,
            image_size,
            graph_frame: frame,
            graph_from_image: Affine2::resize(image_size, frame),
            config: config.clone(),
        })
    }

    /// The underlying petgraph (inclusion edges child → parent).
    pub fn graph(&self) -> &StableDiGraph<AreaNode, Relation> {
        &self.graph
    }
    /// The whole-image root.
    pub fn root(&self) -> NodeIndex {
        self.root
    }
    /// Size of the image the graph was built for (image frame).
    pub fn image_size(&self) -> Size {
        self.image_size
    }
    /// The graph frame all boxes live in.
    pub fn graph_frame(&self) -> Size {
        self.graph_frame
    }
    /// Transform from the image frame to the graph frame.
    pub fn graph_from_image(&self) -> Affine2 {
        self.graph_from_image
    }
    /// The configuration used.
    pub fn config(&self) -> &AreaGraphConfig {
        &self.config
    }
    /// Number of nodes (root included).
    pub fn node_count(&self) -> usize {
        self.graph.node_count()
    }
    /// Number of edges (inclusion and adjacency).
    pub fn edge_count(&self) -> usize {
        self.graph.edge_count()
    }
    /// All node indices, ascending.
    pub fn node_indices(&self) -> Vec<NodeIndex> {
        self.graph.node_indices().collect()
    }
    /// A node. Panics on an index not from this graph (a programming error).
    pub fn node(&self, n: NodeIndex) -> &AreaNode {
        &self.graph[n]
    }
    /// A node's level.
    pub fn level(&self, n: NodeIndex) -> NodeLevel {
        self.graph[n].level
    }
    /// Nodes of area level `level`, ascending index.
    pub fn nodes_at_level(&self, level: u8) -> Vec<NodeIndex> {
        self.graph
            .node_indices()
            .filter(|&n| self.graph[n].level == NodeLevel::Area(level))
            .collect()
    }
    /// Parents of `n` (targets of its inclusion edges), ascending.
    pub fn parents(&self, n: NodeIndex) -> Vec<NodeIndex> {
        self.related(n, Direction::Outgoing, Relation::Inclusion)
    }
    /// Children of `n` (sources of inclusion edges into it), ascending.
    pub fn children(&self, n: NodeIndex, scope: ChildScope) -> Vec<NodeIndex> {
        let all = self.related(n, Direction::Incoming, Relation::Inclusion);
        match scope {
            ChildScope::All => all,
            ChildScope::NextLevel => {
                let want = self.graph[n].level.rank().checked_sub(1);
                all.into_iter()
                    .filter(|&c| Some(self.graph[c].level.rank()) == want)
                    .collect()
            }
        }
    }
    /// Adjacent nodes of `n`, ascending.
    pub fn neighbours(&self, n: NodeIndex) -> Vec<NodeIndex> {
        let mut v = self.related(n, Direction::Outgoing, Relation::Adjacency);
        v.extend(self.related(n, Direction::Incoming, Relation::Adjacency));
        v.sort_unstable();
        v.dedup();
        v
    }
    fn related(&self, n: NodeIndex, dir: Direction, rel: Relation) -> Vec<NodeIndex> {
        let mut v: Vec<NodeIndex> = self
            .graph
            .edges_directed(n, dir)
            .filter(|e| *e.weight() == rel)
            .map(|e| {
                if dir == Direction::Outgoing {
                    e.target()
                } else {
                    e.source()
                }
            })
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    }
    /// IoU of two nodes' boxes.
    pub fn iou(&self, a: NodeIndex, b: NodeIndex) -> f32 {
        self.graph[a].box_in_graph.iou(&self.graph[b].box_in_graph)
    }
    /// Intersection area of two nodes' boxes, graph-frame px².
    pub fn overlap(&self, a: NodeIndex, b: NodeIndex) -> f32 {
        self.graph[a]
            .box_in_graph
            .overlap(&self.graph[b].box_in_graph)
    }
    /// δ of two nodes: overlap / min(size).
    pub fn delta(&self, a: NodeIndex, b: NodeIndex) -> f32 {
        delta(&self.graph[a].box_in_graph, &self.graph[b].box_in_graph)
    }

    /// Checks every structural invariant of the Area Graph and returns the violations (empty when
    /// the graph is sound): boxes inside the frame; sizes = box areas with their levels; no
    /// screened-out node; inclusion edges to strictly larger nodes with δ ≥ δ_h; adjacency only
    /// for δ_l < δ < δ_h; edges exactly as link prediction says between non-root nodes; every
    /// non-root node has a parent, one of a higher level (or the root); the inclusion edges form
    /// a DAG in which every node reaches the root.
    pub fn violations(&self) -> Vec<String> {
        let cfg = &self.config;
        let g = &self.graph;
        let mut out = Vec::new();
        let r = &g[self.root];
        if r.level != NodeLevel::Root || r.box_in_graph != self.graph_frame.full_box() {
            out.push("root is not the whole graph frame".into());
        }
        for n in g.node_indices() {
            let a = &g[n];
            if n == self.root {
                continue;
            }
            if a.level == NodeLevel::Root || a.origin == Origin::Root {
                out.push(format!("node {n:?} is a second root"));
            }
            let b = a.box_in_graph;
            if !b.is_valid() || !b.is_inside(self.graph_frame) {
                out.push(format!("node {n:?} box {b:?} outside the frame"));
            }
            if (a.size - b.area()).abs() > 1e-3 * b.area().max(1.0) {
                out.push(format!(
                    "node {n:?} size {} ≠ box area {}",
                    a.size,
                    b.area()
                ));
            }
            if a.size < cfg.min_area_size || b.aspect() > cfg.max_aspect {
                out.push(format!(
                    "node {n:?} box {b:?} should have been screened out"
                ));
            }
            if cfg.level_of_size(a.size).map(NodeLevel::Area) != Some(a.level) {
                out.push(format!(
                    "node {n:?} size {} has level {:?}",
                    a.size, a.level
                ));
            }
            let parents = self.parents(n);
            if parents.is_empty() {
                out.push(format!("node {n:?} has no parent"));
            }
            let lvl = a.level.rank();
            if lvl < 3 && !parents.iter().any(|&p| g[p].level.rank() > lvl) {
                out.push(format!(
                    "node {n:?} at level {lvl} has no higher-level parent"
                ));
            }
        }
        for e in g.edge_references() {
            let (s, t) = (e.source(), e.target());
            let d = self.delta(s, t);
            match e.weight() {
                Relation::Inclusion => {
                    if g[t].size <= g[s].size || d < cfg.delta_high {
                        out.push(format!(
                            "inclusion {s:?}→{t:?} with δ {d} and sizes {} → {}",
                            g[s].size, g[t].size
                        ));
                    }
                    if s == self.root {
                        out.push("the root has a parent".into());
                    }
                }
                Relation::Adjacency => {
                    if !(d > cfg.delta_low && d < cfg.delta_high) {
                        out.push(format!("adjacency {s:?}–{t:?} with δ {d}"));
                    }
                    if s == self.root || t == self.root {
                        out.push("the root has a neighbour".into());
                    }
                }
            }
        }
        // Edges between non-root nodes are exactly the predicted ones (and not duplicated).
        let non_root: Vec<NodeIndex> = g.node_indices().filter(|&n| n != self.root).collect();
        let mut seen = BTreeSet::new();
        for e in g.edge_references() {
            if !seen.insert((e.source().index(), e.target().index(), *e.weight() as u8)) {
                out.push(format!("duplicate edge {:?}→{:?}", e.source(), e.target()));
            }
        }
        for (i, &a) in non_root.iter().enumerate() {
            for &b in &non_root[i + 1..] {
                let want = predict((a, &g[a]), (b, &g[b]), cfg);
                let have: Vec<(Relation, NodeIndex, NodeIndex)> = g
                    .edges_connecting(a, b)
                    .chain(g.edges_connecting(b, a))
                    .map(|e| (*e.weight(), e.source(), e.target()))
                    .collect();
                let ok = match want {
                    None => have.is_empty(),
                    Some(w) => have.len() == 1 && have[0] == w,
                };
                if !ok {
                    out.push(format!(
                        "edges {a:?}/{b:?} are {have:?}, link prediction says {want:?}"
                    ));
                }
            }
        }
        // DAG reaching the root: walk down from the root along reversed inclusion edges.
        let mut reached = BTreeSet::from([self.root]);
        let mut stack = vec![self.root];
        while let Some(n) = stack.pop() {
            for c in self.children(n, ChildScope::All) {
                if reached.insert(c) {
                    stack.push(c);
                }
            }
        }
        if reached.len() != g.node_count() {
            out.push(format!(
                "{} nodes do not reach the root",
                g.node_count() - reached.len()
            ));
        }
        let inclusion_only =
            petgraph::visit::EdgeFiltered::from_fn(g, |e| *e.weight() == Relation::Inclusion);
        if petgraph::algo::toposort(&inclusion_only, None).is_err() {
            out.push("inclusion edges have a cycle".into());
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expansion_rules() {
        let f = Size::new(640, 480);
        // Both sides short: square of side s, centred.
        let e = expand_box(&BoxF::new(220.0, 60.0, 300.0, 140.0), 16_900.0, f).unwrap();
        assert_eq!(e, BoxF::new(195.0, 35.0, 325.0, 165.0));
        // Long side kept, the other set to s²/w (rounded up), shifted inside.
        let e = expand_box(&BoxF::new(330.0, 320.0, 630.0, 470.0), 65_536.0, f).unwrap();
        assert_eq!(e.width(), 300.0);
        assert_eq!(e.height(), 219.0);
        assert_eq!(e.y1, 480.0);
        // Near a corner: shifted, still contains the input.
        let b = BoxF::new(0.0, 0.0, 90.0, 90.0);
        let e = expand_box(&b, 152_100.0, f).unwrap();
        assert_eq!(e, BoxF::new(0.0, 0.0, 390.0, 390.0));
        // Too large for the frame.
        assert!(expand_box(&b, 400_000.0, f).is_none());
    }

    #[test]
    fn level_serialises_as_number_or_root() {
        assert_eq!(serde_json::to_string(&NodeLevel::Area(2)).unwrap(), "2");
        assert_eq!(serde_json::to_string(&NodeLevel::Root).unwrap(), "\"root\"");
        let l: NodeLevel = serde_json::from_str("\"root\"").unwrap();
        assert_eq!(l, NodeLevel::Root);
        assert!(serde_json::from_str::<NodeLevel>("7").is_err());
    }
}
