//! The BK solver against oracles: brute force over all cuts (n ≤ 14) and petgraph's dinics on
//! thousands of random graphs; degenerate cases; reuse after reset.

use mesa_graphcut::{Capacity, Graph, GraphError};
use petgraph::graph::{DiGraph, NodeIndex};
use petgraph::visit::EdgeRef;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A random instance with integer capacities.
#[derive(Clone, Debug)]
struct Instance {
    n: usize,
    /// (node, source cap, sink cap); a node may appear several times.
    tedges: Vec<(usize, i64, i64)>,
    /// (from, to, cap, rev_cap); may contain self loops and parallel edges.
    edges: Vec<(usize, usize, i64, i64)>,
}

fn random_instance(
    rng: &mut ChaCha8Rng,
    n: usize,
    edge_factor: f64,
    allow_negative_t: bool,
) -> Instance {
    let mut tedges = Vec::new();
    for i in 0..n {
        let k = rng.random_range(0..3);
        for _ in 0..k {
            let lo = if allow_negative_t { -5 } else { 0 };
            let cs = if rng.random_bool(0.3) {
                0
            } else {
                rng.random_range(lo..20)
            };
            let ct = if rng.random_bool(0.3) {
                0
            } else {
                rng.random_range(lo..20)
            };
            tedges.push((i, cs, ct));
        }
    }
    let m = (n as f64 * edge_factor * rng.random_range(0.2..1.0)) as usize;
    let mut edges = Vec::new();
    for _ in 0..m {
        let u = rng.random_range(0..n);
        // Mostly local edges (like grids), some long range.
        let v = if rng.random_bool(0.7) {
            (u + rng.random_range(0..4usize)).min(n - 1)
        } else {
            rng.random_range(0..n)
        };
        let c = if rng.random_bool(0.2) {
            0
        } else {
            rng.random_range(0..15)
        };
        let r = if rng.random_bool(0.4) {
            0
        } else {
            rng.random_range(0..15)
        };
        edges.push((u, v, c, r));
        if rng.random_bool(0.05) {
            edges.push((u, v, c, r)); // parallel duplicate
        }
    }
    Instance { n, tedges, edges }
}

fn build<C: Capacity>(inst: &Instance, graph: &mut Graph<C>, conv: impl Fn(i64) -> C) {
    graph.reset();
    graph.add_nodes(inst.n);
    for &(i, cs, ct) in &inst.tedges {
        graph.add_tedge(i, conv(cs), conv(ct)).unwrap();
    }
    for &(u, v, c, r) in &inst.edges {
        graph.add_edge(u, v, conv(c), conv(r)).unwrap();
    }
}

/// Cut cost with `source[i]` telling the side of each node.
fn cut_cost(inst: &Instance, source: &[bool]) -> i64 {
    let mut cost = 0;
    for &(i, cs, ct) in &inst.tedges {
        cost += if source[i] { ct } else { cs };
    }
    for &(u, v, c, r) in &inst.edges {
        if source[u] && !source[v] {
            cost += c;
        } else if source[v] && !source[u] {
            cost += r;
        }
    }
    cost
}

/// Minimum cut value and the intersection of the sink sets of all minimum cuts.
fn brute_force(inst: &Instance) -> (i64, Vec<bool>) {
    let mut best = i64::MAX;
    let mut sink_always = vec![true; inst.n];
    let mut source = vec![false; inst.n];
    for mask in 0u32..(1 << inst.n) {
        for (i, s) in source.iter_mut().enumerate() {
            *s = mask >> i & 1 == 1;
        }
        let cost = cut_cost(inst, &source);
        if cost < best {
            best = cost;
            sink_always
                .iter_mut()
                .zip(&source)
                .for_each(|(a, &s)| *a = !s);
        } else if cost == best {
            sink_always
                .iter_mut()
                .zip(&source)
                .for_each(|(a, &s)| *a &= !s);
        }
    }
    (best, sink_always)
}

fn sides<C: Capacity>(graph: &Graph<C>) -> Vec<bool> {
    (0..graph.num_nodes())
        .map(|i| graph.is_source_side(i))
        .collect()
}

