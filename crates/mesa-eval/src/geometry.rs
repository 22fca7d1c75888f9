//! Small fixed-size linear algebra (f64), pinhole intrinsics and rigid transforms.
//! [`homography_from_four_points`]: the homography through four point correspondences.

use serde::{Deserialize, Serialize};

/// A 3-vector.
pub type Vec3 = [f64; 3];

/// Dot product.
pub fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Cross product.
pub fn cross(a: Vec3, b: Vec3) -> Vec3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Euclidean norm.
pub fn norm(a: Vec3) -> f64 {
    dot(a, a).sqrt()
}

/// A row-major 3×3 matrix.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Mat3(pub [[f64; 3]; 3]);

impl Mat3 {
    /// The identity.
    pub const IDENTITY: Mat3 = Mat3([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
    /// All zeros.
    pub const ZERO: Mat3 = Mat3([[0.0; 3]; 3]);

    /// From 9 row-major values.
    pub fn from_row_major(v: [f64; 9]) -> Mat3 {
        Mat3([[v[0], v[1], v[2]], [v[3], v[4], v[5]], [v[6], v[7], v[8]]])
    }
    /// The 9 row-major values.
    pub fn to_row_major(&self) -> [f64; 9] {
        let m = &self.0;
        [
            m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2],
        ]
    }
    /// Transpose.
    pub fn transpose(&self) -> Mat3 {
        let m = &self.0;
        Mat3(std::array::from_fn(|i| std::array::from_fn(|j| m[j][i])))
    }
    /// Matrix product `self · other`.
    pub fn mul(&self, other: &Mat3) -> Mat3 {
        let (a, b) = (&self.0, &other.0);
        Mat3(std::array::from_fn(|i| {
            std::array::from_fn(|j| a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j])
        }))
    }
    /// Matrix-vector product.
    pub fn apply(&self, v: Vec3) -> Vec3 {
        let m = &self.0;
        std::array::from_fn(|i| m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2])
    }
    /// Scaled by `s`.
    pub fn scale(&self, s: f64) -> Mat3 {
        Mat3(self.0.map(|r| r.map(|v| v * s)))
    }
    /// Element-wise sum.
    pub fn add(&self, other: &Mat3) -> Mat3 {
        Mat3(std::array::from_fn(|i| {
            std::array::from_fn(|j| self.0[i][j] + other.0[i][j])
        }))
    }
    /// Determinant.
    pub fn det(&self) -> f64 {
        let m = &self.0;
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    }
    /// Trace.
    pub fn trace(&self) -> f64 {
        self.0[0][0] + self.0[1][1] + self.0[2][2]
    }
    /// Frobenius norm.
    pub fn frobenius(&self) -> f64 {
        self.0.iter().flatten().map(|v| v * v).sum::<f64>().sqrt()
    }
    /// Inverse, or `None` when (numerically) singular.
    pub fn inverse(&self) -> Option<Mat3> {
        let d = self.det();
        if !d.is_finite() || d.abs() < 1e-300 || d.abs() < 1e-14 * self.frobenius().powi(3) {
            return None;
        }
        let m = &self.0;
        let c = |r0: usize, r1: usize, c0: usize, c1: usize| {
            m[r0][c0] * m[r1][c1] - m[r0][c1] * m[r1][c0]
        };
        let adj = Mat3([
            [c(1, 2, 1, 2), -c(0, 2, 1, 2), c(0, 1, 1, 2)],
            [-c(1, 2, 0, 2), c(0, 2, 0, 2), -c(0, 1, 0, 2)],
            [c(1, 2, 0, 1), -c(0, 2, 0, 1), c(0, 1, 0, 1)],
        ]);
        Some(adj.scale(1.0 / d))
    }
    /// The skew-symmetric cross-product matrix `[v]×` (so `[v]× w = v × w`).
    pub fn skew(v: Vec3) -> Mat3 {
        Mat3([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    }
    /// Rotation about a unit `axis` by `angle_rad` (Rodrigues).
    pub fn rotation_axis_angle(axis: Vec3, angle_rad: f64) -> Mat3 {
        let n = norm(axis);
        if n == 0.0 {
            return Mat3::IDENTITY;
        }
        let k = axis.map(|v| v / n);
        let kx = Mat3::skew(k);
        Mat3::IDENTITY
            .add(&kx.scale(angle_rad.sin()))
            .add(&kx.mul(&kx).scale(1.0 - angle_rad.cos()))
    }
    /// Rotation matrix of a unit quaternion `(qx, qy, qz, qw)` (normalised first).
    pub fn from_quaternion(qx: f64, qy: f64, qz: f64, qw: f64) -> Option<Mat3> {
        let n = (qx * qx + qy * qy + qz * qz + qw * qw).sqrt();
        if !n.is_finite() || n < 1e-12 {
            return None;
        }
        let (x, y, z, w) = (qx / n, qy / n, qz / n, qw / n);
        Some(Mat3([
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
        ]))
    }
    /// Column `j`.
    pub fn col(&self, j: usize) -> Vec3 {
        [self.0[0][j], self.0[1][j], self.0[2][j]]
    }
}

/// Angle of a rotation matrix in degrees: `arccos((tr R − 1)/2)`, argument clipped to [−1, 1].
pub fn rotation_angle_deg(r: &Mat3) -> f64 {
    ((r.trace() - 1.0) / 2.0)
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

/// Pinhole intrinsics `fx, fy, cx, cy` in the **OpenCV convention** (the centre of pixel (0, 0)
/// is at (0, 0)), as every dataset stores them.
///
/// Points passed to [`Intrinsics::normalise`] are in the mesa-core image frame (centre of pixel
/// (0, 0) at (0.5, 0.5)); the half-pixel shift is applied there and in [`Intrinsics::project`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x (OpenCV convention).
    pub cx: f64,
    /// Principal point y (OpenCV convention).
    pub cy: f64,
}

impl Intrinsics {
    /// New intrinsics.
    pub const fn new(fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Self { fx, fy, cx, cy }
    }
    /// From a 3×3 K matrix (skew ignored).
    pub fn from_matrix(k: &Mat3) -> Self {
        Self::new(k.0[0][0], k.0[1][1], k.0[0][2], k.0[1][2])
    }
    /// The 3×3 K matrix.
    pub fn matrix(&self) -> Mat3 {
        Mat3([
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ])
    }
    /// Finite with non-zero focal lengths.
    pub fn is_valid(&self) -> bool {
        [self.fx, self.fy, self.cx, self.cy]
            .iter()
            .all(|v| v.is_finite())
            && self.fx != 0.0
            && self.fy != 0.0
    }
    /// Image-frame point (mesa-core convention) → normalised camera coordinates `(X/Z, Y/Z)`.
    pub fn normalise(&self, x_in_image: f64, y_in_image: f64) -> (f64, f64) {
        (
            (x_in_image - 0.5 - self.cx) / self.fx,
            (y_in_image - 0.5 - self.cy) / self.fy,
        )
    }
    /// Camera-frame point → image-frame point (mesa-core convention); `None` behind the camera.
    pub fn project(&self, p_in_camera: Vec3) -> Option<(f64, f64)> {
        if p_in_camera[2] <= 1e-12 {
            return None;
        }
        Some((
            self.fx * p_in_camera[0] / p_in_camera[2] + self.cx + 0.5,
            self.fy * p_in_camera[1] / p_in_camera[2] + self.cy + 0.5,
        ))
    }
    /// Image-frame point with depth `z` → camera-frame point.
    pub fn back_project(&self, x_in_image: f64, y_in_image: f64, z: f64) -> Vec3 {
        let (u, v) = self.normalise(x_in_image, y_in_image);
        [u * z, v * z, z]
    }
    /// Scaled for an image resized by `(sx, sy)` (pixel-centre-consistent: the image frame maps
    /// `x' = sx·x`).
    pub fn scaled(&self, sx: f64, sy: f64) -> Intrinsics {
        Intrinsics::new(
            self.fx * sx,
            self.fy * sy,
            (self.cx + 0.5) * sx - 0.5,
            (self.cy + 0.5) * sy - 0.5,
        )
    }
}

/// A rigid transform `p_to = R · p_from + t`. Name bindings `<to>_from_<from>`
/// (`cam1_from_cam0` is T_1←0).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RigidTransform {
    /// Rotation R.
    pub rotation: Mat3,
    /// Translation t.
    pub translation: Vec3,
}

