//! The built-in segmenter of mesa-rs: multi-scale Felzenszwalb–Huttenlocher
//! graph-based segmentation, deterministic and weight-free — a stand-in for SAM (SAM masks give
//! better areas; see docs/segmenter.md).
//!
//! Pipeline ([`Segmenter::segment`]): resize the image to the graph frame (Triangle filter),
//! Gaussian pre-blur, build the 8-neighbour grid graph with RGB Euclidean weights, sort the edges
//! once (counting sort on quantised weights), then per scale `(k, min_size)`: merge in weight
//! order with the threshold `Int(C) + k/|C|`, merge components smaller than `min_size`, and turn
//! every component whose box is large enough (and that does not cover nearly the whole frame)
//! into a mask. Masks of all scales together give overlapping segments of several granularities;
//! near-duplicates across scales (IoU ≥ [`SegmenterConfig::dedup_iou`]) are kept once.
#![warn(missing_docs)]
#![forbid(unsafe_code)]

mod labels;
mod union_find;

use mesa_core::{Mask, Masks, RgbImage, Size};

pub use labels::{label_extents, LabelExtent};
use union_find::UnionFind;

/// Why segmentation failed.
#[derive(Debug, thiserror::Error)]
pub enum SegmentError {
    /// The input image has no pixel.
    #[error("the image is empty ({width}x{height})")]
    EmptyImage {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
    /// A configuration value is out of range.
    #[error("bad segmenter configuration: {0}")]
    BadConfig(String),
}

/// One granularity: the Felzenszwalb–Huttenlocher `k` and the minimum component size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scale {
    /// Merge threshold constant (larger → larger components), in RGB-distance · pixels.
    pub k: f32,
    /// Components smaller than this (pixels) are merged into a neighbour.
    pub min_size: u32,
}

/// Settings of the [`Segmenter`].
#[derive(Debug, Clone, PartialEq)]
pub struct SegmenterConfig {
    /// Frame to segment in (the graph frame); the image is resized to it when it differs.
    pub graph_frame: Size,
    /// Gaussian pre-blur σ in pixels (0 = none).
    pub sigma: f32,
    /// The scales, fine to coarse.
    pub scales: Vec<Scale>,
    /// Components whose box is smaller than this many pixels (w·h) are dropped.
    pub min_box_area: u32,
    /// Components whose box side is smaller than this are dropped.
    pub min_box_side: u32,
    /// Components covering more than this fraction of the frame are dropped.
    pub max_area_fraction: f32,
    /// Masks with IoU at or above this are kept once (the largest of them).
    pub dedup_iou: f32,
}

impl Default for SegmenterConfig {
    /// 640×480, σ 0.8, three scales (k, min size) = (300, 400), (1000, 1500), (3000, 4000),
    /// boxes of at least 30×30 px (and 8 px a side), at most 95% of the frame, dedup at IoU 0.9.
    fn default() -> Self {
        Self {
            graph_frame: mesa_core::DEFAULT_GRAPH_FRAME,
            sigma: 0.8,
            scales: vec![
                Scale {
                    k: 300.0,
                    min_size: 400,
                },
                Scale {
                    k: 1000.0,
                    min_size: 1500,
                },
                Scale {
                    k: 3000.0,
                    min_size: 4000,
                },
            ],
            min_box_area: 30 * 30,
            min_box_side: 8,
            max_area_fraction: 0.95,
            dedup_iou: 0.9,
        }
    }
}

/// The multi-scale Felzenszwalb–Huttenlocher segmenter.
#[derive(Debug, Clone)]
pub struct Segmenter {
    config: SegmenterConfig,
}

/// One edge of the grid graph.
#[derive(Debug, Clone, Copy)]
struct Edge {
    a: u32,
    b: u32,
    w: f32,
}

/// Quantisation of edge weights for the counting sort (buckets per RGB-distance unit).
const WEIGHT_BUCKETS_PER_UNIT: f32 = 8.0;
/// Largest RGB Euclidean distance: 255·√3.
const MAX_WEIGHT: f32 = 441.673;

impl mesa_core::Segment for Segmenter {
    fn name(&self) -> &str {
        "builtin"
    }
    fn segment_image(&self, image: &RgbImage) -> Result<Masks, mesa_core::CoreError> {
        self.segment(image)
            .map_err(|e| mesa_core::CoreError::backend("builtin segmenter", e))
    }
}

impl Segmenter {
    /// A segmenter with `config`.
    pub fn new(config: SegmenterConfig) -> Self {
        Self { config }
    }

    /// The configuration.
    pub fn config(&self) -> &SegmenterConfig {
        &self.config
    }

