//! Small `f64` vector maths: [`Vec3`], [`Mat3`], rigid transforms and pinhole intrinsics.
//!
//! Conventions (OpenCV-like): a camera looks along its +z axis, x points right and y down in the
//! image. A [`RigidTransform`] named `b_from_a` maps coordinates of frame `a` into frame `b`
//! (`p_b = R·p_a + t`); camera poses are `world_from_camera`.

use serde::{Deserialize, Serialize};

/// A 3-vector of `f64`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vec3 {
    /// x component.
    pub x: f64,
    /// y component.
    pub y: f64,
    /// z component.
    pub z: f64,
}

impl Vec3 {
    /// The zero vector.
    pub const ZERO: Vec3 = Vec3::new(0.0, 0.0, 0.0);
    /// A vector from its components.
    pub const fn new(x: f64, y: f64, z: f64) -> Self {
        Self { x, y, z }
    }
    /// Dot product.
    pub fn dot(self, o: Vec3) -> f64 {
        self.x * o.x + self.y * o.y + self.z * o.z
    }
    /// Cross product.
    pub fn cross(self, o: Vec3) -> Vec3 {
        Vec3::new(
            self.y * o.z - self.z * o.y,
            self.z * o.x - self.x * o.z,
            self.x * o.y - self.y * o.x,
        )
    }
    /// Euclidean norm.
    pub fn norm(self) -> f64 {
        self.dot(self).sqrt()
    }
    /// The unit vector along `self` (the zero vector stays zero).
    pub fn normalized(self) -> Vec3 {
        let n = self.norm();
        if n > 0.0 {
            self * (1.0 / n)
        } else {
            self
        }
    }
    /// Component `i` (0 = x, 1 = y, 2 = z; anything else gives z).
    pub fn axis(self, i: usize) -> f64 {
        match i {
            0 => self.x,
            1 => self.y,
            _ => self.z,
        }
    }
    /// Component-wise product.
    pub fn mul_elem(self, o: Vec3) -> Vec3 {
        Vec3::new(self.x * o.x, self.y * o.y, self.z * o.z)
    }
    /// Whether all components are finite.
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.z.is_finite()
    }
}

impl std::ops::Add for Vec3 {
    type Output = Vec3;
    fn add(self, o: Vec3) -> Vec3 {
        Vec3::new(self.x + o.x, self.y + o.y, self.z + o.z)
    }
}
impl std::ops::Sub for Vec3 {
    type Output = Vec3;
    fn sub(self, o: Vec3) -> Vec3 {
        Vec3::new(self.x - o.x, self.y - o.y, self.z - o.z)
    }
}
impl std::ops::Mul<f64> for Vec3 {
    type Output = Vec3;
    fn mul(self, s: f64) -> Vec3 {
        Vec3::new(self.x * s, self.y * s, self.z * s)
    }
}
impl std::ops::Neg for Vec3 {
    type Output = Vec3;
    fn neg(self) -> Vec3 {
        Vec3::new(-self.x, -self.y, -self.z)
    }
}

/// A row-major 3×3 matrix.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Mat3(pub [[f64; 3]; 3]);

impl Mat3 {
    /// The identity.
    pub const IDENTITY: Mat3 = Mat3([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);

    /// The matrix whose columns are `a`, `b`, `c`.
    pub fn from_columns(a: Vec3, b: Vec3, c: Vec3) -> Mat3 {
        Mat3([[a.x, b.x, c.x], [a.y, b.y, c.y], [a.z, b.z, c.z]])
    }
    /// Column `j`.
    pub fn column(&self, j: usize) -> Vec3 {
        Vec3::new(self.0[0][j], self.0[1][j], self.0[2][j])
    }
    /// Rotation by `angle` radians about the unit axis `axis` (Rodrigues).
    pub fn from_axis_angle(axis: Vec3, angle: f64) -> Mat3 {
        let a = axis.normalized();
        let (s, c) = angle.sin_cos();
        let t = 1.0 - c;
        Mat3([
            [
                t * a.x * a.x + c,
                t * a.x * a.y - s * a.z,
                t * a.x * a.z + s * a.y,
            ],
            [
                t * a.x * a.y + s * a.z,
                t * a.y * a.y + c,
                t * a.y * a.z - s * a.x,
            ],
            [
                t * a.x * a.z - s * a.y,
                t * a.y * a.z + s * a.x,
                t * a.z * a.z + c,
            ],
        ])
    }
    /// Rotation by `yaw` radians about the world z axis.
    pub fn rot_z(yaw: f64) -> Mat3 {
        let (s, c) = yaw.sin_cos();
        Mat3([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    }
    /// Matrix–vector product.
    pub fn mul_vec(&self, v: Vec3) -> Vec3 {
        let m = &self.0;
        Vec3::new(
            m[0][0] * v.x + m[0][1] * v.y + m[0][2] * v.z,
            m[1][0] * v.x + m[1][1] * v.y + m[1][2] * v.z,
            m[2][0] * v.x + m[2][1] * v.y + m[2][2] * v.z,
        )
    }
    /// Matrix product `self · o`.
    pub fn mul_mat(&self, o: &Mat3) -> Mat3 {
        let mut r = [[0.0; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..3).map(|k| self.0[i][k] * o.0[k][j]).sum();
            }
        }
        Mat3(r)
    }
    /// Transpose (the inverse of a rotation).
    pub fn transpose(&self) -> Mat3 {
        let m = &self.0;
        Mat3([
            [m[0][0], m[1][0], m[2][0]],
            [m[0][1], m[1][1], m[2][1]],
            [m[0][2], m[1][2], m[2][2]],
        ])
    }
    /// The rotation angle in radians of a rotation matrix (from its trace), in `[0, π]`.
    pub fn rotation_angle(&self) -> f64 {
        let tr = self.0[0][0] + self.0[1][1] + self.0[2][2];
        ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos()
    }
}

/// A rigid transform `b_from_a`: `p_b = rotation · p_a + translation`.
///
/// Serialises as its 4×4 homogeneous matrix (row-major, last row `[0, 0, 0, 1]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidTransform {
    /// Rotation part.
    pub rotation: Mat3,
    /// Translation part (the origin of `a` expressed in `b`).
    pub translation: Vec3,
}

impl RigidTransform {
    /// The identity.
    pub const IDENTITY: RigidTransform = RigidTransform {
        rotation: Mat3::IDENTITY,
        translation: Vec3::ZERO,
    };

