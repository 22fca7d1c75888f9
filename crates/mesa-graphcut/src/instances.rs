//! Seeded benchmark instances (shared by `benches/`, `cargo xtask bench graphcut` and tests) and
//! a compact binary format that `tools/bench_pymaxflow.py` reads with numpy.

use std::io::Write;
use std::path::Path;

use crate::graph::Graph;

/// A small deterministic generator (SplitMix64), so instances are identical everywhere.
#[derive(Clone, Debug)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator with the given seed.
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform integer in `0..bound` (`bound > 0`).
    pub fn below(&mut self, bound: u64) -> u64 {
        ((self.next_u64() as u128 * bound as u128) >> 64) as u64
    }
}

/// An s-t graph instance with `f64` capacities.
#[derive(Clone, Debug, PartialEq)]
pub struct StInstance {
    /// Short name for reports.
    pub name: String,
    /// Number of non-terminal nodes.
    pub num_nodes: usize,
    /// Per node: (source capacity, sink capacity).
    pub tedges: Vec<(f64, f64)>,
    /// Pair edges: (from, to, capacity, reverse capacity).
    pub edges: Vec<(u32, u32, f64, f64)>,
}

impl StInstance {
    /// 4-connected `width`×`height` grid, integer-valued random capacities: terminal
    /// capacities uniform in 0..100 on both sides, symmetric n-links uniform in 0..50.
    /// Integer values keep every flow exact in `f64`, so any exact solver gives the same
    /// flow and (with BK's tie rule) the same cut.
    pub fn grid_random(width: usize, height: usize, seed: u64) -> Self {
        let mut rng = SplitMix64::new(seed);
        let n = width * height;
        let tedges = (0..n)
            .map(|_| (rng.below(100) as f64, rng.below(100) as f64))
            .collect();
        let mut edges = Vec::with_capacity(2 * n);
        for y in 0..height {
            for x in 0..width {
                let i = (y * width + x) as u32;
                if x + 1 < width {
                    let w = rng.below(50) as f64;
                    edges.push((i, i + 1, w, w));
                }
                if y + 1 < height {
                    let w = rng.below(50) as f64;
                    edges.push((i, i + width as u32, w, w));
                }
            }
        }
        StInstance {
            name: format!("grid {width}x{height} random"),
            num_nodes: n,
            tedges,
            edges,
        }
    }

    /// Segmentation-like 4-connected grid: a smooth synthetic image (blobs + gentle noise),
    /// unaries `(I - 0.3)²` / `(I - 0.7)²` (label 0 dark, label 1 bright) and contrast-sensitive
    /// Potts weights `λ·exp(-(ΔI)²/(2σ²))`, as in interactive segmentation. Float capacities.
    pub fn grid_segmentation(width: usize, height: usize, seed: u64) -> Self {
        let mut rng = SplitMix64::new(seed);
        let blobs: Vec<(f64, f64, f64, f64)> = (0..12)
            .map(|_| {
                (
                    rng.next_f64() * width as f64,
                    rng.next_f64() * height as f64,
                    (0.05 + 0.15 * rng.next_f64()) * width.min(height) as f64,
                    if rng.next_f64() < 0.5 { -0.4 } else { 0.4 },
                )
            })
            .collect();
        let n = width * height;
        let image: Vec<f64> = (0..n)
            .map(|i| {
                let (x, y) = ((i % width) as f64, (i / width) as f64);
                let mut v = 0.5;
                for &(cx, cy, r, a) in &blobs {
                    let d2 = ((x - cx).powi(2) + (y - cy).powi(2)) / (r * r);
                    v += a * (-d2).exp();
                }
                (v + 0.15 * (rng.next_f64() - 0.5)).clamp(0.0, 1.0)
            })
            .collect();
        let tedges = image
            .iter()
            .map(|&v| ((v - 0.3) * (v - 0.3), (v - 0.7) * (v - 0.7)))
            .collect();
        let (lambda, two_sigma2) = (0.05, 2.0 * 0.1 * 0.1);
        let weight = |a: f64, b: f64| lambda * (-(a - b) * (a - b) / two_sigma2).exp();
        let mut edges = Vec::with_capacity(2 * n);
        for y in 0..height {
            for x in 0..width {
                let i = y * width + x;
                if x + 1 < width {
                    let w = weight(image[i], image[i + 1]);
                    edges.push((i as u32, i as u32 + 1, w, w));
                }
                if y + 1 < height {
                    let w = weight(image[i], image[i + width]);
                    edges.push((i as u32, (i + width) as u32, w, w));
                }
            }
        }
        StInstance {
            name: format!("grid {width}x{height} segmentation"),
            num_nodes: n,
            tedges,
            edges,
        }
    }

