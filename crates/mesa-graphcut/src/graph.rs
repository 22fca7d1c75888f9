//! The Boykov–Kolmogorov max-flow solver (clean-room, from Boykov & Kolmogorov, "An Experimental
//! Comparison of Min-Cut/Max-Flow Algorithms for Energy Minimization in Vision", PAMI 2004).
//!
//! Two search trees, S (rooted at the source) and T (rooted at the sink), grow from the
//! terminals; when they touch, the path is augmented, saturated tree links turn their children
//! into orphans, and orphans are re-attached (adoption) or freed. Trees are reused across
//! augmentations. The active set is a FIFO queue; parents are chosen with the paper's
//! distance/timestamp heuristic (prefer parents known to be close to the terminal, with the
//! distance computed recently).
//!
//! Storage is flat: nodes in one array, arcs in CSR order (all arcs leaving a node contiguous),
//! each arc knowing its reverse ("sister") arc. Edges are buffered as an edge list while the graph
//! is built and laid out in CSR at [`Graph::max_flow`]; no allocation per edge, and
//! [`Graph::reset`] keeps every buffer for the next problem.

use crate::capacity::Capacity;

/// Errors raised while building a graph.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GraphError {
    /// A node index is not smaller than the number of nodes.
    #[error("node {node} is out of range (the graph has {num_nodes} nodes)")]
    NodeOutOfRange {
        /// The offending index.
        node: usize,
        /// Number of nodes in the graph.
        num_nodes: usize,
    },
    /// A pair-edge capacity is negative or not finite.
    #[error("edge {from} -> {to}: capacity {value} is negative or not finite")]
    InvalidEdgeCapacity {
        /// Tail node.
        from: usize,
        /// Head node.
        to: usize,
        /// The value (converted to f64).
        value: f64,
    },
    /// A terminal capacity is not finite.
    #[error("terminal edge of node {node}: capacity {value} is not finite")]
    InvalidTerminalCapacity {
        /// The node.
        node: usize,
        /// The value (converted to f64).
        value: f64,
    },
    /// More nodes or edges than 32-bit indices can address.
    #[error("graph too large: {what}")]
    TooLarge {
        /// What overflowed.
        what: &'static str,
    },
}

/// Parent marker: the node hangs directly off its terminal.
const TERMINAL: u32 = u32::MAX - 1;
/// Parent marker: the node lost its parent and awaits adoption.
const ORPHAN: u32 = u32::MAX - 2;
/// "No arc / no node".
const NONE: u32 = u32::MAX;
/// Largest index usable for nodes and arcs.
const MAX_INDEX: usize = (u32::MAX - 3) as usize;

const FREE: u8 = 0;
const TREE_S: u8 = 1;
const TREE_T: u8 = 2;

#[derive(Clone, Copy, Debug)]
struct EdgeSpec<C> {
    tail: u32,
    head: u32,
    cap: C,
    rev_cap: C,
}

#[derive(Clone, Copy, Debug)]
struct Arc<C> {
    /// Node the arc points to.
    head: u32,
    /// Index of the reverse arc.
    sister: u32,
    /// Residual capacity.
    rcap: C,
}

#[derive(Clone, Copy, Debug)]
struct Node<C> {
    /// Residual terminal capacity: > 0 towards the source, < 0 towards the sink.
    tr: C,
    /// Arc from this node to its parent, or `TERMINAL` / `ORPHAN` / `NONE`.
    parent: u32,
    /// Next node in the active queue (self for the last one), `NONE` when not queued.
    next_active: u32,
    /// Time at which `dist` was last known to be exact.
    ts: u32,
    /// Distance to the terminal along the tree.
    dist: u32,
    /// `FREE`, `TREE_S` or `TREE_T`.
    tree: u8,
}

/// Counters of the last [`Graph::max_flow`] run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SolveStats {
    /// Number of augmenting paths.
    pub augmentations: u64,
    /// Number of orphans processed during adoption.
    pub orphans: u64,
    /// Number of active nodes taken from the queue.
    pub growths: u64,
}