    fn check_config(&self) -> Result<(), SegmentError> {
        let c = &self.config;
        if c.graph_frame.width == 0 || c.graph_frame.height == 0 {
            return Err(SegmentError::BadConfig("graph frame is empty".into()));
        }
        if c.graph_frame.area() >= u32::MAX as usize / 4 {
            return Err(SegmentError::BadConfig("graph frame is too large".into()));
        }
        if !(c.sigma.is_finite() && c.sigma >= 0.0 && c.sigma <= 50.0) {
            return Err(SegmentError::BadConfig(format!(
                "sigma {} not in [0, 50]",
                c.sigma
            )));
        }
        if c.scales.is_empty() {
            return Err(SegmentError::BadConfig("no scales".into()));
        }
        for s in &c.scales {
            if !(s.k.is_finite() && s.k > 0.0) {
                return Err(SegmentError::BadConfig(format!(
                    "scale k {} must be > 0",
                    s.k
                )));
            }
        }
        if !(c.max_area_fraction > 0.0 && c.max_area_fraction <= 1.0) {
            return Err(SegmentError::BadConfig(format!(
                "max_area_fraction {} not in (0, 1]",
                c.max_area_fraction
            )));
        }
        Ok(())
    }

    /// Segments `image` (any size; resized to the graph frame) into overlapping masks of all
    /// scales, in the graph frame, sorted by pixel count (largest first). Deterministic.
    pub fn segment(&self, image: &RgbImage) -> Result<Masks, SegmentError> {
        let _span = tracing::info_span!("segment", w = image.width(), h = image.height()).entered();
        self.check_config()?;
        if image.width() == 0 || image.height() == 0 {
            return Err(SegmentError::EmptyImage {
                width: image.width(),
                height: image.height(),
            });
        }
        let frame = self.config.graph_frame;
        let planes = {
            let _s = tracing::info_span!("resize_blur").entered();
            let planes = to_planes(&mesa_image::resize_bilinear(image, frame));
            planes.map(|p| gaussian_blur(&p, frame, self.config.sigma))
        };
        let edges = {
            let _s = tracing::info_span!("edges").entered();
            sorted_grid_edges(&planes, frame)
        };
        let mut candidates: Vec<(Mask, String)> = Vec::new();
        for (si, scale) in self.config.scales.iter().enumerate() {
            let _s = tracing::info_span!("scale", k = scale.k, min_size = scale.min_size).entered();
            let labels = felzenszwalb(&edges, frame, *scale);
            for (ci, m) in self.component_masks(&labels, frame).into_iter().enumerate() {
                candidates.push((m, format!("s{si}c{ci}")));
            }
        }
        // Largest first (stable: ties keep scale/component order), so that of near-duplicates
        // the most complete one (usually the coarser scale's) is kept.
        candidates.sort_by_key(|(m, _)| std::cmp::Reverse(m.pixel_count()));
        let kept = {
            let _s = tracing::info_span!("dedup", candidates = candidates.len()).entered();
            dedup(candidates, self.config.dedup_iou)
        };
        let mut masks = Masks::new(frame);
        for (m, id) in kept {
            masks.push(m, None, Some(id));
        }
        tracing::info!("{} segments", masks.len());
        Ok(masks)
    }

    /// Masks of the components of a label raster that pass the size filters.
    fn component_masks(&self, labels: &[u32], frame: Size) -> Vec<Mask> {
        let w = frame.width as usize;
        let max_px = self.config.max_area_fraction as f64 * frame.area() as f64;
        let mut out = Vec::new();
        for (l, extent) in label_extents(labels, w).iter().enumerate() {
            let b = &extent.bbox;
            if extent.pixels == 0
                || (b.width() as u64 * b.height() as u64) < self.config.min_box_area as u64
                || b.width() < self.config.min_box_side
                || b.height() < self.config.min_box_side
                || extent.pixels as f64 > max_px
            {
                continue;
            }
            let bw = b.width() as usize;
            let mut bits = Vec::with_capacity(bw * b.height() as usize);
            for y in b.y0 as usize..b.y1 as usize {
                bits.extend(
                    labels[y * w + b.x0 as usize..y * w + b.x1 as usize]
                        .iter()
                        .map(|&v| v == l as u32),
                );
            }
            if let Ok(m) = Mask::from_box_bits(frame, *b, bits) {
                out.push(m);
            }
        }
        out
    }
}