    /// MESA-size dense Area-MRF: `n` nodes, unaries `(S, 1 - S)` with S uniform in [0, 1]
    /// (source capacity S, sink capacity 1 - S, as the reference builds it), and an edge for
    /// every pair (i < j) with weight `0.02·IoU`, IoU uniform in [0, 1] on about a third of the
    /// pairs and 0 elsewhere (the reference adds all pairs, most with zero weight).
    pub fn dense_mrf(n: usize, seed: u64) -> Self {
        let mut rng = SplitMix64::new(seed);
        let tedges = (0..n)
            .map(|_| {
                let s = rng.next_f64();
                (s, 1.0 - s)
            })
            .collect();
        let mut edges = Vec::with_capacity(n * n.saturating_sub(1) / 2);
        for i in 0..n {
            for j in i + 1..n {
                let w = if rng.below(3) == 0 {
                    0.02 * rng.next_f64()
                } else {
                    0.0
                };
                edges.push((i as u32, j as u32, w, w));
            }
        }
        StInstance {
            name: format!("dense MRF {n}"),
            num_nodes: n,
            tedges,
            edges,
        }
    }

    /// Builds the instance into `graph` (reset first).
    pub fn build(&self, graph: &mut Graph<f64>) {
        graph.reset();
        graph.add_nodes(self.num_nodes);
        // Generated instances hold valid indices and finite, non-negative capacities.
        for (i, &(s, t)) in self.tedges.iter().enumerate() {
            let _ = graph.add_tedge(i, s, t);
        }
        for &(u, v, c, r) in &self.edges {
            let _ = graph.add_edge(u as usize, v as usize, c, r);
        }
    }

    /// Writes the binary exchange format: ASCII `MFG1`, `u64` n, `u64` m, then `f64[n]` source
    /// capacities, `f64[n]` sink capacities, `i32[m]` tails, `i32[m]` heads, `f64[m]`
    /// capacities, `f64[m]` reverse capacities; all little-endian.
    pub fn write_binary(&self, path: &Path) -> std::io::Result<()> {
        let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
        out.write_all(b"MFG1")?;
        out.write_all(&(self.num_nodes as u64).to_le_bytes())?;
        out.write_all(&(self.edges.len() as u64).to_le_bytes())?;
        for &(s, _) in &self.tedges {
            out.write_all(&s.to_le_bytes())?;
        }
        for &(_, t) in &self.tedges {
            out.write_all(&t.to_le_bytes())?;
        }
        for &(u, ..) in &self.edges {
            out.write_all(&(u as i32).to_le_bytes())?;
        }
        for &(_, v, ..) in &self.edges {
            out.write_all(&(v as i32).to_le_bytes())?;
        }
        for &(_, _, c, _) in &self.edges {
            out.write_all(&c.to_le_bytes())?;
        }
        for &(.., r) in &self.edges {
            out.write_all(&r.to_le_bytes())?;
        }
        out.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generators_are_deterministic_and_sized() {
        let a = StInstance::grid_random(8, 5, 7);
        assert_eq!(a, StInstance::grid_random(8, 5, 7));
        assert_ne!(a.tedges, StInstance::grid_random(8, 5, 8).tedges);
        assert_eq!(a.num_nodes, 40);
        assert_eq!(a.edges.len(), 7 * 5 + 8 * 4);
        let d = StInstance::dense_mrf(10, 1);
        assert_eq!(d.edges.len(), 45);
        assert!(d.tedges.iter().all(|&(s, t)| (s + t - 1.0).abs() < 1e-12));
        let s = StInstance::grid_segmentation(16, 16, 3);
        assert!(s.edges.iter().all(|e| e.2 > 0.0 && e.2 <= 0.05));
    }

    #[test]
    fn binary_format_layout() {
        let inst = StInstance::grid_random(3, 2, 1);
        let path =
            std::env::temp_dir().join(format!("mesa-graphcut-layout-{}.bin", std::process::id()));
        inst.write_binary(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        let (n, m) = (inst.num_nodes, inst.edges.len());
        assert_eq!(bytes.len(), 4 + 16 + 16 * n + 24 * m);
        assert_eq!(&bytes[..4], b"MFG1");
        let tail0 = 20 + 16 * n;
        assert_eq!(
            i32::from_le_bytes(bytes[tail0..tail0 + 4].try_into().unwrap()),
            inst.edges[0].0 as i32
        );
    }
}