#[test]
fn brute_force_small_graphs_i64_f64_f32() {
    let mut rng = ChaCha8Rng::seed_from_u64(0xB0B);
    let mut g64 = Graph::<i64>::new();
    let mut gf = Graph::<f64>::new();
    let mut g32 = Graph::<f32>::new();
    let mut gi32 = Graph::<i32>::new();
    for round in 0..300 {
        let n = 1 + round % 14;
        let inst = random_instance(&mut rng, n, 4.0, true);
        let (best, sink_minimal) = brute_force(&inst);
        build(&inst, &mut g64, |v| v);
        assert_eq!(g64.max_flow(), best, "round {round}: {inst:?}");
        let side = sides(&g64);
        assert_eq!(
            cut_cost(&inst, &side),
            best,
            "round {round}: cut is not minimal"
        );
        let sink: Vec<bool> = side.iter().map(|s| !s).collect();
        assert_eq!(
            sink, sink_minimal,
            "round {round}: not the smallest sink set"
        );
        // Integer-valued floats are exact, so they must agree bit for bit.
        build(&inst, &mut gf, |v| v as f64);
        assert_eq!(gf.max_flow(), best as f64, "round {round}");
        assert_eq!(sides(&gf), side, "round {round}");
        build(&inst, &mut g32, |v| v as f32);
        assert_eq!(g32.max_flow(), best as f32, "round {round}");
        assert_eq!(sides(&g32), side, "round {round}");
        build(&inst, &mut gi32, |v| v as i32);
        assert_eq!(gi32.max_flow(), best as i32, "round {round}");
        assert_eq!(sides(&gi32), side, "round {round}");
    }
}

#[test]
fn brute_force_fractional_capacities() {
    // Non-integer floats: flow within rounding of the brute-force minimum, cut minimal.
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let mut graph = Graph::<f64>::new();
    for round in 0..100 {
        let n = 2 + round % 12;
        let inst = random_instance(&mut rng, n, 3.0, false);
        let scale: Vec<f64> = (0..4096).map(|_| rng.random_range(0.5..1.5)).collect();
        graph.reset();
        graph.add_nodes(n);
        let mut k = 0;
        let mut next = || {
            k += 1;
            scale[k % scale.len()]
        };
        let mut tedges = Vec::new();
        for &(i, cs, ct) in &inst.tedges {
            let (a, b) = (cs as f64 * next(), ct as f64 * next());
            tedges.push((i, a, b));
            graph.add_tedge(i, a, b).unwrap();
        }
        let mut edges = Vec::new();
        for &(u, v, c, r) in &inst.edges {
            let (a, b) = (c as f64 * next(), r as f64 * next());
            edges.push((u, v, a, b));
            graph.add_edge(u, v, a, b).unwrap();
        }
        let cost = |source: &[bool]| {
            let mut c = 0.0;
            for &(i, a, b) in &tedges {
                c += if source[i] { b } else { a };
            }
            for &(u, v, a, b) in &edges {
                if source[u] && !source[v] {
                    c += a;
                } else if source[v] && !source[u] {
                    c += b;
                }
            }
            c
        };
        let mut best = f64::INFINITY;
        for mask in 0u32..(1 << n) {
            let source: Vec<bool> = (0..n).map(|i| mask >> i & 1 == 1).collect();
            best = best.min(cost(&source));
        }
        let flow = graph.max_flow();
        let tol = 1e-9 * (1.0 + best.abs());
        assert!(
            (flow - best).abs() <= tol,
            "round {round}: flow {flow} vs {best}"
        );
        assert!((cost(&sides(&graph)) - best).abs() <= tol, "round {round}");
    }
}