/// An s-t graph with a Boykov–Kolmogorov max-flow solver.
///
/// ```
/// use mesa_graphcut::Graph;
/// let mut g = Graph::<i64>::new();
/// let first = g.add_nodes(2);
/// g.add_tedge(first, 5, 1).unwrap(); // source -> 0 cap 5, 0 -> sink cap 1
/// g.add_tedge(first + 1, 0, 4).unwrap();
/// g.add_edge(first, first + 1, 3, 0).unwrap();
/// assert_eq!(g.max_flow(), 4); // 1 (netted at node 0) + 3 through the pair edge
/// assert!(g.is_source_side(0));
/// assert!(!g.is_source_side(1));
/// ```
#[derive(Clone, Debug)]
pub struct Graph<C: Capacity> {
    // Build state.
    num_nodes: usize,
    /// Netted terminal capacity per node as built (positive: source, negative: sink).
    tr_built: Vec<C>,
    /// Flow pushed by netting the terminal edges (sum of min(source, sink) per node).
    netted_flow: C,
    edges: Vec<EdgeSpec<C>>,
    // Solve state.
    offsets: Vec<u32>,
    arcs: Vec<Arc<C>>,
    nodes: Vec<Node<C>>,
    orphans: Vec<u32>,
    queue_first: u32,
    queue_last: u32,
    time: u32,
    flow: C,
    solved: bool,
    stats: SolveStats,
}

impl<C: Capacity> Default for Graph<C> {
    fn default() -> Self {
        Self::new()
    }
}

impl<C: Capacity> Graph<C> {
    /// An empty graph.
    pub fn new() -> Self {
        Self::with_capacity(0, 0)
    }

    /// An empty graph with room for `nodes` nodes and `edges` pair edges.
    pub fn with_capacity(nodes: usize, edges: usize) -> Self {
        Graph {
            num_nodes: 0,
            tr_built: Vec::with_capacity(nodes),
            netted_flow: C::ZERO,
            edges: Vec::with_capacity(edges),
            offsets: Vec::with_capacity(nodes + 1),
            arcs: Vec::with_capacity(2 * edges),
            nodes: Vec::with_capacity(nodes),
            orphans: Vec::new(),
            queue_first: NONE,
            queue_last: NONE,
            time: 0,
            flow: C::ZERO,
            solved: false,
            stats: SolveStats::default(),
        }
    }

    /// Removes all nodes and edges, keeping every allocation for the next problem.
    pub fn reset(&mut self) {
        self.num_nodes = 0;
        self.tr_built.clear();
        self.netted_flow = C::ZERO;
        self.edges.clear();
        self.solved = false;
        self.flow = C::ZERO;
        self.stats = SolveStats::default();
    }

    /// Number of nodes (terminals not counted).
    pub fn num_nodes(&self) -> usize {
        self.num_nodes
    }

    /// Number of pair edges stored (self loops and all-zero edges are dropped, not counted).
    pub fn num_edges(&self) -> usize {
        self.edges.len()
    }

    /// Adds one node; returns its index.
    ///
    /// # Panics
    /// If the graph already holds `u32::MAX - 3` nodes.
    pub fn add_node(&mut self) -> usize {
        self.add_nodes(1)
    }

    /// Adds `count` nodes; returns the index of the first. Indices are consecutive.
    ///
    /// # Panics
    /// If the total would exceed `u32::MAX - 3` nodes (use [`Graph::try_add_nodes`] to get an
    /// error instead).
    pub fn add_nodes(&mut self, count: usize) -> usize {
        match self.try_add_nodes(count) {
            Ok(first) => first,
            Err(e) => panic!("{e}"),
        }
    }

    /// Adds `count` nodes; returns the index of the first, or an error when 32-bit indices
    /// cannot address them.
    pub fn try_add_nodes(&mut self, count: usize) -> Result<usize, GraphError> {
        let first = self.num_nodes;
        if count > MAX_INDEX - first {
            return Err(GraphError::TooLarge { what: "nodes" });
        }
        self.num_nodes += count;
        self.tr_built.resize(self.num_nodes, C::ZERO);
        self.solved = false;
        Ok(first)
    }

    #[inline(always)]
    fn check_node(&self, node: usize) -> Result<(), GraphError> {
        if node >= self.num_nodes {
            Err(GraphError::NodeOutOfRange {
                node,
                num_nodes: self.num_nodes,
            })
        } else {
            Ok(())
        }
    }

