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
//! Two additions to the paper's algorithm, neither of which changes the flow or the cut (the
//! cut is read from the final residual graph, the same for every maximum flow):
//! * before the search, every path source → u → v → sink of a single pair arc is saturated
//!   directly while the arcs are laid out (see `layout_arcs`); on the benchmark grids that
//!   settles about half of the augmentations BK would otherwise make one at a time, each with
//!   its adoptions;
//! * adoption stops scanning an orphan's arcs at the first valid parent that hangs right off
//!   the terminal (distance 1 cannot be beaten and the full scan keeps the first minimum, so it
//!   picks the same parent; only the distance records the rest of the scan would have
//!   refreshed are skipped); on the dense MRFs that halves the arcs adoption scans.
//!
//! Storage is flat, struct-of-arrays where it pays, with `u32` indices: arcs in CSR order (all
//! arcs leaving a node contiguous, 16 bytes each for `f64`), each knowing its reverse
//! ("sister") arc; per node a 20-byte search record (parent arc and parent node, queue link,
//! timestamp, distance), a tree label byte and the terminal residual. Edges are buffered as an
//! edge list while the graph is built and laid out in CSR at [`Graph::max_flow`]; no
//! allocation per edge, and [`Graph::reset`] keeps every buffer for the next problem. The
//! solver works on slices borrowed once per solve (`Bk`), so the hot loops index local slices
//! and iterate arc ranges with iterators; no `unsafe`.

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

/// One direction of a pair edge, in CSR order (all arcs leaving a node are contiguous). 16 bytes
/// for `f64`: a smaller arc array is worth more than sparing the sister loads (mirroring the
/// sister's residual in every arc measured slower, the extra memory costs more than it saves).
#[derive(Clone, Copy, Debug)]
struct Arc<C> {
    /// Node the arc points to.
    head: u32,
    /// Index of the reverse arc.
    sister: u32,
    /// Residual capacity of this arc.
    rcap: C,
}

/// Search state of a node (20 bytes, whatever `C`). The tree label (`FREE` / `TREE_S` /
/// `TREE_T`) and the residual terminal capacity live in arrays of their own: the label is read
/// for every arc scanned (one byte per node, so the whole array stays in cache), the terminal
/// residual only at path ends and orphans.
#[derive(Clone, Copy, Debug)]
struct Node {
    /// Arc from this node to its parent, or `TERMINAL` / `ORPHAN` / `NONE`.
    parent: u32,
    /// The parent node (head of `parent`) when `parent` is an arc. Kept beside the arc so that
    /// walking up a tree is one dependent load per step instead of two.
    up: u32,
    /// Next node in the active queue (self for the last one), `NONE` when not queued.
    next_active: u32,
    /// Time at which `dist` was last known to be exact.
    ts: u32,
    /// Distance to the terminal along the tree.
    dist: u32,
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
    nodes: Vec<Node>,
    /// Tree label per node (`FREE`, `TREE_S`, `TREE_T`).
    tree: Vec<u8>,
    /// Residual terminal capacity per node: > 0 towards the source, < 0 towards the sink.
    tr: Vec<C>,
    orphans: Vec<u32>,
    /// Clock value before the first augmentation (0; unit tests start near the wrap-around).
    start_time: u32,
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
            tree: Vec::with_capacity(nodes),
            tr: Vec::with_capacity(nodes),
            orphans: Vec::new(),
            start_time: 0,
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
        // `tr_built` has one entry per node, so this is the range check.
        let num_nodes = self.num_nodes;
        let Some(slot) = self.tr_built.get_mut(node) else {
            return Err(GraphError::NodeOutOfRange { node, num_nodes });
        };
        // One branch for both values (`&`, not `&&`); the error path finds the culprit.
        if !(cap_source.is_valid() & cap_sink.is_valid()) {
            let value = if cap_source.is_valid() {
                cap_sink
            } else {
                cap_source
            };
            return Err(GraphError::InvalidTerminalCapacity {
                node,
                value: value.to_f64(),
            });
        }
        let mut cap_source = cap_source;
        let mut cap_sink = cap_sink;
        let current = *slot;
        if current > C::ZERO {
            cap_source += current;
        } else {
            cap_sink -= current;
        }
        self.netted_flow += cap_source.min_of(cap_sink);
        *slot = cap_source - cap_sink;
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
        // One branch for both values (`&`, not `&&`); the error path finds the culprit.
        let valid = |value: C| value.is_valid() & (value >= C::ZERO);
        if !(valid(cap) & valid(rev_cap)) {
            let (a, b, value) = if valid(cap) {
                (to, from, rev_cap)
            } else {
                (from, to, cap)
            };
            return Err(GraphError::InvalidEdgeCapacity {
                from: a,
                to: b,
                value: value.to_f64(),
            });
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
        !self.solved || self.tree[node] != TREE_T
    }