fn to_planes(image: &RgbImage) -> [Vec<f32>; 3] {
    let n = image.size().area();
    let mut planes = [vec![0f32; n], vec![0f32; n], vec![0f32; n]];
    for (i, px) in image.as_raw().chunks_exact(3).enumerate() {
        planes[0][i] = px[0] as f32;
        planes[1][i] = px[1] as f32;
        planes[2][i] = px[2] as f32;
    }
    planes
}

/// Separable Gaussian blur with clamped borders; kernel half-width `ceil(4σ)` as in the FH
/// reference implementation.
pub fn gaussian_blur(plane: &[f32], frame: Size, sigma: f32) -> Vec<f32> {
    if sigma < 0.01 {
        return plane.to_vec();
    }
    let r = (4.0 * sigma).ceil() as i64;
    let mut kernel: Vec<f32> = (-r..=r)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f32 = kernel.iter().sum();
    kernel.iter_mut().for_each(|k| *k /= sum);
    let (w, h) = (frame.width as i64, frame.height as i64);
    let mut tmp = vec![0f32; plane.len()];
    for y in 0..h {
        let row = &plane[(y * w) as usize..((y + 1) * w) as usize];
        let out = &mut tmp[(y * w) as usize..((y + 1) * w) as usize];
        for x in 0..w {
            let mut acc = 0f32;
            for (j, &k) in kernel.iter().enumerate() {
                let xx = (x + j as i64 - r).clamp(0, w - 1);
                acc += k * row[xx as usize];
            }
            out[x as usize] = acc;
        }
    }
    let mut out = vec![0f32; plane.len()];
    for y in 0..h {
        let dst = &mut out[(y * w) as usize..((y + 1) * w) as usize];
        for (j, &k) in kernel.iter().enumerate() {
            let yy = (y + j as i64 - r).clamp(0, h - 1);
            let src = &tmp[(yy * w) as usize..((yy + 1) * w) as usize];
            for (d, &s) in dst.iter_mut().zip(src) {
                *d += k * s;
            }
        }
    }
    out
}

/// The 8-neighbour grid edges (right, down, down-right, up-right), sorted by weight (counting
/// sort on weights quantised to 1/8 unit; ties keep generation order, so the result is
/// deterministic).
fn sorted_grid_edges(planes: &[Vec<f32>; 3], frame: Size) -> Vec<Edge> {
    let (w, h) = (frame.width as usize, frame.height as usize);
    let dist = |a: usize, b: usize| -> f32 {
        let dr = planes[0][a] - planes[0][b];
        let dg = planes[1][a] - planes[1][b];
        let db = planes[2][a] - planes[2][b];
        (dr * dr + dg * dg + db * db).sqrt()
    };
    let mut edges = Vec::with_capacity(4 * w * h);
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            if x + 1 < w {
                edges.push(Edge {
                    a: p as u32,
                    b: (p + 1) as u32,
                    w: dist(p, p + 1),
                });
            }
            if y + 1 < h {
                edges.push(Edge {
                    a: p as u32,
                    b: (p + w) as u32,
                    w: dist(p, p + w),
                });
                if x + 1 < w {
                    edges.push(Edge {
                        a: p as u32,
                        b: (p + w + 1) as u32,
                        w: dist(p, p + w + 1),
                    });
                }
            }
            if y > 0 && x + 1 < w {
                edges.push(Edge {
                    a: p as u32,
                    b: (p - w + 1) as u32,
                    w: dist(p, p - w + 1),
                });
            }
        }
    }
    let nb = (MAX_WEIGHT * WEIGHT_BUCKETS_PER_UNIT) as usize + 2;
    let key = |e: &Edge| ((e.w * WEIGHT_BUCKETS_PER_UNIT) as usize).min(nb - 1);
    let mut start = vec![0usize; nb + 1];
    for e in &edges {
        start[key(e) + 1] += 1;
    }
    for i in 0..nb {
        start[i + 1] += start[i];
    }
    let mut sorted = vec![Edge { a: 0, b: 0, w: 0.0 }; edges.len()];
    for e in &edges {
        let k = key(e);
        sorted[start[k]] = *e;
        start[k] += 1;
    }
    sorted
}