    /// Adds terminal edges source → `node` with `cap_source` and `node` → sink with `cap_sink`.
    ///
    /// Repeated calls accumulate. As in BK the two are netted into one residual: the common
    /// part `min(cap_source, cap_sink)` is flow that any cut pays, so it is added to the flow at
    /// once and only the difference is kept. Negative values are therefore fine (they shift the
    /// cut cost by a constant); values must be finite.
    #[inline]
    pub fn add_tedge(&mut self, node: usize, cap_source: C, cap_sink: C) -> Result<(), GraphError> {
        self.check_node(node)?;
        for value in [cap_source, cap_sink] {
            if !value.is_valid() {
                return Err(GraphError::InvalidTerminalCapacity {
                    node,
                    value: value.to_f64(),
                });
            }
        }
        let mut cap_source = cap_source;
        let mut cap_sink = cap_sink;
        let current = self.tr_built[node];
        if current > C::ZERO {
            cap_source += current;
        } else {
            cap_sink -= current;
        }
        self.netted_flow += cap_source.min_of(cap_sink);
        self.tr_built[node] = cap_source - cap_sink;
        self.solved = false;
        Ok(())
    }

    /// Adds a pair edge `from` → `to` with capacity `cap` and `to` → `from` with `rev_cap`.
    ///
    /// Both must be finite and ≥ 0. A self loop (`from == to`) never crosses a cut and is
    /// ignored, as is an edge with both capacities zero (dense MRFs add many). Parallel edges
    /// are allowed (their capacities add up).
    #[inline]
    pub fn add_edge(
        &mut self,
        from: usize,
        to: usize,
        cap: C,
        rev_cap: C,
    ) -> Result<(), GraphError> {
        self.check_node(from)?;
        self.check_node(to)?;
        for (a, b, value) in [(from, to, cap), (to, from, rev_cap)] {
            if !(value.is_valid() && value >= C::ZERO) {
                return Err(GraphError::InvalidEdgeCapacity {
                    from: a,
                    to: b,
                    value: value.to_f64(),
                });
            }
        }
        if from == to || (cap == C::ZERO && rev_cap == C::ZERO) {
            // Never crosses a cut with capacity and never carries flow.
            return Ok(());
        }
        if 2 * (self.edges.len() + 1) > MAX_INDEX {
            return Err(GraphError::TooLarge { what: "edges" });
        }
        self.edges.push(EdgeSpec {
            tail: from as u32,
            head: to as u32,
            cap,
            rev_cap,
        });
        self.solved = false;
        Ok(())
    }

    /// Reserves room for `additional` more pair edges.
    pub fn reserve_edges(&mut self, additional: usize) {
        self.edges.reserve(additional);
    }

    /// Appends a pair edge whose nodes and capacities the caller has already validated
    /// (in range, finite, ≥ 0, not a self loop, not both zero).
    #[inline(always)]
    pub(crate) fn push_validated_edge(&mut self, from: u32, to: u32, cap: C, rev_cap: C) {
        debug_assert!((from as usize) < self.num_nodes && (to as usize) < self.num_nodes);
        debug_assert!(from != to && cap >= C::ZERO && rev_cap >= C::ZERO);
        self.edges.push(EdgeSpec {
            tail: from,
            head: to,
            cap,
            rev_cap,
        });
        self.solved = false;
    }

    /// The flow of the last [`Graph::max_flow`] (zero before the first).
    pub fn flow(&self) -> C {
        self.flow
    }

    /// Counters of the last [`Graph::max_flow`].
    pub fn stats(&self) -> SolveStats {
        self.stats
    }

    /// Which side of the minimum cut `node` lies on, by BK's rule: a node is on the sink side
    /// iff it can reach the sink in the final residual graph; all other nodes (including nodes
    /// connected to neither tree) are on the source side. This selects, among all minimum cuts,
    /// the one with the smallest sink set.
    ///
    /// Before [`Graph::max_flow`] (or after the graph changed) every node reports the source
    /// side.
    ///
    /// # Panics
    /// If `node >= self.num_nodes()`.
    #[inline]
    pub fn is_source_side(&self, node: usize) -> bool {
        assert!(node < self.num_nodes, "node {node} out of range");
        !self.solved || self.nodes[node].tree != TREE_T
    }

    /// Number of nodes on the source side (see [`Graph::is_source_side`]).
    pub fn source_side_count(&self) -> usize {
        if !self.solved {
            return self.num_nodes;
        }
        self.nodes.iter().filter(|n| n.tree != TREE_T).count()
    }