    /// Number of nodes on the source side (see [`Graph::is_source_side`]).
    pub fn source_side_count(&self) -> usize {
        if !self.solved {
            return self.num_nodes;
        }
        self.tree.iter().filter(|&&t| t != TREE_T).count()
    }

    /// Computes the maximum flow (= minimum cut value, including the netted terminal flow) of
    /// the current graph, from scratch, and returns it. Afterwards [`Graph::is_source_side`]
    /// reports the cut.
    pub fn max_flow(&mut self) -> C {
        let pushed = self.layout_arcs();
        let queue = self.init_trees();
        let _span = tracing::trace_span!("bk_max_flow", nodes = self.num_nodes).entered();
        let mut bk = Bk {
            offsets: &self.offsets,
            arcs: &mut self.arcs,
            nodes: &mut self.nodes,
            tree: &mut self.tree,
            tr: &mut self.tr,
            orphans: &mut self.orphans,
            queue,
            time: self.start_time,
            flow: self.netted_flow + pushed,
            stats: SolveStats::default(),
        };
        bk.run();
        self.flow = bk.flow;
        self.stats = bk.stats;
        self.solved = true;
        self.flow
    }

    /// Lays the edge list out in CSR order with sister links, and on the way saturates every
    /// path source → u → v → sink made of one pair arc (returns the flow pushed so).
    ///
    /// Kolmogorov's BK finds those paths one by one, each with a tree growth, an augmentation
    /// and usually an orphan adoption; here each edge settles them with a few branch-free
    /// min/max while its arcs are written anyway. Any augmenting path keeps the final flow
    /// maximal, and the minimum cut is read from the final residual graph (the sink side is
    /// the set of nodes that reach the sink, the same for every maximum flow), so neither the
    /// flow nor the cut depends on this.
    fn layout_arcs(&mut self) -> C {
        let n = self.num_nodes;
        self.tr.clear();
        self.tr.extend_from_slice(&self.tr_built);
        let offsets = &mut self.offsets;
        offsets.clear();
        offsets.resize(n + 1, 0);
        // Degree counts, shifted by two: offsets[i + 2] = degree of node i (the count of the
        // last node is not needed, its arcs end at the total).
        {
            let counts = &mut offsets[..];
            for e in &self.edges {
                if let Some(c) = counts.get_mut(e.tail as usize + 2) {
                    *c += 1;
                }
                if let Some(c) = counts.get_mut(e.head as usize + 2) {
                    *c += 1;
                }
            }
        }
        // Prefix sums: offsets[i + 1] = start of node i. The scatter below uses offsets[i + 1]
        // as node i's insertion cursor, so it ends as the end of node i = start of node i + 1.
        let mut running = 0u32;
        for o in offsets.iter_mut() {
            running += *o;
            *o = running;
        }
        let total = 2 * self.edges.len();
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
        let cursors = &mut offsets[1..];
        let arcs = &mut self.arcs[..];
        let tr = &mut self.tr[..];
        let mut pushed = C::ZERO;
        for e in &self.edges {
            let (u, v) = (e.tail as usize, e.head as usize);
            let (mut tu, mut tv) = (tr[u], tr[v]);
            let (mut cap, mut rev) = (e.cap, e.rev_cap);
            // source -> u -> v -> sink, then source -> v -> u -> sink (at most one is > 0:
            // each needs the two terminal residuals of opposite signs).
            let f = positive_part(tu.min_of(cap).min_of(-tv));
            tu -= f;
            tv += f;
            cap -= f;
            rev += f;
            let g = positive_part(tv.min_of(rev).min_of(-tu));
            tv -= g;
            tu += g;
            rev -= g;
            cap += g;
            tr[u] = tu;
            tr[v] = tv;
            pushed += f + g;
            let a = cursors[u];
            cursors[u] = a + 1;
            let b = cursors[v];
            cursors[v] = b + 1;
            arcs[a as usize] = Arc {
                head: e.head,
                sister: b,
                rcap: cap,
            };
            arcs[b as usize] = Arc {
                head: e.tail,
                sister: a,
                rcap: rev,
            };
        }
        debug_assert_eq!(offsets[n] as usize, total);
        pushed
    }