    /// From rotation and translation.
    pub fn new(rotation: Mat3, translation: Vec3) -> Self {
        Self {
            rotation,
            translation,
        }
    }
    /// Maps a point of frame `a` into frame `b`.
    pub fn apply(&self, p: Vec3) -> Vec3 {
        self.rotation.mul_vec(p) + self.translation
    }
    /// Maps a direction (no translation).
    pub fn apply_dir(&self, d: Vec3) -> Vec3 {
        self.rotation.mul_vec(d)
    }
    /// The inverse `a_from_b`.
    pub fn inverse(&self) -> RigidTransform {
        let rt = self.rotation.transpose();
        RigidTransform {
            rotation: rt,
            translation: -rt.mul_vec(self.translation),
        }
    }
    /// Composition: `c_from_a = c_from_b.compose(&b_from_a)` (apply `b_from_a` first).
    pub fn compose(&self, b_from_a: &RigidTransform) -> RigidTransform {
        RigidTransform {
            rotation: self.rotation.mul_mat(&b_from_a.rotation),
            translation: self.rotation.mul_vec(b_from_a.translation) + self.translation,
        }
    }
    /// The 4×4 homogeneous matrix, row-major.
    pub fn to_matrix(&self) -> [[f64; 4]; 4] {
        let r = &self.rotation.0;
        let t = self.translation;
        [
            [r[0][0], r[0][1], r[0][2], t.x],
            [r[1][0], r[1][1], r[1][2], t.y],
            [r[2][0], r[2][1], r[2][2], t.z],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }
    /// From a 4×4 homogeneous matrix (the last row is not checked).
    pub fn from_matrix(m: &[[f64; 4]; 4]) -> RigidTransform {
        RigidTransform {
            rotation: Mat3([
                [m[0][0], m[0][1], m[0][2]],
                [m[1][0], m[1][1], m[1][2]],
                [m[2][0], m[2][1], m[2][2]],
            ]),
            translation: Vec3::new(m[0][3], m[1][3], m[2][3]),
        }
    }
    /// A camera pose `world_from_camera` at `eye` looking at `target`, with the world `up`
    /// direction appearing upwards in the image (camera y down), then rolled by `roll` radians
    /// about the optical axis. `None` when `target == eye` or the view direction is parallel
    /// to `up`.
    pub fn look_at(eye: Vec3, target: Vec3, up: Vec3, roll: f64) -> Option<RigidTransform> {
        let forward = (target - eye).normalized();
        let right = forward.cross(up);
        if forward.norm() < 0.5 || right.norm() < 1e-9 {
            return None;
        }
        let right = right.normalized();
        let down = forward.cross(right);
        let rotation = Mat3::from_columns(right, down, forward)
            .mul_mat(&Mat3::from_axis_angle(Vec3::new(0.0, 0.0, 1.0), roll));
        Some(RigidTransform::new(rotation, eye))
    }
}

impl Serialize for RigidTransform {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.to_matrix().serialize(s)
    }
}

impl<'de> Deserialize<'de> for RigidTransform {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let m = <[[f64; 4]; 4]>::deserialize(d)?;
        Ok(RigidTransform::from_matrix(&m))
    }
}

/// Pinhole intrinsics in the mesa-core image frame: a camera point `(x, y, z)` projects to the
/// continuous image coordinate `(fx·x/z + cx, fy·y/z + cy)`, where pixel `(i, j)` covers
/// `[i, i+1) × [j, j+1)` (its centre is `(i + 0.5, j + 0.5)`). OpenCV puts pixel centres on
/// integers: its `cx`, `cy` are ours minus 0.5 ([`Intrinsics::to_opencv`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length along x, in pixels.
    pub fx: f64,
    /// Focal length along y, in pixels.
    pub fy: f64,
    /// Principal point x (continuous image coordinate).
    pub cx: f64,
    /// Principal point y (continuous image coordinate).
    pub cy: f64,
}

