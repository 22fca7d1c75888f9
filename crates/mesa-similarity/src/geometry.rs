//! Ground-truth geometry for training and evaluation pairs: homographies, dense correspondence
//! fields (from a homography or from depth + pose), and the per-patch labels derived from them.
//!
//! Pixel convention: continuous coordinates with pixel `(i, j)` covering `[i, i+1) × [j, j+1)`,
//! so its centre is `(i + 0.5, j + 0.5)` (the graph frame's convention).

use mesa_core::{BoxF, Size};

/// A 3×3 homography, row-major, mapping image-0 points to image-1 points (corner convention).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Homography(pub [f64; 9]);

impl Homography {
    /// The identity.
    pub const IDENTITY: Homography = Homography([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);

    /// Maps a point; `None` at or behind the line at infinity.
    pub fn apply(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        let m = &self.0;
        let w = m[6] * x + m[7] * y + m[8];
        if w.abs() < 1e-12 || w < 0.0 {
            return None;
        }
        Some((
            (m[0] * x + m[1] * y + m[2]) / w,
            (m[3] * x + m[4] * y + m[5]) / w,
        ))
    }

    /// Matrix product `self · other` (apply `other` first).
    pub fn then_after(&self, other: &Homography) -> Homography {
        let (a, b) = (&self.0, &other.0);
        let mut m = [0.0; 9];
        for r in 0..3 {
            for c in 0..3 {
                m[3 * r + c] = (0..3).map(|k| a[3 * r + k] * b[3 * k + c]).sum();
            }
        }
        Homography(m)
    }

    /// A per-axis scale + offset as a homography.
    pub fn scale_offset(sx: f64, sy: f64, tx: f64, ty: f64) -> Homography {
        Homography([sx, 0.0, tx, 0.0, sy, ty, 0.0, 0.0, 1.0])
    }

    /// Converts a homography written for pixel-centre-at-integer coordinates (OpenCV, Oxford
    /// files) to the corner convention used here.
    pub fn from_centre_convention(h: Homography) -> Homography {
        Homography::scale_offset(1.0, 1.0, 0.5, 0.5)
            .then_after(&h)
            .then_after(&Homography::scale_offset(1.0, 1.0, -0.5, -0.5))
    }

    /// The inverse, `None` when singular.
    pub fn inverse(&self) -> Option<Homography> {
        let m = &self.0;
        let det = m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6])
            + m[2] * (m[3] * m[7] - m[4] * m[6]);
        if det.abs() < 1e-15 {
            return None;
        }
        let inv = [
            (m[4] * m[8] - m[5] * m[7]) / det,
            (m[2] * m[7] - m[1] * m[8]) / det,
            (m[1] * m[5] - m[2] * m[4]) / det,
            (m[5] * m[6] - m[3] * m[8]) / det,
            (m[0] * m[8] - m[2] * m[6]) / det,
            (m[2] * m[3] - m[0] * m[5]) / det,
            (m[3] * m[7] - m[4] * m[6]) / det,
            (m[1] * m[6] - m[0] * m[7]) / det,
            (m[0] * m[4] - m[1] * m[3]) / det,
        ];
        Some(Homography(inv))
    }

    /// The homography taking the four `src` points to the four `dst` points (DLT with h₃₃ = 1).
    pub fn from_four_points(src: [(f64, f64); 4], dst: [(f64, f64); 4]) -> Option<Homography> {
        let mut a = [[0.0f64; 9]; 8];
        for k in 0..4 {
            let (x, y) = src[k];
            let (u, v) = dst[k];
            a[2 * k] = [x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y, u];
            a[2 * k + 1] = [0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y, v];
        }
        // Gaussian elimination with partial pivoting on the 8×8 system (last column = rhs).
        for col in 0..8 {
            let piv = (col..8).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
            if a[piv][col].abs() < 1e-12 {
                return None;
            }
            a.swap(col, piv);
            for r in 0..8 {
                if r != col {
                    let f = a[r][col] / a[col][col];
                    let pivot_row = a[col];
                    for (x, p) in a[r].iter_mut().zip(pivot_row.iter()).skip(col) {
                        *x -= f * p;
                    }
                }
            }
        }
        let mut h = [0.0; 9];
        for i in 0..8 {
            h[i] = a[i][8] / a[i][i];
        }
        h[8] = 1.0;
        Some(Homography(h))
    }

    /// Parses a 3×3 matrix from whitespace-separated text (Oxford `H1toN` files).
    pub fn parse(text: &str) -> Option<Homography> {
        let v: Vec<f64> = text
            .split_whitespace()
            .filter_map(|t| t.parse().ok())
            .collect();
        if v.len() != 9 || v.iter().any(|x| !x.is_finite()) {
            return None;
        }
        let mut m = [0.0; 9];
        m.copy_from_slice(&v);
        Some(Homography(m))
    }
}