    /// Puts every node with a terminal residual into its tree and links them, in node order,
    /// into the active queue; returns the queue.
    fn init_trees(&mut self) -> Queue {
        self.orphans.clear();
        self.tree.clear();
        self.tree.extend(self.tr.iter().map(|&tr| {
            if tr > C::ZERO {
                TREE_S
            } else if tr < C::ZERO {
                TREE_T
            } else {
                FREE
            }
        }));
        let mut queue = Queue {
            first: NONE,
            last: NONE,
        };
        self.nodes.clear();
        self.nodes.extend(self.tree.iter().map(|&tree| Node {
            parent: if tree == FREE { NONE } else { TERMINAL },
            up: NONE,
            next_active: NONE,
            ts: 0,
            dist: u32::from(tree != FREE),
        }));
        let nodes = &mut self.nodes[..];
        for (p, _) in self.tree.iter().enumerate().filter(|(_, &t)| t != FREE) {
            let p = p as u32;
            if queue.last == NONE {
                queue.first = p;
            } else {
                nodes[queue.last as usize].next_active = p;
            }
            queue.last = p;
        }
        if queue.last != NONE {
            nodes[queue.last as usize].next_active = queue.last;
        }
        queue
    }
}

/// `max(x, 0)`, branch-free for floats and integers alike.
#[inline(always)]
fn positive_part<C: Capacity>(x: C) -> C {
    if x > C::ZERO {
        x
    } else {
        C::ZERO
    }
}

/// The solver proper: the graph's solve state borrowed as plain slices, so that the hot loops
/// index local slices (no reloads of the `Vec` headers through `&mut self`) and keep the queue
/// ends, clock and counters in registers.
struct Bk<'a, C: Capacity> {
    offsets: &'a [u32],
    arcs: &'a mut [Arc<C>],
    nodes: &'a mut [Node],
    tree: &'a mut [u8],
    tr: &'a mut [C],
    orphans: &'a mut Vec<u32>,
    queue: Queue,
    time: u32,
    flow: C,
    stats: SolveStats,
}

/// The FIFO of active nodes, linked through `Node::next_active`.
struct Queue {
    first: u32,
    last: u32,
}

impl Queue {
    /// Appends `p` unless it is already queued.
    #[inline(always)]
    fn push(&mut self, nodes: &mut [Node], p: u32) {
        let node = &mut nodes[p as usize];
        if node.next_active != NONE {
            return;
        }
        node.next_active = p;
        if self.last == NONE {
            self.first = p;
        } else {
            nodes[self.last as usize].next_active = p;
        }
        self.last = p;
    }