impl RigidTransform {
    /// The identity transform.
    pub const IDENTITY: RigidTransform = RigidTransform {
        rotation: Mat3::IDENTITY,
        translation: [0.0; 3],
    };
    /// From R and t.
    pub fn new(rotation: Mat3, translation: Vec3) -> Self {
        Self {
            rotation,
            translation,
        }
    }
    /// From a row-major 4×4 matrix (last row ignored).
    pub fn from_matrix4(m: &[f64; 16]) -> Self {
        Self::new(
            Mat3([[m[0], m[1], m[2]], [m[4], m[5], m[6]], [m[8], m[9], m[10]]]),
            [m[3], m[7], m[11]],
        )
    }
    /// Row-major 4×4 matrix.
    pub fn to_matrix4(&self) -> [f64; 16] {
        let r = &self.rotation.0;
        let t = &self.translation;
        [
            r[0][0], r[0][1], r[0][2], t[0], r[1][0], r[1][1], r[1][2], t[1], r[2][0], r[2][1],
            r[2][2], t[2], 0.0, 0.0, 0.0, 1.0,
        ]
    }
    /// Applies the transform to a point.
    pub fn apply(&self, p: Vec3) -> Vec3 {
        let q = self.rotation.apply(p);
        [
            q[0] + self.translation[0],
            q[1] + self.translation[1],
            q[2] + self.translation[2],
        ]
    }
    /// The inverse transform (R is assumed orthonormal).
    pub fn inverse(&self) -> RigidTransform {
        let rt = self.rotation.transpose();
        let t = rt.apply(self.translation);
        RigidTransform::new(rt, [-t[0], -t[1], -t[2]])
    }
    /// `self ∘ other` (apply `other` first): `a_from_c = a_from_b.compose(&b_from_c)`.
    pub fn compose(&self, other: &RigidTransform) -> RigidTransform {
        let r = self.rotation.mul(&other.rotation);
        let t = self.apply(other.translation);
        RigidTransform::new(r, t)
    }
    /// Relative pose `T_j←i = P_j⁻¹ · P_i` of frame j from frame i, given camera-to-world poses.
    pub fn relative_from_camera_to_world(world_from_cam_i: &Self, world_from_cam_j: &Self) -> Self {
        world_from_cam_j.inverse().compose(world_from_cam_i)
    }
    /// The essential matrix `E = [t]× R` of this relative pose (`x1ᵀ E x0 = 0`).
    pub fn essential(&self) -> Mat3 {
        Mat3::skew(self.translation).mul(&self.rotation)
    }
}

