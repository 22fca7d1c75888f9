//! Procedural textures evaluated at texture coordinates in metres on a plane, so that the same
//! surface point has the same colour in every view.

use std::sync::Arc;

use mesa_core::RgbImage;
use serde::{Deserialize, Serialize};

/// A linear RGB colour with components in `[0, 1]`.
pub type Rgb = [f64; 3];

/// A texture of a planar surface; `(u, v)` are metres along the surface's tangent axes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Texture {
    /// Weakly textured: a base colour with a faint, low-frequency variation (painted walls).
    Plain {
        /// Base colour.
        base: Rgb,
        /// Relative brightness variation (0 = flat).
        variation: f64,
        /// Noise seed.
        seed: u32,
    },
    /// Fractal value noise mixing two colours.
    Noise {
        /// Colour at noise 0.
        a: Rgb,
        /// Colour at noise 1.
        b: Rgb,
        /// Feature size of the lowest octave, metres.
        scale_m: f64,
        /// Number of octaves.
        octaves: u32,
        /// Noise seed.
        seed: u32,
    },
    /// A checkerboard (tiles) with per-tile colour jitter.
    Checker {
        /// First colour.
        a: Rgb,
        /// Second colour.
        b: Rgb,
        /// Tile size, metres.
        size_m: f64,
        /// Per-tile brightness jitter.
        jitter: f64,
        /// Noise seed.
        seed: u32,
    },
    /// Parallel stripes, optionally wobbling, with grain.
    Stripes {
        /// First colour.
        a: Rgb,
        /// Second colour.
        b: Rgb,
        /// Stripe period, metres.
        period_m: f64,
        /// Stripe direction, radians.
        angle: f64,
        /// Amplitude (metres) of a noise wobble of the stripes (wood-like when > 0).
        wobble_m: f64,
        /// Noise seed.
        seed: u32,
    },
    /// Random discs of palette colours on a background (one candidate disc per grid cell).
    Blobs {
        /// Background colour.
        background: Rgb,
        /// Disc colours.
        palette: Vec<Rgb>,
        /// Grid cell size, metres.
        cell_m: f64,
        /// Noise seed.
        seed: u32,
    },
    /// A photo tiled over the plane (`metres_per_pixel` metres per photo pixel).
    Photo {
        /// Index into the photo list given to the renderer.
        index: usize,
        /// Metres per photo pixel.
        metres_per_pixel: f64,
        /// Offset (metres) so that surfaces do not all start at the photo's corner.
        offset_m: [f64; 2],
    },
}

/// Photos that [`Texture::Photo`] refers to by index.
#[derive(Debug, Clone, Default)]
pub struct PhotoSet {
    /// The photos.
    pub photos: Vec<Arc<RgbImage>>,
}

impl Texture {
    /// Whether the texture is weak (little for a feature matcher to hold on to).
    pub fn is_weak(&self) -> bool {
        matches!(self, Texture::Plain { .. })
    }

    /// Albedo at `(u, v)` metres. A missing photo renders as mid grey.
    pub fn albedo(&self, u: f64, v: f64, photos: &PhotoSet) -> Rgb {
        match self {
            Texture::Plain {
                base,
                variation,
                seed,
            } => {
                let n = fbm(u / 1.5, v / 1.5, 2, *seed) - 0.5;
                scale(*base, 1.0 + variation * n)
            }
            Texture::Noise {
                a,
                b,
                scale_m,
                octaves,
                seed,
            } => {
                let n = fbm(u / scale_m, v / scale_m, *octaves, *seed);
                let t = smooth((n - 0.25) * 2.0);
                with_grain(mix(*a, *b, t), u, v, *seed, 0.08)
            }
            Texture::Checker {
                a,
                b,
                size_m,
                jitter,
                seed,
            } => {
                let (iu, iv) = ((u / size_m).floor(), (v / size_m).floor());
                let parity = (iu as i64 + iv as i64).rem_euclid(2) == 0;
                let base = if parity { *a } else { *b };
                let j = hash01(iu as i32, iv as i32, *seed) - 0.5;
                with_grain(scale(base, 1.0 + jitter * j), u, v, *seed, 0.06)
            }
            Texture::Stripes {
                a,
                b,
                period_m,
                angle,
                wobble_m,
                seed,
            } => {
                let (s, c) = angle.sin_cos();
                let along = c * u + s * v;
                let across = -s * u + c * v;
                let w = wobble_m * (fbm(along * 1.5, across * 1.5, 3, *seed) - 0.5) * 2.0;
                let phase = ((across + w) / period_m).rem_euclid(1.0);
                let t = smooth(((phase - 0.5).abs() * 4.0 - 0.5) * 3.0 + 0.5);
                with_grain(mix(*a, *b, t), u, v, *seed, 0.07)
            }
            Texture::Blobs {
                background,
                palette,
                cell_m,
                seed,
            } => {
                let (gu, gv) = (u / cell_m, v / cell_m);
                let (cu, cv) = (gu.floor() as i32, gv.floor() as i32);
                let mut colour = *background;
                let mut best = f64::INFINITY;
                for dv in -1..=1 {
                    for du in -1..=1 {
                        let (x, y) = (cu + du, cv + dv);
                        let h = hash32(x, y, *seed);
                        if h & 3 == 0 {
                            continue; // some cells hold no disc
                        }
                        let px = x as f64 + unit(h >> 2);
                        let py = y as f64 + unit(hash32(x, y, seed.wrapping_add(7)));
                        let r = 0.25 + 0.45 * unit(hash32(x, y, seed.wrapping_add(13)));
                        let d2 = (gu - px).powi(2) + (gv - py).powi(2);
                        if d2 < r * r && d2 < best && !palette.is_empty() {
                            best = d2;
                            let pick =
                                (hash32(x, y, seed.wrapping_add(29)) as usize) % palette.len();
                            colour = palette[pick];
                        }
                    }
                }
                with_grain(colour, u, v, *seed, 0.08)
            }
            Texture::Photo {
                index,
                metres_per_pixel,
                offset_m,
            } => match photos.photos.get(*index) {
                Some(img) if img.width() > 0 && img.height() > 0 => {
                    let px = ((u + offset_m[0]) / metres_per_pixel).floor() as i64;
                    let py = ((-v + offset_m[1]) / metres_per_pixel).floor() as i64;
                    let x = px.rem_euclid(img.width() as i64) as u32;
                    let y = py.rem_euclid(img.height() as i64) as u32;
                    let p = img.get(x, y).unwrap_or([128, 128, 128]);
                    [
                        p[0] as f64 / 255.0,
                        p[1] as f64 / 255.0,
                        p[2] as f64 / 255.0,
                    ]
                }
                _ => [0.5, 0.5, 0.5],
            },
        }
    }
}

