//! Builds a small graph from the fuzz input and checks the BK solver against a dense
//! Edmonds–Karp: same flow value, and the BK sink side equals the set of nodes that reach the
//! sink in Edmonds–Karp's final residual graph (the unique smallest minimum-cut sink set).
//!
//! Input layout: byte 0 → node count 1..=16; then 2 bytes per node (source, sink capacity);
//! then 4 bytes per edge (from, to, cap, rev_cap) until the input ends.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mesa_graphcut::Graph;

/// Edmonds–Karp on a dense matrix; `cap[i][j]` residual capacities, terminals `s`, `t`.
/// Returns the flow; `cap` is left as the final residual graph.
fn edmonds_karp(cap: &mut [Vec<i64>], s: usize, t: usize) -> i64 {
    let n = cap.len();
    let mut flow = 0;
    loop {
        let mut pred = vec![usize::MAX; n];
        pred[s] = s;
        let mut queue = std::collections::VecDeque::from([s]);
        while let Some(u) = queue.pop_front() {
            for v in 0..n {
                if pred[v] == usize::MAX && cap[u][v] > 0 {
                    pred[v] = u;
                    queue.push_back(v);
                }
            }
        }
        if pred[t] == usize::MAX {
            return flow;
        }
        let mut f = i64::MAX;
        let mut v = t;
        while v != s {
            f = f.min(cap[pred[v]][v]);
            v = pred[v];
        }
        let mut v = t;
        while v != s {
            cap[pred[v]][v] -= f;
            cap[v][pred[v]] += f;
            v = pred[v];
        }
        flow += f;
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&first, rest)) = data.split_first() else {
        return;
    };
    let n = 1 + (first as usize % 16);
    if rest.len() < 2 * n {
        return;
    }
    let (tbytes, ebytes) = rest.split_at(2 * n);
    let (s, t) = (n, n + 1);
    let mut cap = vec![vec![0i64; n + 2]; n + 2];
    let mut graph = Graph::<i64>::new();
    graph.add_nodes(n);
    for i in 0..n {
        let (cs, ct) = (tbytes[2 * i] as i64 % 32, tbytes[2 * i + 1] as i64 % 32);
        graph.add_tedge(i, cs, ct).unwrap();
        cap[s][i] += cs;
        cap[i][t] += ct;
    }
    for e in ebytes.chunks_exact(4) {
        let (u, v) = (e[0] as usize % n, e[1] as usize % n);
        let (c, r) = (e[2] as i64 % 24, e[3] as i64 % 24);
        graph.add_edge(u, v, c, r).unwrap();
        if u != v {
            cap[u][v] += c;
            cap[v][u] += r;
        }
    }
    let expected = edmonds_karp(&mut cap, s, t);
    assert_eq!(graph.max_flow(), expected);
    // Nodes reaching t in the residual graph.
    let mut reaches = vec![false; n + 2];
    reaches[t] = true;
    let mut stack = vec![t];
    while let Some(y) = stack.pop() {
        for x in 0..n + 2 {
            if !reaches[x] && cap[x][y] > 0 {
                reaches[x] = true;
                stack.push(x);
            }
        }
    }
    for i in 0..n {
        assert_eq!(graph.is_source_side(i), !reaches[i], "node {i}");
    }
});
