//! The ray caster: per pixel colour (RGB8), depth (metres along the optical axis) and the id of
//! the surface hit. One ray per pixel, through the pixel centre `(i + 0.5, j + 0.5)`.

use mesa_core::{RgbImage, Size};
use serde::{Deserialize, Serialize};

use mesa_geometry::{Intrinsics, RigidTransform, Vec3};

use crate::pinhole;
use crate::scene::{Scene, ROOM_FACES};
use crate::texture::{PhotoSet, Rgb};

/// Lambert shading with an ambient term and one point light.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Lighting {
    /// Light position, world frame.
    pub light_position: Vec3,
    /// Ambient term (fraction of the albedo seen without direct light).
    pub ambient: f64,
    /// Diffuse gain.
    pub diffuse: f64,
    /// Light colour (multiplies both terms).
    pub tint: Rgb,
}

impl Lighting {
    /// A neutral light at `light_position`.
    pub fn neutral(light_position: Vec3) -> Lighting {
        Lighting {
            light_position,
            ambient: 0.45,
            diffuse: 0.65,
            tint: [1.0, 1.0, 1.0],
        }
    }
}

/// A camera: intrinsics, image size, pose `world_from_camera`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// Image size in pixels.
    pub size: Size,
    /// Intrinsics `K` (OpenCV convention in memory; on file with the corner-origin principal
    /// point, as mesa-synth has always written it).
    #[serde(with = "mesa_geometry::corner_origin_serde")]
    pub intrinsics: Intrinsics,
    /// Pose: camera frame → world frame.
    pub world_from_camera: RigidTransform,
}

/// A row-major raster of one value per pixel of an image, the default (0) meaning none:
/// [`DepthMap`] and [`IdMap`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Raster<T> {
    size: Size,
    values: Vec<T>,
}

/// A depth map in metres along the optical axis (`z` of the camera frame); 0 = no depth.
pub type DepthMap = Raster<f32>;

/// A per-pixel id raster (surface or object ids; 0 = nothing).
pub type IdMap = Raster<u32>;

impl<T: Copy + Default> Raster<T> {
    /// Wraps row-major values (length `width·height`).
    pub fn from_raw(size: Size, values: Vec<T>) -> Result<Self, mesa_core::CoreError> {
        if values.len() != size.area() {
            return Err(mesa_core::CoreError::BufferSize {
                got: values.len(),
                width: size.width,
                height: size.height,
            });
        }
        Ok(Raster { size, values })
    }
    /// Size in pixels.
    pub fn size(&self) -> Size {
        self.size
    }
    /// Value at pixel `(x, y)`; 0 outside.
    pub fn get(&self, x: u32, y: u32) -> T {
        if x >= self.size.width || y >= self.size.height {
            return T::default();
        }
        self.values[y as usize * self.size.width as usize + x as usize]
    }
    /// The row-major values.
    pub fn as_slice(&self) -> &[T] {
        &self.values
    }
}

impl IdMap {
    /// The largest id present.
    pub fn max_id(&self) -> u32 {
        self.values.iter().copied().max().unwrap_or(0)
    }
    /// Maps every id through `f`.
    pub fn map(&self, f: impl Fn(u32) -> u32) -> IdMap {
        IdMap {
            size: self.size,
            values: self.values.iter().map(|&i| f(i)).collect(),
        }
    }
}

/// One rendered view.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderedView {
    /// Colour image.
    pub colour: RgbImage,
    /// Depth in metres along the optical axis.
    pub depth: DepthMap,
    /// Surface id per pixel (see [`crate::scene`] for the id scheme).
    pub surface_ids: IdMap,
    /// Object id per pixel (room faces count as objects 1–6).
    pub object_ids: IdMap,
}

/// What to compute per pixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RenderMode {
    /// Colour, depth and ids.
    Full,
    /// Depth and ids only (no texturing; used for co-visibility tests at low resolution).
    GeometryOnly,
}

/// Screen-space bounds of one object: pixel rows/columns outside them cannot hit it.
#[derive(Debug, Clone, Copy)]
struct ScreenBounds {
    x0: i64,
    x1: i64,
    y0: i64,
    y1: i64,
}

fn screen_bounds(scene: &Scene, k: usize, cam: &Camera) -> ScreenBounds {
    let everything = ScreenBounds {
        x0: i64::MIN,
        x1: i64::MAX,
        y0: i64::MIN,
        y1: i64::MAX,
    };
    let camera_from_world = cam.world_from_camera.inverse();
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for c in scene.objects[k].corners() {
        let p = camera_from_world.apply(c);
        // A corner near or behind the camera plane: its projection bounds nothing.
        if p.z < 1e-3 {
            return everything;
        }
        let Some((u, v)) = pinhole::project(&cam.intrinsics, p) else {
            return everything;
        };
        x0 = x0.min(u);
        x1 = x1.max(u);
        y0 = y0.min(v);
        y1 = y1.max(v);
    }
    // Pixel i's centre is i + 0.5: it can only be inside [x0, x1] when floor(x0 - 0.5) <= i.
    ScreenBounds {
        x0: (x0 - 0.5).floor() as i64 - 1,
        x1: (x1 - 0.5).ceil() as i64 + 1,
        y0: (y0 - 0.5).floor() as i64 - 1,
        y1: (y1 - 0.5).ceil() as i64 + 1,
    }
}