impl Intrinsics {
    /// Square pixels, principal point at the image centre, horizontal field of view `hfov_deg`.
    pub fn from_hfov(width: u32, height: u32, hfov_deg: f64) -> Intrinsics {
        let f = width as f64 / 2.0 / (hfov_deg.to_radians() / 2.0).tan();
        Intrinsics {
            fx: f,
            fy: f,
            cx: width as f64 / 2.0,
            cy: height as f64 / 2.0,
        }
    }
    /// The 3×3 matrix `K`, row-major.
    pub fn matrix(&self) -> [[f64; 3]; 3] {
        [
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }
    /// The same camera in OpenCV's convention (pixel centres on integers).
    pub fn to_opencv(&self) -> Intrinsics {
        Intrinsics {
            cx: self.cx - 0.5,
            cy: self.cy - 0.5,
            ..*self
        }
    }
    /// Projects a camera-frame point; `None` behind (or on) the camera plane.
    pub fn project(&self, p_in_camera: Vec3) -> Option<(f64, f64)> {
        if p_in_camera.z <= 0.0 || !p_in_camera.is_finite() {
            return None;
        }
        Some((
            self.fx * p_in_camera.x / p_in_camera.z + self.cx,
            self.fy * p_in_camera.y / p_in_camera.z + self.cy,
        ))
    }
    /// The camera-frame ray through image point `(x, y)`, scaled to `z = 1`
    /// (so the ray parameter equals the depth along the optical axis).
    pub fn ray(&self, x: f64, y: f64) -> Vec3 {
        Vec3::new((x - self.cx) / self.fx, (y - self.cy) / self.fy, 1.0)
    }
    /// The camera-frame point seen at image point `(x, y)` with depth `z` (along the axis).
    pub fn backproject(&self, x: f64, y: f64, z: f64) -> Vec3 {
        self.ray(x, y) * z
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn close(a: Vec3, b: Vec3, tol: f64) -> bool {
        (a - b).norm() <= tol
    }

    #[test]
    fn look_at_axes() {
        // Looking along +x with z up: right is -y, down is -z.
        let p = RigidTransform::look_at(
            Vec3::ZERO,
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, 0.0, 1.0),
            0.0,
        )
        .unwrap();
        assert!(close(
            p.rotation.column(0),
            Vec3::new(0.0, -1.0, 0.0),
            1e-12
        ));
        assert!(close(
            p.rotation.column(1),
            Vec3::new(0.0, 0.0, -1.0),
            1e-12
        ));
        assert!(close(p.rotation.column(2), Vec3::new(1.0, 0.0, 0.0), 1e-12));
        // A point above the target projects above the image centre (smaller y).
        let k = Intrinsics::from_hfov(640, 480, 60.0);
        let (_, y) = k
            .project(p.inverse().apply(Vec3::new(3.0, 0.0, 0.5)))
            .unwrap();
        assert!(y < 240.0);
    }

    #[test]
    fn rotation_angle_of_axis_angle() {
        let r = Mat3::from_axis_angle(Vec3::new(1.0, 2.0, 3.0), 0.7);
        assert!((r.rotation_angle() - 0.7).abs() < 1e-12);
    }

    proptest! {
        #[test]
        fn inverse_and_compose(ax in -1.0f64..1.0, ay in -1.0f64..1.0, az in 0.1f64..1.0, ang in -3.0f64..3.0,
                               tx in -5.0f64..5.0, ty in -5.0f64..5.0, tz in -5.0f64..5.0,
                               px in -5.0f64..5.0, py in -5.0f64..5.0, pz in -5.0f64..5.0) {
            let b_from_a = RigidTransform::new(Mat3::from_axis_angle(Vec3::new(ax, ay, az), ang), Vec3::new(tx, ty, tz));
            let c_from_b = RigidTransform::new(Mat3::rot_z(ang * 0.5), Vec3::new(ty, tz, tx));
            let p = Vec3::new(px, py, pz);
            prop_assert!(close(b_from_a.inverse().apply(b_from_a.apply(p)), p, 1e-9));
            let c_from_a = c_from_b.compose(&b_from_a);
            prop_assert!(close(c_from_a.apply(p), c_from_b.apply(b_from_a.apply(p)), 1e-9));
        }

        #[test]
        fn project_backproject(x in 0.0f64..640.0, y in 0.0f64..480.0, z in 0.1f64..20.0) {
            let k = Intrinsics::from_hfov(640, 480, 65.0);
            let (u, v) = k.project(k.backproject(x, y, z)).unwrap();
            prop_assert!((u - x).abs() < 1e-9 && (v - y).abs() < 1e-9);
        }
    }
}