/// For every pixel of a source image, the continuous point it corresponds to in the target image,
/// or NaN where it has none (out of view, occluded, no depth).
#[derive(Debug, Clone)]
pub struct CorrespondenceField {
    /// Size of the source image.
    pub source_size: Size,
    /// Size of the target image.
    pub target_size: Size,
    /// Row-major `[x, y]` targets, NaN = none.
    pub target_xy: Vec<[f32; 2]>,
}

impl CorrespondenceField {
    /// The field of a homography (targets outside the target image are dropped).
    pub fn from_homography(h: &Homography, source_size: Size, target_size: Size) -> Self {
        let (tw, th) = (target_size.width as f64, target_size.height as f64);
        let mut target_xy = Vec::with_capacity(source_size.area());
        for y in 0..source_size.height {
            for x in 0..source_size.width {
                let p = h.apply(x as f64 + 0.5, y as f64 + 0.5);
                target_xy.push(match p {
                    Some((u, v)) if u >= 0.0 && v >= 0.0 && u < tw && v < th => {
                        [u as f32, v as f32]
                    }
                    _ => [f32::NAN; 2],
                });
            }
        }
        Self {
            source_size,
            target_size,
            target_xy,
        }
    }

    /// The target of the source pixel containing the continuous point `(x, y)`.
    pub fn lookup(&self, x: f32, y: f32) -> Option<(f32, f32)> {
        if !(x >= 0.0 && y >= 0.0) {
            return None;
        }
        let (xi, yi) = (x as u32, y as u32);
        if xi >= self.source_size.width || yi >= self.source_size.height {
            return None;
        }
        let t = self.target_xy[(yi * self.source_size.width + xi) as usize];
        if t[0].is_nan() {
            None
        } else {
            Some((t[0], t[1]))
        }
    }

    /// Fraction of source pixels with a correspondence.
    pub fn valid_fraction(&self) -> f32 {
        let n = self.target_xy.iter().filter(|t| !t[0].is_nan()).count();
        n as f32 / self.target_xy.len().max(1) as f32
    }
}

/// Per-patch labels of an area image and its coverage.
#[derive(Debug, Clone, PartialEq)]
pub struct PatchLabels {
    /// Row-major `grid × grid` labels, 1 iff more than `min_fraction` of the patch's pixels have
    /// a correspondence inside the other area's box.
    pub labels: Vec<f32>,
    /// Fraction of all area-image pixels with a correspondence inside the other box.
    pub coverage: f32,
}

/// Labels the `grid × grid` patches of the `area_px × area_px` area image cropped at
/// `box_in_source` (anisotropic resize, as the area images are made): a pixel is "corresponding"
/// when `field` maps its graph-frame pixel into `box_in_target`.
pub fn patch_labels(
    field: &CorrespondenceField,
    box_in_source: &BoxF,
    box_in_target: &BoxF,
    area_px: u32,
    grid: u32,
    min_fraction: f32,
) -> PatchLabels {
    let cell = (area_px / grid).max(1);
    let sx = box_in_source.width() / area_px as f32;
    let sy = box_in_source.height() / area_px as f32;
    let mut counts = vec![0u32; (grid * grid) as usize];
    let mut total = 0u32;
    for v in 0..area_px {
        let y = box_in_source.y0 + (v as f32 + 0.5) * sy;
        for u in 0..area_px {
            let x = box_in_source.x0 + (u as f32 + 0.5) * sx;
            let inside = match field.lookup(x, y) {
                Some((tx, ty)) => {
                    tx >= box_in_target.x0
                        && tx < box_in_target.x1
                        && ty >= box_in_target.y0
                        && ty < box_in_target.y1
                }
                None => false,
            };
            if inside {
                let (pu, pv) = ((u / cell).min(grid - 1), (v / cell).min(grid - 1));
                counts[(pv * grid + pu) as usize] += 1;
                total += 1;
            }
        }
    }
    let per_patch = (cell * cell) as f32;
    PatchLabels {
        labels: counts
            .iter()
            .map(|&c| {
                if c as f32 > min_fraction * per_patch {
                    1.0
                } else {
                    0.0
                }
            })
            .collect(),
        coverage: total as f32 / (area_px * area_px) as f32,
    }
}