    /// Computes the maximum flow (= minimum cut value, including the netted terminal flow) of
    /// the current graph, from scratch, and returns it. Afterwards [`Graph::is_source_side`]
    /// reports the cut.
    pub fn max_flow(&mut self) -> C {
        self.layout_arcs();
        self.init_trees();
        self.run_bk();
        self.solved = true;
        self.flow
    }

    /// Lays the edge list out in CSR order with sister links.
    fn layout_arcs(&mut self) {
        let n = self.num_nodes;
        let offsets = &mut self.offsets;
        offsets.clear();
        offsets.resize(n + 1, 0);
        for e in &self.edges {
            offsets[e.tail as usize + 1] += 1;
            offsets[e.head as usize + 1] += 1;
        }
        for i in 0..n {
            offsets[i + 1] += offsets[i];
        }
        // `nodes[i].next_active` temporarily serves as the insertion cursor of node i.
        self.nodes.clear();
        self.nodes.extend(offsets[..n].iter().map(|&start| Node {
            tr: C::ZERO,
            parent: NONE,
            next_active: start,
            ts: 0,
            dist: 0,
            tree: FREE,
        }));
        let total = offsets[n] as usize;
        // Every slot below `total` is written exactly once below, so only new slots need a value
        // (no refill when a reused graph has the same size).
        self.arcs.truncate(total);
        self.arcs.resize(
            total,
            Arc {
                head: 0,
                sister: 0,
                rcap: C::ZERO,
            },
        );
        let nodes = &mut self.nodes;
        let arcs = &mut self.arcs;
        for e in &self.edges {
            let a = nodes[e.tail as usize].next_active;
            nodes[e.tail as usize].next_active = a + 1;
            let b = nodes[e.head as usize].next_active;
            nodes[e.head as usize].next_active = b + 1;
            arcs[a as usize] = Arc {
                head: e.head,
                sister: b,
                rcap: e.cap,
            };
            arcs[b as usize] = Arc {
                head: e.tail,
                sister: a,
                rcap: e.rev_cap,
            };
        }
    }

    /// Puts every node with a terminal residual into its tree and the active queue.
    fn init_trees(&mut self) {
        self.queue_first = NONE;
        self.queue_last = NONE;
        self.time = 0;
        self.flow = self.netted_flow;
        self.stats = SolveStats::default();
        self.orphans.clear();
        for i in 0..self.num_nodes {
            let tr = self.tr_built[i];
            let node = &mut self.nodes[i];
            node.tr = tr;
            node.next_active = NONE;
            node.ts = 0;
            if tr > C::ZERO {
                node.tree = TREE_S;
                node.parent = TERMINAL;
                node.dist = 1;
            } else if tr < C::ZERO {
                node.tree = TREE_T;
                node.parent = TERMINAL;
                node.dist = 1;
            } else {
                node.tree = FREE;
                node.parent = NONE;
                node.dist = 0;
                continue;
            }
            self.push_active(i as u32);
        }
    }

    #[inline(always)]
    fn push_active(&mut self, p: u32) {
        let node = &mut self.nodes[p as usize];
        if node.next_active != NONE {
            return;
        }
        node.next_active = p;
        if self.queue_last == NONE {
            self.queue_first = p;
        } else {
            self.nodes[self.queue_last as usize].next_active = p;
        }
        self.queue_last = p;
    }

    /// Next active node that still belongs to a tree.
    #[inline(always)]
    fn pop_active(&mut self) -> Option<u32> {
        loop {
            let p = self.queue_first;
            if p == NONE {
                return None;
            }
            let node = &mut self.nodes[p as usize];
            let next = node.next_active;
            node.next_active = NONE;
            if next == p {
                self.queue_first = NONE;
                self.queue_last = NONE;
            } else {
                self.queue_first = next;
            }
            if node.tree != FREE {
                return Some(p);
            }
        }
    }

