//! Binary pairwise MRF with Potts interactions, minimised exactly by one s-t cut.
//!
//! Energy: `E(x) = Σ_i U_i(x_i) + Σ_(i,j) w_ij · [x_i ≠ x_j]`, `x_i ∈ {0, 1}`, `w_ij ≥ 0`.
//!
//! Construction: node i gets terminal edges source → i with capacity `U_i(0)` and i → sink with
//! capacity `U_i(1)`; each Potts term becomes a pair edge with capacity `w_ij` both ways. A node
//! on the **source side** of the cut pays its sink edge, so it takes **label 1**; a node on the
//! sink side pays its source edge and takes label 0. The solver nets the two terminal edges
//! (subtracts `min(U_i(0), U_i(1))` from both, a constant), which is the standard
//! reparameterisation that makes unaries of any sign work.
//!
//! Ties: the cut is read with BK's rule (sink side iff the node reaches the sink in the final
//! residual graph), so the returned labelling is the minimum-energy labelling with the
//! **largest set of label-1 nodes**: it contains the label-1 set of every other minimiser. In
//! particular a node with `U_i(0) == U_i(1)` and no deciding neighbours takes label 1.

use crate::capacity::Capacity;
use crate::graph::Graph;

/// Errors raised while building a [`BinaryMrf`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MrfError {
    /// A node index is not smaller than the number of nodes.
    #[error("node {node} is out of range (the MRF has {num_nodes} nodes)")]
    NodeOutOfRange {
        /// The offending index.
        node: usize,
        /// Number of nodes.
        num_nodes: usize,
    },
    /// A unary cost is NaN or infinite.
    #[error("unary cost of node {node} for label {label} is {value}, not a finite number")]
    InvalidUnary {
        /// The node.
        node: usize,
        /// The label (0 or 1).
        label: u8,
        /// The value (converted to f64).
        value: f64,
    },
    /// A Potts weight is negative, NaN or infinite.
    #[error("Potts weight of pair ({i}, {j}) is {value}; it must be finite and >= 0")]
    InvalidWeight {
        /// First node.
        i: usize,
        /// Second node.
        j: usize,
        /// The value (converted to f64).
        value: f64,
    },
    /// More Potts terms than 32-bit arc indices can address.
    #[error("too many Potts terms for 32-bit arc indices")]
    TooManyPairs,
}

/// A minimum-energy labelling.
#[derive(Clone, Debug, PartialEq)]
pub struct MrfSolution<C> {
    /// `labels[i]` is `x_i` (`true` = label 1 = source side of the cut).
    pub labels: Vec<bool>,
    /// `E(labels)`, evaluated term by term.
    pub energy: C,
}

/// A binary Potts MRF; reusable through [`BinaryMrf::reset`] without reallocating.
///
/// ```
/// use mesa_graphcut::BinaryMrf;
/// let mut mrf = BinaryMrf::<f64>::new(2);
/// mrf.set_unary(0, 0.0, 1.0).unwrap(); // node 0 prefers label 0
/// mrf.set_unary(1, 0.4, 0.0).unwrap(); // node 1 prefers label 1, weakly
/// mrf.add_potts(0, 1, 0.5).unwrap();   // disagreeing costs 0.5 > 0.4
/// let sol = mrf.solve();
/// assert_eq!(sol.labels, vec![false, false]);
/// assert_eq!(sol.energy, 0.4);
/// ```
#[derive(Clone, Debug)]
pub struct BinaryMrf<C: Capacity> {
    unary: Vec<[C; 2]>,
    pairs: Vec<(u32, u32, C)>,
    graph: Graph<C>,
}

impl<C: Capacity> BinaryMrf<C> {
    /// An MRF over `num_nodes` nodes with zero unaries and no pairs.
    pub fn new(num_nodes: usize) -> Self {
        Self::with_capacity(num_nodes, 0)
    }

    /// Like [`BinaryMrf::new`], with room for `pairs` Potts terms.
    pub fn with_capacity(num_nodes: usize, pairs: usize) -> Self {
        BinaryMrf {
            unary: vec![[C::ZERO; 2]; num_nodes],
            pairs: Vec::with_capacity(pairs),
            graph: Graph::with_capacity(num_nodes, pairs),
        }
    }