/// A quaternion `(qx, qy, qz, qw)` as a row-major rotation matrix.
pub fn quaternion_to_matrix(q: [f64; 4]) -> [[f64; 3]; 3] {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let (x, y, z, w) = (q[0] / n, q[1] / n, q[2] / n, q[3] / n);
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - z * w),
            2.0 * (x * z + y * w),
        ],
        [
            2.0 * (x * y + z * w),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - x * w),
        ],
        [
            2.0 * (x * z - y * w),
            2.0 * (y * z + x * w),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

/// A pinhole camera: intrinsics (OpenCV convention, pixel centres at integers) and its
/// camera-to-world pose.
#[derive(Debug, Clone, Copy)]
pub struct PosedCamera {
    /// Focal lengths and principal point `[fx, fy, cx, cy]`.
    pub intrinsics: [f64; 4],
    /// Rotation camera → world.
    pub world_from_camera_r: [[f64; 3]; 3],
    /// Camera centre in the world.
    pub world_from_camera_t: [f64; 3],
}

/// The correspondence field from view 0 to view 1 given view 0's metric depth (0 = missing) and
/// view 1's depth for an occlusion check (relative tolerance `depth_tolerance`).
pub fn field_from_depth(
    depth0: &[f32],
    depth1: &[f32],
    size: Size,
    cam0: &PosedCamera,
    cam1: &PosedCamera,
    depth_tolerance: f32,
) -> CorrespondenceField {
    let [fx0, fy0, cx0, cy0] = cam0.intrinsics;
    let [fx1, fy1, cx1, cy1] = cam1.intrinsics;
    let (r0, t0, r1, t1) = (
        cam0.world_from_camera_r,
        cam0.world_from_camera_t,
        cam1.world_from_camera_r,
        cam1.world_from_camera_t,
    );
    let mut target_xy = Vec::with_capacity(size.area());
    for y in 0..size.height {
        for x in 0..size.width {
            let z = depth0[(y * size.width + x) as usize] as f64;
            if !(z > 0.0) {
                target_xy.push([f32::NAN; 2]);
                continue;
            }
            let pc = [(x as f64 - cx0) / fx0 * z, (y as f64 - cy0) / fy0 * z, z];
            let pw: Vec<f64> = (0..3)
                .map(|i| r0[i][0] * pc[0] + r0[i][1] * pc[1] + r0[i][2] * pc[2] + t0[i])
                .collect();
            let d = [pw[0] - t1[0], pw[1] - t1[1], pw[2] - t1[2]];
            let p1: Vec<f64> = (0..3)
                .map(|i| r1[0][i] * d[0] + r1[1][i] * d[1] + r1[2][i] * d[2])
                .collect();
            if p1[2] <= 1e-6 {
                target_xy.push([f32::NAN; 2]);
                continue;
            }
            let u = fx1 * p1[0] / p1[2] + cx1 + 0.5;
            let v = fy1 * p1[1] / p1[2] + cy1 + 0.5;
            if u < 0.0 || v < 0.0 || u >= size.width as f64 || v >= size.height as f64 {
                target_xy.push([f32::NAN; 2]);
                continue;
            }
            let z1 = depth1[(v as u32 * size.width + u as u32) as usize];
            let visible = z1 > 0.0 && ((p1[2] as f32 - z1).abs() <= depth_tolerance * z1);
            target_xy.push(if visible {
                [u as f32, v as f32]
            } else {
                [f32::NAN; 2]
            });
        }
    }
    CorrespondenceField {
        source_size: size,
        target_size: size,
        target_xy,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn four_point_homography_round_trips() {
        let src = [(0.0, 0.0), (100.0, 0.0), (100.0, 80.0), (0.0, 80.0)];
        let dst = [(10.0, 5.0), (120.0, -3.0), (90.0, 95.0), (-4.0, 70.0)];
        let h = Homography::from_four_points(src, dst).unwrap();
        for (s, d) in src.iter().zip(&dst) {
            let (u, v) = h.apply(s.0, s.1).unwrap();
            assert!((u - d.0).abs() < 1e-6 && (v - d.1).abs() < 1e-6);
        }
        let hi = h.inverse().unwrap();
        let (x, y) = hi
            .apply(
                h.apply(37.0, 21.0).unwrap().0,
                h.apply(37.0, 21.0).unwrap().1,
            )
            .unwrap();
        assert!((x - 37.0).abs() < 1e-6 && (y - 21.0).abs() < 1e-6);
    }

    /// Hand-checkable: a pure shift by +16 px in x between two 64×32 images. Area 0 is the whole
    /// left 32×32 half, area 1 is the box [16, 48) × [0, 32) in image 1 (area image = box, 1 px per
    /// pixel, 4×4 patches of 8 px). Pixel x of area 0 lands at x + 16, inside [16, 48) for all x
    /// in [0, 32): every patch is positive. The reverse field (shift −16) maps area-1 pixels
    /// x ∈ [16, 48) to [0, 32): all inside area 0. Shrinking area 0's target box to [16, 32) keeps
    /// only area-0 columns x ∈ [0, 16), i.e. the left two patch columns.
    #[test]
    fn patch_labels_on_a_shift() {
        let size = Size::new(64, 32);
        let h = Homography::scale_offset(1.0, 1.0, 16.0, 0.0);
        let field = CorrespondenceField::from_homography(&h, size, size);
        let a0 = BoxF::new(0.0, 0.0, 32.0, 32.0);
        let a1 = BoxF::new(16.0, 0.0, 48.0, 32.0);
        let l = patch_labels(&field, &a0, &a1, 32, 4, 0.6);
        assert!(l.labels.iter().all(|&x| x == 1.0));
        assert!((l.coverage - 1.0).abs() < 1e-6);

        let narrow = BoxF::new(16.0, 0.0, 32.0, 32.0);
        let l = patch_labels(&field, &a0, &narrow, 32, 4, 0.6);
        for row in 0..4 {
            assert_eq!(&l.labels[row * 4..row * 4 + 4], &[1.0, 1.0, 0.0, 0.0]);
        }
        assert!((l.coverage - 0.5).abs() < 1e-6);

        // Target box cutting patch column 2 at 3/8 (x ∈ [16, 35) ← area x ∈ [0, 19)): column 2
        // has 3 of 8 columns covered (37.5 % ≤ 60 %), so it stays negative.
        let cut = BoxF::new(16.0, 0.0, 35.0, 32.0);
        let l = patch_labels(&field, &a0, &cut, 32, 4, 0.6);
        assert_eq!(&l.labels[0..4], &[1.0, 1.0, 0.0, 0.0]);
        // And at 6/8 (x ∈ [16, 38) ← [0, 22)) it turns positive (75 % > 60 %).
        let cut = BoxF::new(16.0, 0.0, 38.0, 32.0);
        let l = patch_labels(&field, &a0, &cut, 32, 4, 0.6);
        assert_eq!(&l.labels[0..4], &[1.0, 1.0, 1.0, 0.0]);
    }

    #[test]
    fn depth_field_with_identity_pose_is_identity() {
        let size = Size::new(8, 6);
        let cam = PosedCamera {
            intrinsics: [10.0, 10.0, 3.5, 2.5],
            world_from_camera_r: quaternion_to_matrix([0.0, 0.0, 0.0, 1.0]),
            world_from_camera_t: [0.0, 0.0, 0.0],
        };
        let depth = vec![2.0f32; 48];
        let f = field_from_depth(&depth, &depth, size, &cam, &cam, 0.05);
        for y in 0..6u32 {
            for x in 0..8u32 {
                let (u, v) = f.lookup(x as f32 + 0.5, y as f32 + 0.5).unwrap();
                assert!((u - x as f32 - 0.5).abs() < 1e-4 && (v - y as f32 - 0.5).abs() < 1e-4);
            }
        }
        // Rotation by 90° about z keeps the quaternion's matrix orthonormal.
        let r = quaternion_to_matrix([
            0.0,
            0.0,
            std::f64::consts::FRAC_1_SQRT_2,
            std::f64::consts::FRAC_1_SQRT_2,
        ]);
        assert!((r[0][1] + 1.0).abs() < 1e-12 && (r[1][0] - 1.0).abs() < 1e-12);
    }
}