    fn run_bk(&mut self) {
        let _span = tracing::trace_span!("bk_max_flow", nodes = self.num_nodes).entered();
        // The node that found the last path stays current and resumes its arc scan where it
        // stopped: arcs before that point were handled, and any neighbour that has been freed
        // since pushed this node back into the queue (adoption activates such neighbours).
        let mut current = NONE;
        let mut resume_at = 0usize;
        loop {
            let (p, start) = if current != NONE && self.nodes[current as usize].tree != FREE {
                (current, resume_at)
            } else {
                match self.pop_active() {
                    Some(p) => (p, self.offsets[p as usize] as usize),
                    None => break,
                }
            };
            current = NONE;
            self.stats.growths += 1;
            let bridge = if self.nodes[p as usize].tree == TREE_S {
                self.grow::<true>(p, start)
            } else {
                self.grow::<false>(p, start)
            };
            let Some((bridge, at)) = bridge else {
                continue;
            };
            current = p;
            resume_at = at;
            self.time = self.time.wrapping_add(1);
            if self.time == 0 {
                // Timestamps wrapped: clear them so `ts == time` keeps meaning "set this phase".
                for node in &mut self.nodes {
                    node.ts = 0;
                }
                self.time = 1;
            }
            self.stats.augmentations += 1;
            self.augment(bridge);
            self.adopt_orphans();
        }
    }

    /// Grows the tree of `p` (S when `SOURCE`) over `p`'s arcs from arc `start` on. When the
    /// trees touch, returns the S→T bridge arc and the position of the arc that found it.
    #[inline(always)]
    fn grow<const SOURCE: bool>(&mut self, p: u32, start: usize) -> Option<(u32, usize)> {
        let end = self.offsets[p as usize + 1] as usize;
        let (own, other) = if SOURCE {
            (TREE_S, TREE_T)
        } else {
            (TREE_T, TREE_S)
        };
        let p_ts = self.nodes[p as usize].ts;
        let p_dist = self.nodes[p as usize].dist;
        for a in start..end {
            let arc = self.arcs[a];
            let residual = if SOURCE {
                arc.rcap
            } else {
                self.arcs[arc.sister as usize].rcap
            };
            if residual <= C::ZERO {
                continue;
            }
            let q = arc.head as usize;
            let tree = self.nodes[q].tree;
            if tree == FREE {
                let nq = &mut self.nodes[q];
                nq.tree = own;
                nq.parent = arc.sister;
                nq.ts = p_ts;
                nq.dist = p_dist + 1;
                self.push_active(q as u32);
            } else if tree == other {
                return Some((if SOURCE { a as u32 } else { arc.sister }, a));
            } else {
                let nq = &mut self.nodes[q];
                if nq.ts <= p_ts && nq.dist > p_dist {
                    // Distance heuristic: p is a shorter (and no staler) route for q.
                    nq.parent = arc.sister;
                    nq.ts = p_ts;
                    nq.dist = p_dist + 1;
                }
            }
        }
        None
    }

    #[inline(always)]
    fn make_orphan(&mut self, x: usize) {
        self.nodes[x].parent = ORPHAN;
        self.orphans.push(x as u32);
    }

    /// Pushes the bottleneck flow along source → … → tail(bridge) → head(bridge) → … → sink.
    fn augment(&mut self, bridge: u32) {
        let bridge = bridge as usize;
        let sister = self.arcs[bridge].sister as usize;
        let s_end = self.arcs[sister].head as usize;
        let t_end = self.arcs[bridge].head as usize;

        // Bottleneck.
        let mut f = self.arcs[bridge].rcap;
        let mut x = s_end;
        loop {
            let par = self.nodes[x].parent;
            if par == TERMINAL {
                f = f.min_of(self.nodes[x].tr);
                break;
            }
            let par = par as usize;
            f = f.min_of(self.arcs[self.arcs[par].sister as usize].rcap);
            x = self.arcs[par].head as usize;
        }
        x = t_end;
        loop {
            let par = self.nodes[x].parent;
            if par == TERMINAL {
                f = f.min_of(-self.nodes[x].tr);
                break;
            }
            let par = par as usize;
            f = f.min_of(self.arcs[par].rcap);
            x = self.arcs[par].head as usize;
        }

        // Push.
        self.arcs[bridge].rcap -= f;
        self.arcs[sister].rcap += f;
        x = s_end;
        loop {
            let par = self.nodes[x].parent;
            if par == TERMINAL {
                self.nodes[x].tr -= f;
                if self.nodes[x].tr <= C::ZERO {
                    self.make_orphan(x);
                }
                break;
            }
            let par = par as usize;
            let down = self.arcs[par].sister as usize; // parent -> x
            self.arcs[par].rcap += f;
            self.arcs[down].rcap -= f;
            let next = self.arcs[par].head as usize;
            if self.arcs[down].rcap <= C::ZERO {
                self.make_orphan(x);
            }
            x = next;
        }
        x = t_end;
        loop {
            let par = self.nodes[x].parent;
            if par == TERMINAL {
                self.nodes[x].tr += f;
                if self.nodes[x].tr >= C::ZERO {
                    self.make_orphan(x);
                }
                break;
            }
            let par = par as usize;
            let back = self.arcs[par].sister as usize; // parent -> x
            self.arcs[par].rcap -= f;
            self.arcs[back].rcap += f;
            let next = self.arcs[par].head as usize;
            if self.arcs[par].rcap <= C::ZERO {
                self.make_orphan(x);
            }
            x = next;
        }
        self.flow += f;
    }