    /// Clears all terms and sets the node count, keeping allocations.
    pub fn reset(&mut self, num_nodes: usize) {
        self.unary.clear();
        self.unary.resize(num_nodes, [C::ZERO; 2]);
        self.pairs.clear();
    }

    /// Number of nodes.
    pub fn num_nodes(&self) -> usize {
        self.unary.len()
    }

    /// Number of Potts terms stored (self pairs and zero weights are dropped).
    pub fn num_pairs(&self) -> usize {
        self.pairs.len()
    }

    fn check_node(&self, node: usize) -> Result<(), MrfError> {
        if node >= self.unary.len() {
            Err(MrfError::NodeOutOfRange {
                node,
                num_nodes: self.unary.len(),
            })
        } else {
            Ok(())
        }
    }

    /// Sets the unary costs `U_node(0) = cost0`, `U_node(1) = cost1` (any sign, finite).
    pub fn set_unary(&mut self, node: usize, cost0: C, cost1: C) -> Result<(), MrfError> {
        self.check_node(node)?;
        for (label, value) in [(0u8, cost0), (1u8, cost1)] {
            if !value.is_valid() {
                return Err(MrfError::InvalidUnary {
                    node,
                    label,
                    value: value.to_f64(),
                });
            }
        }
        self.unary[node] = [cost0, cost1];
        Ok(())
    }

    /// Adds the Potts term `weight · [x_i ≠ x_j]` (`weight` finite and ≥ 0). Repeated pairs add
    /// up; a self pair (`i == j`) and a zero weight are constant zero and dropped.
    pub fn add_potts(&mut self, i: usize, j: usize, weight: C) -> Result<(), MrfError> {
        self.check_node(i)?;
        self.check_node(j)?;
        if !(weight.is_valid() && weight >= C::ZERO) {
            return Err(MrfError::InvalidWeight {
                i,
                j,
                value: weight.to_f64(),
            });
        }
        if i != j && weight > C::ZERO {
            // Each pair becomes two arcs with 32-bit indices.
            if self.pairs.len() >= (u32::MAX / 2 - 2) as usize {
                return Err(MrfError::TooManyPairs);
            }
            self.pairs.push((i as u32, j as u32, weight));
        }
        Ok(())
    }

    /// `E(labels)`; `labels.len()` must equal the node count.
    ///
    /// # Panics
    /// If `labels` is shorter than the node count.
    pub fn energy(&self, labels: &[bool]) -> C {
        let mut e = C::ZERO;
        for (u, &x) in self.unary.iter().zip(labels) {
            e += u[x as usize];
        }
        for &(i, j, w) in &self.pairs {
            if labels[i as usize] != labels[j as usize] {
                e += w;
            }
        }
        e
    }

    /// The minimum-energy labelling (ties: largest label-1 set, see the module docs).
    pub fn solve(&mut self) -> MrfSolution<C> {
        let mut labels = Vec::with_capacity(self.unary.len());
        let energy = self.solve_into(&mut labels);
        MrfSolution { labels, energy }
    }

    /// Like [`BinaryMrf::solve`], writing the labels into `labels` (cleared first); returns the
    /// energy.
    pub fn solve_into(&mut self, labels: &mut Vec<bool>) -> C {
        let _span = tracing::trace_span!("binary_mrf_solve", nodes = self.unary.len()).entered();
        let graph = &mut self.graph;
        graph.reset();
        graph.add_nodes(self.unary.len());
        // All values were validated on insertion and all indices are in range, so the graph
        // accepts every term; errors cannot occur here.
        for (i, u) in self.unary.iter().enumerate() {
            let _ = graph.add_tedge(i, u[0], u[1]);
        }
        // Pairs were validated by `add_potts` (in range, finite, > 0, i != j).
        graph.reserve_edges(self.pairs.len());
        for &(i, j, w) in &self.pairs {
            graph.push_validated_edge(i, j, w, w);
        }
        graph.max_flow();
        labels.clear();
        labels.extend((0..self.unary.len()).map(|i| graph.is_source_side(i)));
        self.energy(labels)
    }

    /// The flow of the last solve (equals the minimum energy up to rounding).
    pub fn last_flow(&self) -> C {
        self.graph.flow()
    }
}