fn scale(c: Rgb, s: f64) -> Rgb {
    [c[0] * s, c[1] * s, c[2] * s]
}

fn mix(a: Rgb, b: Rgb, t: f64) -> Rgb {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

fn smooth(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Fine multiplicative grain (≈ 3 cm) that gives a matcher corners to hold on to.
fn with_grain(c: Rgb, u: f64, v: f64, seed: u32, amount: f64) -> Rgb {
    let g = value_noise(u / 0.03, v / 0.03, seed ^ 0x5bd1_e995) - 0.5;
    scale(c, 1.0 + 2.0 * amount * g)
}

/// A 32-bit integer hash of a lattice point.
pub(crate) fn hash32(x: i32, y: i32, seed: u32) -> u32 {
    let mut h = (x as u32).wrapping_mul(0x8da6_b343)
        ^ (y as u32).wrapping_mul(0xd816_3841)
        ^ seed.wrapping_mul(0xcb1a_b31f);
    h ^= h >> 16;
    h = h.wrapping_mul(0x7feb_352d);
    h ^= h >> 15;
    h = h.wrapping_mul(0x846c_a68b);
    h ^= h >> 16;
    h
}

fn unit(h: u32) -> f64 {
    (h >> 8) as f64 / (1u32 << 24) as f64
}

fn hash01(x: i32, y: i32, seed: u32) -> f64 {
    unit(hash32(x, y, seed))
}

/// Smoothly interpolated value noise in `[0, 1)`, lattice spacing 1.
pub(crate) fn value_noise(x: f64, y: f64, seed: u32) -> f64 {
    let (fx, fy) = (x.floor(), y.floor());
    let (ix, iy) = (fx as i32, fy as i32);
    let (tx, ty) = (x - fx, y - fy);
    let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
    let a = hash01(ix, iy, seed);
    let b = hash01(ix.wrapping_add(1), iy, seed);
    let c = hash01(ix, iy.wrapping_add(1), seed);
    let d = hash01(ix.wrapping_add(1), iy.wrapping_add(1), seed);
    let top = a + (b - a) * sx;
    let bottom = c + (d - c) * sx;
    top + (bottom - top) * sy
}

/// Fractal sum of `octaves` value-noise octaves (gain ½, lacunarity 2), normalised to `[0, 1)`.
pub(crate) fn fbm(x: f64, y: f64, octaves: u32, seed: u32) -> f64 {
    let (mut sum, mut amp, mut norm, mut f) = (0.0, 1.0, 0.0, 1.0);
    for o in 0..octaves.max(1) {
        // Rotate each octave a little so lattice artefacts do not line up.
        let (u, v) = (x * f, y * f);
        let (ru, rv) = (0.8 * u - 0.6 * v, 0.6 * u + 0.8 * v);
        sum += amp
            * value_noise(
                ru + 17.3 * o as f64,
                rv - 9.1 * o as f64,
                seed.wrapping_add(o),
            );
        norm += amp;
        amp *= 0.5;
        f *= 2.0;
    }
    sum / norm
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn value_noise_is_continuous_and_bounded() {
        for i in 0..1000 {
            let x = i as f64 * 0.0137 - 3.0;
            let a = value_noise(x, 0.5 * x, 3);
            let b = value_noise(x + 1e-6, 0.5 * x, 3);
            assert!((0.0..1.0).contains(&a));
            assert!((a - b).abs() < 1e-4);
        }
    }

    #[test]
    fn textured_surfaces_vary_and_plain_is_weak() {
        let photos = PhotoSet::default();
        let spread = |t: &Texture| {
            let vals: Vec<f64> = (0..400)
                .map(|i| {
                    let c = t.albedo((i % 20) as f64 * 0.05, (i / 20) as f64 * 0.05, &photos);
                    c[0] + c[1] + c[2]
                })
                .collect();
            let m = vals.iter().sum::<f64>() / vals.len() as f64;
            (vals.iter().map(|v| (v - m).powi(2)).sum::<f64>() / vals.len() as f64).sqrt()
        };
        let plain = Texture::Plain {
            base: [0.8, 0.8, 0.75],
            variation: 0.05,
            seed: 1,
        };
        let noise = Texture::Noise {
            a: [0.2, 0.3, 0.6],
            b: [0.9, 0.7, 0.3],
            scale_m: 0.3,
            octaves: 4,
            seed: 1,
        };
        assert!(spread(&plain) < 0.05, "{}", spread(&plain));
        assert!(spread(&noise) > 0.15, "{}", spread(&noise));
        assert!(plain.is_weak() && !noise.is_weak());
    }
}