    /// Takes the next active node that still belongs to a tree.
    #[inline(always)]
    fn pop(&mut self, nodes: &mut [Node], tree: &[u8]) -> Option<u32> {
        loop {
            let p = self.first;
            if p == NONE {
                return None;
            }
            let node = &mut nodes[p as usize];
            let next = node.next_active;
            node.next_active = NONE;
            if next == p {
                self.first = NONE;
                self.last = NONE;
            } else {
                self.first = next;
            }
            if tree[p as usize] != FREE {
                return Some(p);
            }
        }
    }
}

impl<C: Capacity> Bk<'_, C> {
    fn run(&mut self) {
        // The node that found the last path stays current and resumes its arc scan where it
        // stopped: arcs before that point were handled, and any neighbour that has been freed
        // since pushed this node back into the queue (adoption activates such neighbours).
        let mut current = NONE;
        let mut resume_at = 0usize;
        loop {
            let (p, start) = if current != NONE && self.tree[current as usize] != FREE {
                (current, resume_at)
            } else {
                match self.queue.pop(self.nodes, self.tree) {
                    Some(p) => (p, self.offsets[p as usize] as usize),
                    None => break,
                }
            };
            current = NONE;
            self.stats.growths += 1;
            let bridge = if self.tree[p as usize] == TREE_S {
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
                // The distances go too: the growth heuristic moves q under p only when
                // `ts(q) <= ts(p)` and `dist(q) > dist(p)`, which cannot make a cycle as long as
                // along every tree path `ts` never decreases towards the root and, where it is
                // equal, `dist` never increases. Equal timestamps over stale distances would
                // break that (a node could be hung below its own descendant); equal distances
                // keep it.
                for node in self.nodes.iter_mut() {
                    node.ts = 0;
                    node.dist = 0;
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
        let Node {
            ts: p_ts,
            dist: p_dist,
            ..
        } = self.nodes[p as usize];
        for (a, arc) in (start..end).zip(&self.arcs[start..end]) {
            // Residual of the tree link p -> q (S) or q -> p (T).
            let residual = if SOURCE {
                arc.rcap
            } else {
                self.arcs[arc.sister as usize].rcap
            };
            if residual <= C::ZERO {
                continue;
            }
            let q = arc.head as usize;
            let tree = self.tree[q];
            if tree == FREE {
                self.tree[q] = own;
                let nq = &mut self.nodes[q];
                nq.parent = arc.sister;
                nq.up = p;
                nq.ts = p_ts;
                nq.dist = p_dist + 1;
                self.queue.push(self.nodes, q as u32);
            } else if tree == other {
                return Some((if SOURCE { a as u32 } else { arc.sister }, a));
            } else {
                let nq = &mut self.nodes[q];
                if nq.ts <= p_ts && nq.dist > p_dist {
                    // Distance heuristic: p is a shorter (and no staler) route for q.
                    nq.parent = arc.sister;
                    nq.up = p;
                    nq.ts = p_ts;
                    nq.dist = p_dist + 1;
                }
            }
        }
        None
    }

    /// Pushes the bottleneck flow along source → … → tail(bridge) → head(bridge) → … → sink.
    fn augment(&mut self, bridge: u32) {
        let arcs = &mut *self.arcs;
        let nodes = &mut *self.nodes;
        let tr = &mut *self.tr;
        let bridge = bridge as usize;
        let Arc {
            head: t_end,
            sister,
            rcap: mut f,
            ..
        } = arcs[bridge];
        let sister = sister as usize;
        let s_end = arcs[sister].head as usize;
        let t_end = t_end as usize;

        // Bottleneck. Each node's parent arc leads up the tree; the link that carries the flow
        // is parent -> x on the S side (the parent arc's sister) and x -> parent on the T side.
        // The next node comes from `up`, so the arc loads stay off the dependency chain.
        let mut x = s_end;
        loop {
            let par = nodes[x].parent;
            if par == TERMINAL {
                f = f.min_of(tr[x]);
                break;
            }
            f = f.min_of(arcs[arcs[par as usize].sister as usize].rcap);
            x = nodes[x].up as usize;
        }
        x = t_end;
        loop {
            let par = nodes[x].parent;
            if par == TERMINAL {
                f = f.min_of(-tr[x]);
                break;
            }
            f = f.min_of(arcs[par as usize].rcap);
            x = nodes[x].up as usize;
        }

        // Push.
        arcs[bridge].rcap -= f;
        arcs[sister].rcap += f;
        x = s_end;
        loop {
            let par = nodes[x].parent;
            if par == TERMINAL {
                tr[x] -= f;
                if tr[x] <= C::ZERO {
                    nodes[x].parent = ORPHAN;
                    self.orphans.push(x as u32);
                }
                break;
            }
            let up = &mut arcs[par as usize]; // x -> parent
            up.rcap += f;
            let down = &mut arcs[up.sister as usize]; // parent -> x
            down.rcap -= f;
            if down.rcap <= C::ZERO {
                nodes[x].parent = ORPHAN;
                self.orphans.push(x as u32);
            }
            x = nodes[x].up as usize;
        }
        x = t_end;
        loop {
            let par = nodes[x].parent;
            if par == TERMINAL {
                tr[x] += f;
                if tr[x] >= C::ZERO {
                    nodes[x].parent = ORPHAN;
                    self.orphans.push(x as u32);
                }
                break;
            }
            let up = &mut arcs[par as usize]; // x -> parent
            up.rcap -= f;
            let (back, left) = (up.sister as usize, up.rcap);
            arcs[back].rcap += f; // parent -> x
            if left <= C::ZERO {
                nodes[x].parent = ORPHAN;
                self.orphans.push(x as u32);
            }
            x = nodes[x].up as usize;
        }
        self.flow += f;
    }

    fn adopt_orphans(&mut self) {
        let mut i = 0;
        while let Some(&p) = self.orphans.get(i) {
            i += 1;
            if self.tree[p as usize] == TREE_S {
                self.adopt::<true>(p);
            } else {
                self.adopt::<false>(p);
            }
        }
        self.stats.orphans += i as u64;
        self.orphans.clear();
    }

    /// Finds a new parent for orphan `p` in its tree (S when `SOURCE`), or frees it.
    #[inline(always)]
    fn adopt<const SOURCE: bool>(&mut self, p: u32) {
        let p = p as usize;
        let own = if SOURCE { TREE_S } else { TREE_T };
        let time = self.time;
        let tr = self.tr[p];
        if (SOURCE && tr > C::ZERO) || (!SOURCE && tr < C::ZERO) {
            self.nodes[p] = Node {
                parent: TERMINAL,
                ts: time,
                dist: 1,
                ..self.nodes[p]
            };
            return;
        }
        let start = self.offsets[p] as usize;
        let end = self.offsets[p + 1] as usize;
        let arcs = &self.arcs[start..end];
        let all_arcs = &*self.arcs;
        let nodes = &mut *self.nodes;
        let trees = &*self.tree;
        let mut best_arc = NONE;
        let mut best_dist = u32::MAX;
        let mut best_up = NONE;
        for (a, arc) in (start..end).zip(arcs) {
            let q = arc.head as usize;
            if trees[q] != own {
                continue;
            }
            // q can be p's parent if the tree link q -> p (S) or p -> q (T) has residual.
            let residual = if SOURCE {
                all_arcs[arc.sister as usize].rcap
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
                let nx = &mut nodes[x];
                if nx.ts == time {
                    d += nx.dist;
                    break true;
                }
                let par = nx.parent;
                if par == TERMINAL {
                    d += 1;
                    nx.ts = time;
                    nx.dist = 1;
                    break true;
                }
                if par == ORPHAN {
                    break false;
                }
                d += 1;
                x = nx.up as usize;
            };
            if !valid {
                continue;
            }
            if d < best_dist {
                best_dist = d;
                best_arc = a as u32;
                best_up = q as u32;
            }
            // Record exact distances along the validated path.
            let mut x = q;
            let mut dd = d;
            loop {
                let nx = &mut nodes[x];
                if nx.ts == time {
                    break;
                }
                nx.ts = time;
                nx.dist = dd;
                dd -= 1;
                x = nx.up as usize;
            }
            if best_dist == 1 {
                // A neighbour hanging right off the terminal: no candidate can be closer, and
                // the first one found is the one the full scan would keep (ties keep the first).
                break;
            }
        }
        if best_arc != NONE {
            let np = &mut nodes[p];
            np.parent = best_arc;
            np.up = best_up;
            np.ts = time;
            np.dist = best_dist + 1;
            return;
        }
        // No parent: p becomes free. Neighbours that could regrow into p become active; its
        // children become orphans.
        for arc in &self.arcs[start..end] {
            let q = arc.head as usize;
            if self.tree[q] != own {
                continue;
            }
            let residual = if SOURCE {
                self.arcs[arc.sister as usize].rcap
            } else {
                arc.rcap
            };
            if residual > C::ZERO {
                self.queue.push(self.nodes, q as u32);
            }
            let nq = &mut self.nodes[q];
            if nq.parent == arc.sister {
                nq.parent = ORPHAN;
                self.orphans.push(q as u32);
            }
        }
        self.tree[p] = FREE;
        self.nodes[p].parent = NONE;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::instances::SplitMix64;

    /// A random graph with integer capacities: terminal edges (some repeated, some netting to
    /// zero), mostly local pair edges plus long-range ones, parallel edges, self loops and
    /// zero capacities.
    fn random_graph(rng: &mut SplitMix64, n: usize, edge_factor: u64) -> Graph<i64> {
        let mut g = Graph::new();
        g.add_nodes(n);
        for i in 0..n {
            for _ in 0..rng.below(3) {
                let cs = rng.below(25) as i64 - 5;
                let ct = rng.below(25) as i64 - 5;
                g.add_tedge(i, cs, ct).unwrap();
            }
        }
        for _ in 0..n as u64 * edge_factor {
            let u = rng.below(n as u64) as usize;
            let v = if rng.below(10) < 7 {
                (u + rng.below(4) as usize).min(n - 1)
            } else {
                rng.below(n as u64) as usize
            };
            let c = if rng.below(5) == 0 {
                0
            } else {
                rng.below(15) as i64
            };
            let r = if rng.below(3) == 0 {
                0
            } else {
                rng.below(15) as i64
            };
            g.add_edge(u, v, c, r).unwrap();
            if rng.below(20) == 0 {
                g.add_edge(u, v, c, r).unwrap();
            }
        }
        g
    }

    /// Checks, after a solve, that the residual state is a valid maximum flow in BK's final
    /// form: capacities and flow conserved, terminal residuals never changed sign, the trees
    /// are consistent (parent arc, parent node, tree links with residual), and the search is
    /// finished (no residual arc leaves S or enters T, terminal residuals sit in their trees).
    fn check_final_state(g: &Graph<i64>) {
        assert!(g.solved);
        let n = g.num_nodes;
        // Original capacity of each CSR arc, rebuilt from the edge list in layout order.
        let mut cap0 = vec![0i64; g.arcs.len()];
        let mut cursor: Vec<u32> = g.offsets[..n].to_vec();
        for e in &g.edges {
            let a = cursor[e.tail as usize];
            cursor[e.tail as usize] += 1;
            let b = cursor[e.head as usize];
            cursor[e.head as usize] += 1;
            assert_eq!(g.arcs[a as usize].sister, b);
            assert_eq!(g.arcs[b as usize].sister, a);
            assert_eq!(g.arcs[a as usize].head, e.head);
            assert_eq!(g.arcs[b as usize].head, e.tail);
            cap0[a as usize] = e.cap;
            cap0[b as usize] = e.rev_cap;
        }
        for (a, arc) in g.arcs.iter().enumerate() {
            let s = arc.sister as usize;
            assert!(arc.rcap >= 0, "arc {a}: negative residual");
            assert_eq!(arc.rcap + g.arcs[s].rcap, cap0[a] + cap0[s], "arc {a}");
        }
        let mut pushed = 0;
        for i in 0..n {
            let (built, tr) = (g.tr_built[i], g.tr[i]);
            assert!(
                built.signum() * tr >= 0,
                "node {i}: terminal residual changed sign"
            );
            assert!(tr.abs() <= built.abs(), "node {i}: terminal residual grew");
            let range = g.offsets[i] as usize..g.offsets[i + 1] as usize;
            let out: i64 = range.clone().map(|a| cap0[a] - g.arcs[a].rcap).sum();
            assert_eq!(built - tr, out, "node {i}: flow not conserved");
            if built > 0 {
                pushed += built - tr;
            }
            let tree = g.tree[i];
            if tr > 0 {
                assert_eq!(tree, TREE_S, "node {i}: source residual outside S");
            } else if tr < 0 {
                assert_eq!(tree, TREE_T, "node {i}: sink residual outside T");
            }
            let node = g.nodes[i];
            if tree == FREE {
                assert_eq!(node.parent, NONE, "node {i}");
                continue;
            }
            assert!(node.parent != NONE && node.parent != ORPHAN, "node {i}");
            if node.parent == TERMINAL {
                assert!(if tree == TREE_S { tr > 0 } else { tr < 0 }, "node {i}");
            } else {
                let pa = node.parent as usize;
                assert!(range.contains(&pa), "node {i}: parent arc not its own");
                let arc = g.arcs[pa];
                assert_eq!(arc.head, node.up, "node {i}: parent node");
                assert_eq!(
                    g.tree[arc.head as usize], tree,
                    "node {i}: parent in another tree"
                );
                let link = if tree == TREE_S {
                    g.arcs[arc.sister as usize].rcap
                } else {
                    arc.rcap
                };
                assert!(link > 0, "node {i}: saturated tree link");
            }
            for a in range {
                let arc = g.arcs[a];
                let q = arc.head as usize;
                if tree == TREE_S && arc.rcap > 0 {
                    assert_eq!(g.tree[q], TREE_S, "residual arc {i} -> {q} leaves S");
                }
                if tree == TREE_T && g.arcs[arc.sister as usize].rcap > 0 {
                    assert_eq!(g.tree[q], TREE_T, "residual arc {q} -> {i} enters T");
                }
            }
        }
        assert_eq!(g.flow, g.netted_flow + pushed, "flow value");
    }

    fn sides<C: Capacity>(g: &Graph<C>) -> Vec<bool> {
        (0..g.num_nodes()).map(|i| g.is_source_side(i)).collect()
    }

    /// The same graph with another capacity type (values are small integers: exact in all).
    fn convert<C: Capacity>(g: &Graph<i64>, conv: impl Fn(i64) -> C) -> Graph<C> {
        let mut h = Graph::new();
        h.add_nodes(g.num_nodes);
        for (i, &tr) in g.tr_built.iter().enumerate() {
            h.add_tedge(i, conv(tr.max(0)), conv((-tr).max(0))).unwrap();
        }
        for e in &g.edges {
            let (u, v) = (e.tail as usize, e.head as usize);
            h.add_edge(u, v, conv(e.cap), conv(e.rev_cap)).unwrap();
        }
        h.netted_flow = conv(g.netted_flow);
        h
    }

    #[test]
    fn final_state_is_a_valid_finished_search() {
        let mut rng = SplitMix64::new(31);
        for round in 0..400 {
            let n = 1 + rng.below(if round % 10 == 0 { 400 } else { 40 }) as usize;
            let mut g = random_graph(&mut rng, n, 1 + round % 5);
            let flow = g.max_flow();
            check_final_state(&g);
            // A second solve starts from scratch and lands on the same flow and cut.
            let side = sides(&g);
            assert_eq!(g.max_flow(), flow, "round {round}");
            assert_eq!(sides(&g), side, "round {round}");
            check_final_state(&g);
            // Every capacity type takes the same path to the same flow and cut.
            let mut h = convert(&g, |v| v as f64);
            assert_eq!(h.max_flow(), flow as f64, "round {round}, f64");
            assert_eq!(
                (sides(&h), h.stats()),
                (side.clone(), g.stats()),
                "round {round}"
            );
            let mut h = convert(&g, |v| v as f32);
            assert_eq!(h.max_flow(), flow as f32, "round {round}, f32");
            assert_eq!(
                (sides(&h), h.stats()),
                (side.clone(), g.stats()),
                "round {round}"
            );
            let mut h = convert(&g, |v| v as i32);
            assert_eq!(h.max_flow(), flow as i32, "round {round}, i32");
            assert_eq!((sides(&h), h.stats()), (side, g.stats()), "round {round}");
        }
    }

    #[test]
    fn timestamp_wrap_around_changes_nothing() {
        let mut rng = SplitMix64::new(77);
        let mut wrapped = 0;
        for round in 0..60 {
            let n = 20 + rng.below(300) as usize;
            let mut g = random_graph(&mut rng, n, 2 + round % 4);
            let flow = g.max_flow();
            let side = sides(&g);
            let phases = g.stats().augmentations;
            // Start the clock so that it wraps at the first, a middle or the last phase.
            for before_wrap in [0, phases / 2, phases.saturating_sub(1)] {
                g.start_time = u32::MAX - before_wrap as u32;
                assert_eq!(
                    g.max_flow(),
                    flow,
                    "round {round}, wrap after {before_wrap}"
                );
                assert_eq!(sides(&g), side, "round {round}, wrap after {before_wrap}");
                check_final_state(&g);
                wrapped += usize::from(phases > before_wrap);
            }
            g.start_time = 0;
        }
        assert!(
            wrapped > 100,
            "the wrap-around was hardly exercised ({wrapped})"
        );
    }

    #[test]
    fn direct_paths_are_saturated_before_the_search() {
        // 0 (source 5) -> 1 (sink 3) over an arc of capacity 4; 2 (source 6) <- 3 (sink 2)
        // only through the reverse capacity; nothing is left for the search.
        let mut g = Graph::<i64>::new();
        g.add_nodes(4);
        g.add_tedge(0, 5, 0).unwrap();
        g.add_tedge(1, 0, 3).unwrap();
        g.add_tedge(2, 6, 0).unwrap();
        g.add_tedge(3, 0, 2).unwrap();
        g.add_edge(0, 1, 4, 0).unwrap();
        g.add_edge(3, 2, 0, 9).unwrap();
        assert_eq!(g.max_flow(), 5);
        assert_eq!(g.stats().augmentations, 0);
        check_final_state(&g);
        // Both sink residuals are used up, so no node reaches the sink: all on the source side.
        assert_eq!(sides(&g), vec![true; 4]);
        // A chain needs the search: 0 (source 4) -> 1 -> 2 (sink 4).
        g.reset();
        g.add_nodes(3);
        g.add_tedge(0, 4, 0).unwrap();
        g.add_tedge(2, 0, 4).unwrap();
        g.add_edge(0, 1, 3, 0).unwrap();
        g.add_edge(1, 2, 5, 0).unwrap();
        assert_eq!(g.max_flow(), 3);
        assert_eq!(g.stats().augmentations, 1);
        check_final_state(&g);
        // 1 -> 2 -> sink keeps residual (2 and 1): node 1 reaches the sink.
        assert_eq!(sides(&g), vec![true, false, false]);
    }
}