/// Renders `scene` seen by `cam` (single-threaded).
pub fn render_view(
    scene: &Scene,
    cam: &Camera,
    lighting: &Lighting,
    photos: &PhotoSet,
    mode: RenderMode,
) -> RenderedView {
    let _span =
        tracing::info_span!("render_view", w = cam.size.width, h = cam.size.height).entered();
    let (w, h) = (cam.size.width as usize, cam.size.height as usize);
    let mut colour = vec![
        0u8;
        if mode == RenderMode::Full {
            3 * w * h
        } else {
            0
        }
    ];
    let mut depth = vec![0f32; w * h];
    let mut surface_ids = vec![0u32; w * h];

    let bounds: Vec<ScreenBounds> = (0..scene.objects.len())
        .map(|k| screen_bounds(scene, k, cam))
        .collect();
    // Per object: yaw rotation and the camera centre in the box frame (constant per view).
    let origin = cam.world_from_camera.translation;
    let locals: Vec<(f64, f64, Vec3, Vec3)> = scene
        .objects
        .iter()
        .map(|o| {
            let (s, c) = o.yaw.sin_cos();
            (s, c, o.to_local(origin), o.half)
        })
        .collect();
    let rot = cam.world_from_camera.rotation;
    let k = cam.intrinsics;
    let mut row_objects: Vec<usize> = Vec::with_capacity(scene.objects.len());

    for y in 0..h {
        row_objects.clear();
        row_objects.extend(
            (0..scene.objects.len())
                .filter(|&i| bounds[i].y0 <= y as i64 && y as i64 <= bounds[i].y1),
        );
        for x in 0..w {
            // Bit for bit `(x + 0.5 − cx_corner) / fx`: see `pinhole`.
            let ray_in_camera = k.ray(x as f64 + 0.5, y as f64 + 0.5);
            let dir = rot.apply(ray_in_camera);
            let Some(mut best) = scene.cast_room(origin, dir) else {
                continue;
            };
            for &i in &row_objects {
                let b = &bounds[i];
                if (x as i64) < b.x0 || (x as i64) > b.x1 {
                    continue;
                }
                let (s, c, ol, half) = locals[i];
                let dl = Vec3::new(c * dir.x + s * dir.y, -s * dir.x + c * dir.y, dir.z);
                if let Some((t, face)) = crate::scene::slab_entry(ol, dl, half, 1e-6) {
                    if t < best.t {
                        best.t = t;
                        best.surface_id = ROOM_FACES + 1 + 6 * i as u32 + face;
                    }
                }
            }
            let idx = y * w + x;
            depth[idx] = best.t as f32;
            surface_ids[idx] = best.surface_id;
            if mode == RenderMode::Full {
                let p = origin + dir * best.t;
                let rgb = shade(scene, best.surface_id, p, lighting, photos);
                colour[3 * idx..3 * idx + 3].copy_from_slice(&rgb);
            }
        }
    }
    let size = cam.size;
    let surface_ids = IdMap {
        size,
        values: surface_ids,
    };
    let object_ids = surface_ids.map(Scene::object_of_surface);
    RenderedView {
        colour: if mode == RenderMode::Full {
            RgbImage::from_raw(size.width, size.height, colour)
                .unwrap_or_else(|_| RgbImage::black(size.width, size.height))
        } else {
            RgbImage::black(0, 0)
        },
        depth: DepthMap {
            size,
            values: depth,
        },
        surface_ids,
        object_ids,
    }
}

/// `image` blurred by a Gaussian of `sigma_px` pixels per channel (separable, clamped borders:
/// mesa-segment's [`mesa_segment::gaussian_blur`]); values rounded back to 8 bits. Sigmas
/// below 0.01 px leave the image as it is.
pub fn blur_colour(image: &RgbImage, sigma_px: f64) -> RgbImage {
    let size = image.size();
    let n = size.area();
    let raw = image.as_raw();
    let mut out = vec![0u8; 3 * n];
    for c in 0..3 {
        let plane: Vec<f32> = raw.iter().skip(c).step_by(3).map(|&v| v as f32).collect();
        let blurred = mesa_segment::gaussian_blur(&plane, size, sigma_px as f32);
        for (i, v) in blurred.into_iter().enumerate() {
            out[3 * i + c] = (v + 0.5).clamp(0.0, 255.0) as u8;
        }
    }
    RgbImage::from_raw(size.width, size.height, out).unwrap_or_else(|_| image.clone())
}

/// Colour of surface point `p` (world frame) under `lighting`.
fn shade(
    scene: &Scene,
    surface_id: u32,
    p: Vec3,
    lighting: &Lighting,
    photos: &PhotoSet,
) -> [u8; 3] {
    let (Some(frame), Some(tex)) = (scene.surface_frame(surface_id), scene.texture(surface_id))
    else {
        return [0, 0, 0];
    };
    let rel = p - frame.origin;
    let albedo = tex.albedo(rel.dot(frame.tangent_u), rel.dot(frame.tangent_v), photos);
    let to_light = lighting.light_position - p;
    let dist = to_light.norm().max(1e-6);
    let lambert = (frame.normal.dot(to_light) / dist).max(0.0);
    // Mild falloff so that far walls are a little darker (plausible, and breaks uniformity).
    let falloff = 1.0 / (1.0 + 0.04 * dist * dist);
    let gain = lighting.ambient + lighting.diffuse * lambert * falloff;
    let mut out = [0u8; 3];
    for c in 0..3 {
        let v = albedo[c] * gain * lighting.tint[c];
        out[c] = (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
    }
    out
}
