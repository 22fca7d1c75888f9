//! Seeded synthetic box hierarchies for tests and benchmarks (no images, no masks).

use mesa_core::{Affine2, BoxF};

use crate::view::SimpleAreaGraph;

/// The design's level thresholds TL (graph-frame px²).
pub const LEVEL_THRESHOLDS: [f32; 5] = [6400.0, 16900.0, 65536.0, 152100.0, 313600.0];

/// The 640×480 graph frame as a box.
pub const GRAPH_FRAME: BoxF = BoxF::new(0.0, 0.0, 640.0, 480.0);

/// A tiny deterministic generator (splitmix64).
#[derive(Debug, Clone)]
pub struct SplitMix(u64);

impl SplitMix {
    /// From a seed.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in `[lo, hi)`.
    pub fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        let u = (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
        lo + (hi - lo) * u
    }
}

/// A box of `w × h` at a random place inside `parent` (clipped to it).
fn child_in(rng: &mut SplitMix, parent: &BoxF, w: f32, h: f32) -> BoxF {
    let w = w.min(parent.width());
    let h = h.min(parent.height());
    let x0 = rng.uniform(parent.x0, parent.x1 - w + 1e-3);
    let y0 = rng.uniform(parent.y0, parent.y1 - h + 1e-3);
    BoxF::new(x0, y0, x0 + w, y0 + h)
}

/// A nested hierarchy of `top` level-3 boxes, each with 2 level-2 boxes, each with 2–3 level-1
/// boxes, each with 2–3 level-0 boxes, plus `extras` free boxes of levels 0–1. Sizes are
/// chosen well inside each level's range of [`LEVEL_THRESHOLDS`].
pub fn hierarchy(seed: u64, top: usize, extras: usize) -> Vec<BoxF> {
    let mut rng = SplitMix::new(seed);
    let frame = GRAPH_FRAME;
    let mut out = Vec::new();
    for _ in 0..top {
        let w3 = rng.uniform(420.0, 470.0);
        let l3 = child_in(&mut rng, &frame, w3, 410.0);
        out.push(l3);
        for _ in 0..2 {
            let l2 = child_in(&mut rng, &l3, 290.0, 260.0);
            out.push(l2);
            let n1 = 2 + (rng.next_u64() % 2) as usize;
            for _ in 0..n1 {
                let l1 = child_in(&mut rng, &l2, 160.0, 150.0);
                out.push(l1);
                let n0 = 2 + (rng.next_u64() % 2) as usize;
                for _ in 0..n0 {
                    let w = rng.uniform(85.0, 100.0);
                    out.push(child_in(&mut rng, &l1, w, 90.0));
                }
            }
        }
    }
    for k in 0..extras {
        let (w, h) = if k % 2 == 0 {
            (95.0, 90.0)
        } else {
            (160.0, 150.0)
        };
        out.push(child_in(&mut rng, &frame, w, h));
    }
    out
}

/// The boxes of `boxes` seen in a second image: warped by `graph1_from_graph0`, each corner
/// jittered by up to `jitter` px, clipped to the frame.
pub fn second_view(
    boxes: &[BoxF],
    graph1_from_graph0: Affine2,
    jitter: f32,
    seed: u64,
) -> Vec<BoxF> {
    let mut rng = SplitMix::new(seed);
    boxes
        .iter()
        .map(|b| {
            let w = graph1_from_graph0.apply_box(b);
            let mut j = || rng.uniform(-jitter, jitter);
            BoxF::new(w.x0 + j(), w.y0 + j(), w.x1 + j(), w.y1 + j())
                .clamp_to(mesa_core::Size::new(640, 480))
        })
        .collect()
}

/// A [`SimpleAreaGraph`] of `boxes` in the 640×480 frame with the design's levels.
pub fn graph(boxes: &[BoxF]) -> SimpleAreaGraph {
    SimpleAreaGraph::from_boxes(boxes, GRAPH_FRAME, &LEVEL_THRESHOLDS)
}
