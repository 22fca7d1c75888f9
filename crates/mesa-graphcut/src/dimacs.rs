//! DIMACS max-flow files: `c` comments, one `p max N M` line, `n ID s` / `n ID t` terminal
//! descriptors, `a U V CAP` arcs (1-based node ids, directed arcs, capacity ≥ 0).

use std::io::BufRead;

use crate::capacity::Capacity;
use crate::graph::Graph;

/// Problems found while reading a DIMACS max-flow file. `line` is 1-based.
#[derive(Debug, thiserror::Error)]
pub enum DimacsError {
    /// Reading failed.
    #[error("read error: {0}")]
    Io(#[from] std::io::Error),
    /// The line starts with an unknown descriptor.
    #[error("line {line}: unknown line type {descriptor:?} (expected c, p, n or a)")]
    UnknownLine {
        /// Line number.
        line: usize,
        /// The first token.
        descriptor: String,
    },
    /// A malformed `p` line (or a second one).
    #[error("line {line}: {message}")]
    BadProblemLine {
        /// Line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// An `n` or `a` line before the `p` line.
    #[error("line {line}: descriptor before the `p max N M` line")]
    MissingProblemLine {
        /// Line number.
        line: usize,
    },
    /// A malformed `n` line.
    #[error("line {line}: {message}")]
    BadNodeLine {
        /// Line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A malformed `a` line.
    #[error("line {line}: {message}")]
    BadArcLine {
        /// Line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A node id outside `1..=N`.
    #[error("line {line}: node id {id} outside 1..={num_nodes}")]
    NodeOutOfRange {
        /// Line number.
        line: usize,
        /// The id as written.
        id: i64,
        /// N from the `p` line.
        num_nodes: usize,
    },
    /// The capacity text is not a valid number of the chosen type, or is negative.
    #[error("line {line}: invalid capacity {text:?} (expected a finite number >= 0)")]
    BadCapacity {
        /// Line number.
        line: usize,
        /// The token.
        text: String,
    },
    /// The file ended without something it needs.
    #[error("line {line}: {message}")]
    Incomplete {
        /// Last line number of the file.
        line: usize,
        /// What is missing.
        message: String,
    },
}

impl DimacsError {
    /// The 1-based line the problem was found on (`None` for read errors).
    pub fn line(&self) -> Option<usize> {
        match self {
            DimacsError::Io(_) => None,
            DimacsError::UnknownLine { line, .. }
            | DimacsError::BadProblemLine { line, .. }
            | DimacsError::MissingProblemLine { line }
            | DimacsError::BadNodeLine { line, .. }
            | DimacsError::BadArcLine { line, .. }
            | DimacsError::NodeOutOfRange { line, .. }
            | DimacsError::BadCapacity { line, .. }
            | DimacsError::Incomplete { line, .. } => Some(*line),
        }
    }

    /// `true` when the only problem is a capacity the chosen type cannot hold (e.g. `2.5`
    /// read as an integer): a caller may retry with a float type.
    pub fn is_capacity_error(&self) -> bool {
        matches!(self, DimacsError::BadCapacity { .. })
    }
}

/// One arc of a DIMACS problem (0-based node indices).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DimacsArc<C> {
    /// Tail node.
    pub from: usize,
    /// Head node.
    pub to: usize,
    /// Capacity (≥ 0).
    pub cap: C,
}

/// A parsed DIMACS max-flow problem (0-based node indices).
#[derive(Clone, Debug, PartialEq)]
pub struct DimacsProblem<C> {
    /// N: number of nodes, terminals included.
    pub num_nodes: usize,
    /// The source node.
    pub source: usize,
    /// The sink node.
    pub sink: usize,
    /// All arcs in file order.
    pub arcs: Vec<DimacsArc<C>>,
}

/// The solution of a [`DimacsProblem`].
#[derive(Clone, Debug, PartialEq)]
pub struct DimacsSolution<C> {
    /// Maximum flow value.
    pub flow: C,
    /// Per DIMACS node: on the source side of the minimum cut (BK's rule; the source itself
    /// is `true`, the sink `false`).
    pub source_side: Vec<bool>,
}

impl<C> DimacsSolution<C> {
    /// Number of nodes on the source side, the source included.
    pub fn source_side_count(&self) -> usize {
        self.source_side.iter().filter(|&&s| s).count()
    }
}

fn parse_id(
    token: Option<&str>,
    line: usize,
    num_nodes: usize,
    what: &str,
) -> Result<usize, DimacsError> {
    let token = token.ok_or_else(|| DimacsError::BadArcLine {
        line,
        message: format!("missing {what}"),
    })?;
    let id: i64 = token.parse().map_err(|_| DimacsError::BadArcLine {
        line,
        message: format!("{what} {token:?} is not an integer"),
    })?;
    if id < 1 || id as u64 > num_nodes as u64 {
        return Err(DimacsError::NodeOutOfRange {
            line,
            id,
            num_nodes,
        });
    }
    Ok(id as usize - 1)
}

/// Parses a DIMACS max-flow problem from text.
pub fn parse_str<C: Capacity>(text: &str) -> Result<DimacsProblem<C>, DimacsError> {
    parse(text.as_bytes())
}

/// Parses a DIMACS max-flow problem. Every arc count, id range and capacity is checked; the
/// number of `a` lines must equal M.
pub fn parse<C: Capacity, R: BufRead>(mut reader: R) -> Result<DimacsProblem<C>, DimacsError> {
    let mut header: Option<(usize, usize)> = None;
    let mut source: Option<usize> = None;
    let mut sink: Option<usize> = None;
    let mut arcs = Vec::new();
    let mut text = String::new();
    let mut line = 0usize;
    loop {
        text.clear();
        if reader.read_line(&mut text)? == 0 {
            break;
        }
        line += 1;
        let mut tokens = text.split_ascii_whitespace();
        let Some(descriptor) = tokens.next() else {
            continue;
        };
        match descriptor {
            "c" => continue,
            "p" => {
                if header.is_some() {
                    return Err(DimacsError::BadProblemLine {
                        line,
                        message: "second `p` line".into(),
                    });
                }
                let bad = |message: &str| DimacsError::BadProblemLine {
                    line,
                    message: message.to_string(),
                };
                if tokens.next() != Some("max") {
                    return Err(bad("expected `p max N M`"));
                }
                let n: usize = tokens
                    .next()
                    .and_then(|t| t.parse().ok())
                    .ok_or_else(|| bad("N is missing or not a non-negative integer"))?;
                let m: usize = tokens
                    .next()
                    .and_then(|t| t.parse().ok())
                    .ok_or_else(|| bad("M is missing or not a non-negative integer"))?;
                if tokens.next().is_some() {
                    return Err(bad("extra tokens after `p max N M`"));
                }
                if n < 2 {
                    return Err(bad("N must be at least 2 (source and sink)"));
                }
                if n > (u32::MAX - 4) as usize {
                    return Err(bad("N is too large"));
                }
                arcs.reserve(m.min(1 << 24));
                header = Some((n, m));
            }
            "n" => {
                let (n, _) = header.ok_or(DimacsError::MissingProblemLine { line })?;
                let id = parse_id(tokens.next(), line, n, "node id").map_err(|e| match e {
                    DimacsError::BadArcLine { line, message } => {
                        DimacsError::BadNodeLine { line, message }
                    }
                    other => other,
                })?;
                let slot = match tokens.next() {
                    Some("s") => &mut source,
                    Some("t") => &mut sink,
                    other => {
                        return Err(DimacsError::BadNodeLine {
                            line,
                            message: format!(
                                "expected `s` or `t`, found {:?}",
                                other.unwrap_or("")
                            ),
                        })
                    }
                };
                if slot.is_some() {
                    return Err(DimacsError::BadNodeLine {
                        line,
                        message: "terminal given twice".into(),
                    });
                }
                *slot = Some(id);
                if source.is_some() && source == sink {
                    return Err(DimacsError::BadNodeLine {
                        line,
                        message: "source and sink are the same node".into(),
                    });
                }
                if tokens.next().is_some() {
                    return Err(DimacsError::BadNodeLine {
                        line,
                        message: "extra tokens after `n ID s|t`".into(),
                    });
                }
            }
            "a" => {
                let (n, _) = header.ok_or(DimacsError::MissingProblemLine { line })?;
                let from = parse_id(tokens.next(), line, n, "tail")?;
                let to = parse_id(tokens.next(), line, n, "head")?;
                let cap_text = tokens.next().ok_or_else(|| DimacsError::BadArcLine {
                    line,
                    message: "missing capacity".into(),
                })?;
                let cap = C::parse_decimal(cap_text)
                    .filter(|c| *c >= C::ZERO)
                    .ok_or_else(|| DimacsError::BadCapacity {
                        line,
                        text: cap_text.to_string(),
                    })?;
                if tokens.next().is_some() {
                    return Err(DimacsError::BadArcLine {
                        line,
                        message: "extra tokens after `a U V CAP`".into(),
                    });
                }
                arcs.push(DimacsArc { from, to, cap });
            }
            other => {
                return Err(DimacsError::UnknownLine {
                    line,
                    descriptor: other.to_string(),
                })
            }
        }
    }
    let incomplete = |message: &str| DimacsError::Incomplete {
        line,
        message: message.to_string(),
    };
    let (num_nodes, m) = header.ok_or_else(|| incomplete("no `p max N M` line"))?;
    let source = source.ok_or_else(|| incomplete("no source (`n ID s`)"))?;
    let sink = sink.ok_or_else(|| incomplete("no sink (`n ID t`)"))?;
    if arcs.len() != m {
        return Err(incomplete(&format!(
            "the `p` line declares {m} arcs, the file has {}",
            arcs.len()
        )));
    }
    Ok(DimacsProblem {
        num_nodes,
        source,
        sink,
        arcs,
    })
}

impl<C: Capacity> DimacsProblem<C> {
    /// Solves the problem with the BK solver.
    ///
    /// Arcs out of the source become source terminal edges, arcs into the sink sink terminal
    /// edges, source → sink arcs add their capacity to the flow; arcs into the source, out of
    /// the sink and self loops can carry no flow and are dropped.
    pub fn solve(&self) -> DimacsSolution<C> {
        let mut graph = Graph::<C>::with_capacity(self.num_nodes - 2, self.arcs.len());
        self.solve_with(&mut graph)
    }

    /// Like [`DimacsProblem::solve`], reusing `graph` (reset first).
    pub fn solve_with(&self, graph: &mut Graph<C>) -> DimacsSolution<C> {
        let _span = tracing::info_span!(
            "dimacs_solve",
            nodes = self.num_nodes,
            arcs = self.arcs.len()
        )
        .entered();
        graph.reset();
        // DIMACS node -> graph node (terminals map to NONE).
        let mut index = vec![u32::MAX; self.num_nodes];
        let mut next = 0u32;
        for (v, slot) in index.iter_mut().enumerate() {
            if v != self.source && v != self.sink {
                *slot = next;
                next += 1;
            }
        }
        graph.add_nodes(next as usize);
        let mut direct = C::ZERO;
        // The parser checked every id and capacity, so the graph accepts each term.
        for arc in &self.arcs {
            let (u, v) = (arc.from, arc.to);
            if u == v || v == self.source || u == self.sink {
                continue;
            }
            let _ = match (u == self.source, v == self.sink) {
                (true, true) => {
                    direct += arc.cap;
                    Ok(())
                }
                (true, false) => graph.add_tedge(index[v] as usize, arc.cap, C::ZERO),
                (false, true) => graph.add_tedge(index[u] as usize, C::ZERO, arc.cap),
                (false, false) => {
                    graph.add_edge(index[u] as usize, index[v] as usize, arc.cap, C::ZERO)
                }
            };
        }
        let flow = graph.max_flow() + direct;
        let source_side = (0..self.num_nodes)
            .map(|v| {
                if v == self.source {
                    true
                } else if v == self.sink {
                    false
                } else {
                    graph.is_source_side(index[v] as usize)
                }
            })
            .collect();
        DimacsSolution { flow, source_side }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMALL: &str =
        "c tiny\np max 4 5\nn 1 s\nn 4 t\na 1 2 3\na 1 3 2\na 2 3 1\na 2 4 2\na 3 4 3\n";

    #[test]
    fn parses_and_solves_small() {
        let p: DimacsProblem<i64> = parse_str(SMALL).unwrap();
        assert_eq!((p.num_nodes, p.source, p.sink, p.arcs.len()), (4, 0, 3, 5));
        let s = p.solve();
        assert_eq!(s.flow, 5);
        // Cut {s} | {2,3,t} has capacity 5 and is the only minimum cut... also {s,2,3}|{t}: 5.
        // BK's rule takes the smallest sink set: {t}.
        assert_eq!(s.source_side, vec![true, true, true, false]);
        assert_eq!(s.source_side_count(), 3);
    }

    #[test]
    fn direct_and_ignored_arcs() {
        let text = "p max 3 5\nn 1 s\nn 3 t\na 1 3 7\na 3 2 9\na 2 1 9\na 2 2 4\na 1 2 1\n";
        let s = parse_str::<f64>(text).unwrap().solve();
        // s->t direct 7; s->2 cap 1 but 2 has no way to t.
        assert_eq!(s.flow, 7.0);
        assert_eq!(s.source_side, vec![true, true, false]);
    }

    fn err_line(text: &str) -> (usize, String) {
        let e = parse_str::<i64>(text).unwrap_err();
        (e.line().unwrap(), e.to_string())
    }

    #[test]
    fn malformed_inputs_name_the_line() {
        let cases: &[(&str, usize, &str)] = &[
            ("p max 3 1\nn 1 s\nn 3 t\nx 1 2 3\n", 4, "unknown line type"),
            ("a 1 2 3\n", 1, "before the `p max"),
            ("p min 3 1\n", 1, "expected `p max N M`"),
            ("p max 3\n", 1, "M is missing"),
            ("p max 1 0\n", 1, "at least 2"),
            ("p max 3 0\np max 3 0\n", 2, "second `p` line"),
            ("p max 3 1\nn 1 s\nn 3 t\na 1 4 3\n", 4, "outside 1..=3"),
            ("p max 3 1\nn 1 s\nn 3 t\na 0 2 3\n", 4, "outside 1..=3"),
            ("p max 3 1\nn 1 s\nn 3 t\na 1 2 -3\n", 4, "invalid capacity"),
            (
                "p max 3 1\nn 1 s\nn 3 t\na 1 2 2.5\n",
                4,
                "invalid capacity",
            ),
            ("p max 3 1\nn 1 s\nn 3 t\na 1 2\n", 4, "missing capacity"),
            ("p max 3 1\nn 1 s\nn 3 t\na 1 x 2\n", 4, "not an integer"),
            ("p max 3 1\nn 1 s\nn 3 t\na 1 2 2 9\n", 4, "extra tokens"),
            ("p max 3 1\nn 1 s\nn 1 t\n", 3, "same node"),
            ("p max 3 1\nn 1 s\nn 2 s\n", 3, "twice"),
            ("p max 3 1\nn 1 q\n", 2, "expected `s` or `t`"),
            (
                "p max 3 1\nn 1 s\nn 3 t\n",
                3,
                "declares 1 arcs, the file has 0",
            ),
            ("p max 3 0\nn 3 t\n", 2, "no source"),
            ("c nothing\n", 1, "no `p max N M` line"),
        ];
        for (text, line, needle) in cases {
            let (got_line, msg) = err_line(text);
            assert_eq!(got_line, *line, "{text:?}: {msg}");
            assert!(msg.contains(needle), "{text:?}: {msg}");
        }
    }

    #[test]
    fn float_capacity_is_a_capacity_error_for_integers() {
        let text = "p max 3 1\nn 1 s\nn 3 t\na 1 2 2.5\n";
        assert!(parse_str::<i64>(text).unwrap_err().is_capacity_error());
        assert_eq!(parse_str::<f64>(text).unwrap().arcs[0].cap, 2.5);
    }
}