/// One Felzenszwalb–Huttenlocher pass over sorted edges: compact labels `0..n` per pixel.
fn felzenszwalb(edges: &[Edge], frame: Size, scale: Scale) -> Vec<u32> {
    let n = frame.area();
    let mut uf = UnionFind::new(n);
    // thresh[root] = Int(C) + k/|C|; Int of a singleton is 0.
    let mut thresh = vec![scale.k; n];
    for e in edges {
        let a = uf.find(e.a);
        let b = uf.find(e.b);
        if a != b && e.w <= thresh[a as usize] && e.w <= thresh[b as usize] {
            let r = uf.union_roots(a, b);
            thresh[r as usize] = e.w + scale.k / uf.size_of_root(r) as f32;
        }
    }
    for e in edges {
        let a = uf.find(e.a);
        let b = uf.find(e.b);
        if a != b && (uf.size_of_root(a) < scale.min_size || uf.size_of_root(b) < scale.min_size) {
            uf.union_roots(a, b);
        }
    }
    let mut compact = vec![u32::MAX; n];
    let mut next = 0u32;
    let mut labels = vec![0u32; n];
    for (p, label) in labels.iter_mut().enumerate() {
        let r = uf.find(p as u32) as usize;
        if compact[r] == u32::MAX {
            compact[r] = next;
            next += 1;
        }
        *label = compact[r];
    }
    labels
}

fn mask_iou(a: &Mask, b: &Mask) -> f32 {
    let inter = a.intersection_count(b);
    let uni = a.pixel_count() + b.pixel_count() - inter;
    if uni == 0 {
        0.0
    } else {
        inter as f32 / uni as f32
    }
}

/// Keeps the first of every group of masks with IoU ≥ `iou` (cheap bounds are checked first).
fn dedup(candidates: Vec<(Mask, String)>, iou: f32) -> Vec<(Mask, String)> {
    if iou > 1.0 {
        return candidates;
    }
    let mut kept: Vec<(Mask, String)> = Vec::with_capacity(candidates.len());
    'next: for (m, id) in candidates {
        let bm = m.bbox().to_boxf();
        for (k, _) in &kept {
            // Mask IoU ≤ min(|a|,|b|)/max(|a|,|b|) and ≤ box IoU.
            let (pa, pb) = (m.pixel_count() as f32, k.pixel_count() as f32);
            if pa.min(pb) < iou * pa.max(pb) || bm.iou(&k.bbox().to_boxf()) < iou {
                continue;
            }
            if mask_iou(&m, k) >= iou {
                continue 'next;
            }
        }
        kept.push((m, id));
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edges_are_sorted_and_complete() {
        let frame = Size::new(7, 5);
        let img = RgbImage::from_raw(
            7,
            5,
            (0..7 * 5 * 3).map(|i| ((i * 37) % 251) as u8).collect(),
        )
        .unwrap();
        let planes = to_planes(&img);
        let e = sorted_grid_edges(&planes, frame);
        // 8-neighbour grid: horizontal + vertical + two diagonals.
        assert_eq!(e.len(), 6 * 5 + 7 * 4 + 2 * 6 * 4);
        for pair in e.windows(2) {
            assert!(
                (pair[0].w * WEIGHT_BUCKETS_PER_UNIT) as usize
                    <= (pair[1].w * WEIGHT_BUCKETS_PER_UNIT) as usize
            );
        }
    }

    #[test]
    fn blur_preserves_constant_and_mass() {
        let frame = Size::new(9, 6);
        let c = vec![42.0f32; 54];
        for v in gaussian_blur(&c, frame, 1.5) {
            assert!((v - 42.0).abs() < 1e-3);
        }
        let mut spike = vec![0f32; 54];
        spike[3 * 9 + 4] = 100.0;
        let b = gaussian_blur(&spike, frame, 0.8);
        let total: f32 = b.iter().sum();
        assert!((total - 100.0).abs() < 0.5, "{total}");
        assert!(b[3 * 9 + 4] < 100.0 && b[3 * 9 + 4] > b[3 * 9 + 5]);
    }

    #[test]
    fn fh_separates_two_flat_halves() {
        let frame = Size::new(20, 10);
        let mut img = RgbImage::black(20, 10);
        for y in 0..10 {
            for x in 10..20 {
                img.put(x, y, [200, 50, 50]);
            }
        }
        let planes = to_planes(&img);
        let edges = sorted_grid_edges(&planes, frame);
        let labels = felzenszwalb(
            &edges,
            frame,
            Scale {
                k: 100.0,
                min_size: 5,
            },
        );
        assert_eq!(labels.iter().max(), Some(&1));
        assert!(labels[..10].iter().all(|&l| l == labels[0]));
        assert_ne!(labels[0], labels[19]);
    }

    #[test]
    fn bad_config_is_an_error() {
        let s = Segmenter::new(SegmenterConfig {
            scales: vec![],
            ..Default::default()
        });
        assert!(s.segment(&RgbImage::black(4, 4)).is_err());
        let s = Segmenter::new(SegmenterConfig::default());
        assert!(matches!(
            s.segment(&RgbImage::black(0, 4)),
            Err(SegmentError::EmptyImage { .. })
        ));
    }
}