/// petgraph's dinics on the same graph (terminals as explicit nodes). Returns the flow and the
/// set of nodes that reach the sink in its final residual graph.
fn dinics_oracle(inst: &Instance) -> (i64, Vec<bool>) {
    let mut g = DiGraph::<(), u64>::new();
    let nodes: Vec<NodeIndex> = (0..inst.n + 2).map(|_| g.add_node(())).collect();
    let (s, t) = (nodes[inst.n], nodes[inst.n + 1]);
    for &(i, cs, ct) in &inst.tedges {
        g.add_edge(s, nodes[i], cs as u64);
        g.add_edge(nodes[i], t, ct as u64);
    }
    for &(u, v, c, r) in &inst.edges {
        if u != v {
            g.add_edge(nodes[u], nodes[v], c as u64);
            g.add_edge(nodes[v], nodes[u], r as u64);
        }
    }
    let (flow, flows) = petgraph::algo::dinics(&g, s, t);
    // Residual arcs x -> y: cap - flow on x->y, flow on y->x. Reverse search from t.
    let mut reaches = vec![false; inst.n + 2];
    reaches[t.index()] = true;
    let mut stack = vec![t];
    while let Some(y) = stack.pop() {
        for e in g.edges_directed(y, petgraph::Direction::Incoming) {
            let x = e.source();
            if !reaches[x.index()] && *e.weight() - flows[e.id().index()] > 0 {
                reaches[x.index()] = true;
                stack.push(x);
            }
        }
        for e in g.edges_directed(y, petgraph::Direction::Outgoing) {
            let x = e.target();
            if !reaches[x.index()] && flows[e.id().index()] > 0 {
                reaches[x.index()] = true;
                stack.push(x);
            }
        }
    }
    reaches.truncate(inst.n);
    (flow as i64, reaches)
}

#[test]
fn matches_petgraph_dinics_on_thousands_of_graphs() {
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let mut graph = Graph::<i64>::new();
    let mut checked = 0;
    for round in 0..3000 {
        let n = match round % 10 {
            0 => rng.random_range(150..=300),
            1..=3 => rng.random_range(30..150),
            _ => rng.random_range(1..30),
        };
        let factor = [1.0, 3.0, 6.0][round % 3];
        let inst = random_instance(&mut rng, n, factor, false);
        let (flow, reaches_sink) = dinics_oracle(&inst);
        build(&inst, &mut graph, |v| v);
        assert_eq!(graph.max_flow(), flow, "round {round} (n = {n})");
        let sink: Vec<bool> = sides(&graph).iter().map(|s| !s).collect();
        assert_eq!(
            sink, reaches_sink,
            "round {round}: sink side is not the residual reach-t set"
        );
        checked += 1;
    }
    assert_eq!(checked, 3000);
}

#[test]
fn grid_graphs_match_dinics() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut graph = Graph::<i64>::new();
    for round in 0..20 {
        let (w, h) = (rng.random_range(2..20), rng.random_range(2..20));
        let n = w * h;
        let mut inst = Instance {
            n,
            tedges: (0..n)
                .map(|i| (i, rng.random_range(0..100), rng.random_range(0..100)))
                .collect(),
            edges: Vec::new(),
        };
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                if x + 1 < w {
                    let c = rng.random_range(0..50);
                    inst.edges.push((i, i + 1, c, c));
                }
                if y + 1 < h {
                    let c = rng.random_range(0..50);
                    inst.edges.push((i, i + w, c, rng.random_range(0..50)));
                }
            }
        }
        let (flow, reaches_sink) = dinics_oracle(&inst);
        build(&inst, &mut graph, |v| v);
        assert_eq!(graph.max_flow(), flow, "round {round}");
        let sink: Vec<bool> = sides(&graph).iter().map(|s| !s).collect();
        assert_eq!(sink, reaches_sink, "round {round}");
    }
}