    fn adopt_orphans(&mut self) {
        let mut i = 0;
        while i < self.orphans.len() {
            let p = self.orphans[i];
            i += 1;
            self.stats.orphans += 1;
            if self.nodes[p as usize].tree == TREE_S {
                self.adopt::<true>(p);
            } else {
                self.adopt::<false>(p);
            }
        }
        self.orphans.clear();
    }

    /// Finds a new parent for orphan `p` in its tree (S when `SOURCE`), or frees it.
    #[inline(always)]
    fn adopt<const SOURCE: bool>(&mut self, p: u32) {
        let p = p as usize;
        let own = if SOURCE { TREE_S } else { TREE_T };
        let time = self.time;
        let tr = self.nodes[p].tr;
        if (SOURCE && tr > C::ZERO) || (!SOURCE && tr < C::ZERO) {
            let np = &mut self.nodes[p];
            np.parent = TERMINAL;
            np.ts = time;
            np.dist = 1;
            return;
        }
        let start = self.offsets[p] as usize;
        let end = self.offsets[p + 1] as usize;
        let mut best_arc = NONE;
        let mut best_dist = u32::MAX;
        for a in start..end {
            let arc = self.arcs[a];
            let q = arc.head as usize;
            if self.nodes[q].tree != own {
                continue;
            }
            // q can be p's parent if the tree link q -> p (S) or p -> q (T) has residual.
            let residual = if SOURCE {
                self.arcs[arc.sister as usize].rcap
            } else {
                arc.rcap
            };
            if residual <= C::ZERO {
                continue;
            }
            // Is q rooted at the terminal? Walk up; stop at a node validated this phase.
            let mut d: u32 = 0;
            let mut x = q;
            let valid = loop {
                let nx = &self.nodes[x];
                if nx.ts == time {
                    d += nx.dist;
                    break true;
                }
                let par = nx.parent;
                if par == TERMINAL {
                    d += 1;
                    let nx = &mut self.nodes[x];
                    nx.ts = time;
                    nx.dist = 1;
                    break true;
                }
                if par == ORPHAN {
                    break false;
                }
                d += 1;
                x = self.arcs[par as usize].head as usize;
            };
            if !valid {
                continue;
            }
            if d < best_dist {
                best_dist = d;
                best_arc = a as u32;
            }
            // Record exact distances along the validated path.
            let mut x = q;
            let mut dd = d;
            while self.nodes[x].ts != time {
                let nx = &mut self.nodes[x];
                nx.ts = time;
                nx.dist = dd;
                dd -= 1;
                x = self.arcs[nx.parent as usize].head as usize;
            }
        }
        if best_arc != NONE {
            let np = &mut self.nodes[p];
            np.parent = best_arc;
            np.ts = time;
            np.dist = best_dist + 1;
            return;
        }
        // No parent: p becomes free. Neighbours that could regrow into p become active; its
        // children become orphans.
        for a in start..end {
            let arc = self.arcs[a];
            let q = arc.head as usize;
            if self.nodes[q].tree != own {
                continue;
            }
            let residual = if SOURCE {
                self.arcs[arc.sister as usize].rcap
            } else {
                arc.rcap
            };
            if residual > C::ZERO {
                self.push_active(q as u32);
            }
            if self.nodes[q].parent == arc.sister {
                self.make_orphan(q);
            }
        }
        let np = &mut self.nodes[p];
        np.tree = FREE;
        np.parent = NONE;
    }
}