/// The homography taking the four `src` points to the four `dst` points (direct linear
/// transform with `h₃₃ = 1`, solved by Gauss–Jordan elimination with partial pivoting), in
/// whatever frame the points are given. `None` when the points are degenerate (three collinear).
pub fn homography_from_four_points(src: [(f64, f64); 4], dst: [(f64, f64); 4]) -> Option<Mat3> {
    let mut a = [[0.0f64; 9]; 8];
    for k in 0..4 {
        let (x, y) = src[k];
        let (u, v) = dst[k];
        a[2 * k] = [x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y, u];
        a[2 * k + 1] = [0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y, v];
    }
    // The 8×8 system, last column = right-hand side.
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
    Some(Mat3::from_row_major(h))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_and_compose() {
        let r = Mat3::rotation_axis_angle([0.3, -1.0, 0.2], 0.7);
        let t = RigidTransform::new(r, [1.0, -2.0, 0.5]);
        let id = t.compose(&t.inverse());
        for i in 0..3 {
            for j in 0..3 {
                let e = if i == j { 1.0 } else { 0.0 };
                assert!((id.rotation.0[i][j] - e).abs() < 1e-12);
            }
            assert!(id.translation[i].abs() < 1e-12);
        }
        let m = r.inverse().unwrap().mul(&r);
        assert!((m.trace() - 3.0).abs() < 1e-12);
        assert!((rotation_angle_deg(&r) - 0.7f64.to_degrees()).abs() < 1e-9);
        assert!((r.det() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn quaternion_matches_axis_angle() {
        let ang: f64 = 0.9;
        let axis = [0.0, 0.6, 0.8];
        let q = [
            axis[0] * (ang / 2.0).sin(),
            axis[1] * (ang / 2.0).sin(),
            axis[2] * (ang / 2.0).sin(),
            (ang / 2.0).cos(),
        ];
        let a = Mat3::from_quaternion(q[0], q[1], q[2], q[3]).unwrap();
        let b = Mat3::rotation_axis_angle(axis, ang);
        for i in 0..3 {
            for j in 0..3 {
                assert!((a.0[i][j] - b.0[i][j]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn four_point_homography_maps_the_points_and_rejects_collinear_ones() {
        let src = [(0.0, 0.0), (100.0, 0.0), (100.0, 80.0), (0.0, 80.0)];
        let dst = [(10.0, 5.0), (120.0, -3.0), (90.0, 95.0), (-4.0, 70.0)];
        let h = homography_from_four_points(src, dst).unwrap();
        let map = |m: &Mat3, (x, y): (f64, f64)| {
            let p = m.apply([x, y, 1.0]);
            (p[0] / p[2], p[1] / p[2])
        };
        for (s, d) in src.iter().zip(&dst) {
            let (u, v) = map(&h, *s);
            assert!((u - d.0).abs() < 1e-6 && (v - d.1).abs() < 1e-6);
        }
        assert_eq!(h.0[2][2], 1.0);
        let (x, y) = map(&h.inverse().unwrap(), map(&h, (37.0, 21.0)));
        assert!((x - 37.0).abs() < 1e-6 && (y - 21.0).abs() < 1e-6);
        // A pure shift is found exactly.
        let shifted = src.map(|(x, y)| (x + 16.0, y - 2.0));
        let t = homography_from_four_points(src, shifted).unwrap();
        assert!(t
            .to_row_major()
            .iter()
            .zip([1.0, 0.0, 16.0, 0.0, 1.0, -2.0, 0.0, 0.0, 1.0])
            .all(|(a, b)| (a - b).abs() < 1e-12));
        let collinear = [(0.0, 0.0), (1.0, 1.0), (2.0, 2.0), (3.0, 3.0)];
        assert!(homography_from_four_points(collinear, dst).is_none());
    }

    #[test]
    fn intrinsics_round_trip_and_scaling() {
        let k = Intrinsics::new(500.0, 510.0, 319.5, 239.5);
        let p = k.back_project(100.25, 50.5, 3.0);
        let (x, y) = k.project(p).unwrap();
        assert!((x - 100.25).abs() < 1e-9 && (y - 50.5).abs() < 1e-9);
        // the image centre stays the image centre after a resize by 2
        let k2 = k.scaled(2.0, 2.0);
        let (u, v) = k2.normalise(640.0, 480.0);
        assert!(u.abs() < 1e-12 && v.abs() < 1e-12);
    }
}