#[test]
fn degenerate_cases() {
    // Empty graph.
    let mut g = Graph::<i64>::new();
    assert_eq!(g.max_flow(), 0);
    assert_eq!(g.source_side_count(), 0);

    // Nodes without edges: flow is the netted terminal part.
    g.add_nodes(3);
    g.add_tedge(0, 5, 3).unwrap();
    g.add_tedge(1, 2, 0).unwrap();
    g.add_tedge(2, 0, 4).unwrap();
    assert_eq!(g.max_flow(), 3);
    assert_eq!(sides(&g), vec![true, true, false]);

    // Zero capacities everywhere: flow 0, everything free -> source side.
    g.reset();
    g.add_nodes(4);
    for i in 0..4 {
        g.add_tedge(i, 0, 0).unwrap();
    }
    g.add_edge(0, 1, 0, 0).unwrap();
    g.add_edge(2, 3, 0, 0).unwrap();
    assert_eq!(g.max_flow(), 0);
    assert_eq!(g.source_side_count(), 4);

    // Equal terminal capacities cancel: the node is free -> source side, flow = capacity.
    g.reset();
    g.add_nodes(1);
    g.add_tedge(0, 7, 7).unwrap();
    assert_eq!(g.max_flow(), 7);
    assert!(g.is_source_side(0));

    // A chain hanging only off the sink, and one only off the source.
    g.reset();
    g.add_nodes(4);
    g.add_tedge(0, 0, 9).unwrap();
    g.add_edge(1, 0, 4, 0).unwrap();
    g.add_tedge(2, 9, 0).unwrap();
    g.add_edge(2, 3, 4, 0).unwrap();
    assert_eq!(g.max_flow(), 0);
    assert_eq!(sides(&g), vec![false, false, true, true]);

    // Parallel edges add up; self loops are ignored.
    g.reset();
    g.add_nodes(2);
    g.add_tedge(0, 100, 0).unwrap();
    g.add_tedge(1, 0, 100).unwrap();
    g.add_edge(0, 1, 3, 0).unwrap();
    g.add_edge(0, 1, 4, 1).unwrap();
    g.add_edge(0, 0, 50, 50).unwrap();
    g.add_edge(1, 1, 50, 50).unwrap();
    assert_eq!(g.num_edges(), 2);
    assert_eq!(g.max_flow(), 7);
    assert_eq!(sides(&g), vec![true, false]);

    // Reverse capacity only: nothing flows 0 -> 1.
    g.reset();
    g.add_nodes(2);
    g.add_tedge(0, 10, 0).unwrap();
    g.add_tedge(1, 0, 10).unwrap();
    g.add_edge(0, 1, 0, 6).unwrap();
    assert_eq!(g.max_flow(), 0);
    assert_eq!(sides(&g), vec![true, false]);
}

#[test]
fn invalid_input_is_a_typed_error() {
    let mut g = Graph::<f64>::new();
    g.add_nodes(2);
    assert_eq!(
        g.add_edge(0, 2, 1.0, 1.0),
        Err(GraphError::NodeOutOfRange {
            node: 2,
            num_nodes: 2
        })
    );
    assert!(matches!(
        g.add_edge(0, 1, -1.0, 1.0),
        Err(GraphError::InvalidEdgeCapacity { from: 0, to: 1, .. })
    ));
    assert!(matches!(
        g.add_edge(0, 1, 1.0, f64::NAN),
        Err(GraphError::InvalidEdgeCapacity { from: 1, to: 0, .. })
    ));
    assert!(matches!(
        g.add_tedge(1, f64::INFINITY, 0.0),
        Err(GraphError::InvalidTerminalCapacity { node: 1, .. })
    ));
    assert!(g.add_tedge(3, 1.0, 0.0).is_err());
    assert_eq!(g.num_edges(), 0);
}

#[test]
fn max_flow_is_repeatable_and_reset_reuses() {
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let insts: Vec<Instance> = (0..30)
        .map(|k| random_instance(&mut rng, 5 + k * 7, 4.0, true))
        .collect();
    let mut fresh_results = Vec::new();
    for inst in &insts {
        let mut g = Graph::<i64>::new();
        build(inst, &mut g, |v| v);
        let f = g.max_flow();
        // Calling again recomputes from scratch: same answer.
        assert_eq!(g.max_flow(), f);
        fresh_results.push((f, sides(&g)));
    }
    // One graph reused for all, twice over, in a different order.
    let mut g = Graph::<i64>::new();
    for pass in 0..2 {
        for (k, inst) in insts.iter().enumerate().rev() {
            build(inst, &mut g, |v| v);
            let f = g.max_flow();
            assert_eq!(
                (f, sides(&g)),
                fresh_results[k],
                "pass {pass}, instance {k}"
            );
        }
    }
    // Adding edges after a solve invalidates the cut until the next solve.
    build(&insts[3], &mut g, |v| v);
    g.max_flow();
    g.add_edge(0, 1, 1, 1).unwrap();
    assert_eq!(g.source_side_count(), g.num_nodes());
}
