//! The procedural test image shared with `tools/xfeat_reference.py` (`draw_synthetic`).
//!
//! Integer arithmetic only, so the Python script and this module draw the same bytes; tests
//! check that through the FNV-1a hash the reference file records.

use mesa_core::RgbImage;

fn hash(a: i64, b: i64) -> u32 {
    let mut h = (a as u32)
        .wrapping_mul(0x9E37_79B1)
        .wrapping_add((b as u32).wrapping_mul(0x85EB_CA77))
        .wrapping_add(0x1656_67B1);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2C1B_3C6D);
    h ^= h >> 12;
    h = h.wrapping_mul(0x297A_2D39);
    h ^= h >> 15;
    h
}

type Shape = (i64, i64, i64, i64, [u8; 3]);

const CIRCLES: [Shape; 3] = [
    (40, 36, 18, 0, [230, 40, 40]),
    (118, 90, 26, 0, [30, 200, 60]),
    (90, 30, 9, 0, [250, 250, 250]),
];
const RECTS: [Shape; 3] = [
    (10, 70, 52, 112, [20, 20, 160]),
    (70, 52, 104, 70, [240, 200, 20]),
    (130, 8, 150, 60, [10, 10, 10]),
];

/// Draws the `width × height` test scene shifted by `(dx, dy)` pixels (scene point `(u, v)` lands
/// on pixel `(u + dx, v + dy)`): gradients, hashed 6-px blocks, discs, boxes and a checkerboard.
pub fn draw(width: u32, height: u32, dx: i64, dy: i64) -> RgbImage {
    let mut img = RgbImage::black(width, height);
    for y in 0..height {
        for x in 0..width {
            let (u, v) = (x as i64 - dx, y as i64 - dy);
            let mut rgb = [
                (64 + (u * 2 + v * 3).rem_euclid(128)) as u8,
                (96 + (u * 5 - v).rem_euclid(96)) as u8,
                (80 + (v * 4).rem_euclid(112)) as u8,
            ];
            let cell = hash(u.div_euclid(6) + 1000, v.div_euclid(6) + 1000);
            if cell.is_multiple_of(3) {
                let t = (cell >> 8) & 255;
                rgb = [t as u8, ((t * 3) & 255) as u8, (255 - t) as u8];
            }
            for &(x0, y0, x1, y1, col) in &RECTS {
                if x0 <= u && u < x1 && y0 <= v && v < y1 {
                    rgb = col;
                }
            }
            for &(cx, cy, r, _, col) in &CIRCLES {
                if (u - cx) * (u - cx) + (v - cy) * (v - cy) < r * r {
                    rgb = col;
                }
            }
            if (60..100).contains(&u)
                && (90..122).contains(&v)
                && (u.div_euclid(4) + v.div_euclid(4)).rem_euclid(2) == 0
            {
                rgb = [255, 255, 255];
            }
            img.put(x, y, rgb);
        }
    }
    img
}

/// 64-bit FNV-1a of bytes (as the reference script's `fnv1a`, before its cast to i64).
pub fn fnv1a(data: &[u8]) -> u64 {
    let mut h: u64 = 0xCBF2_9CE4_8422_2325;
    for &b in data {
        h = (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01B3);
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a_known_values() {
        assert_eq!(fnv1a(b""), 0xCBF2_9CE4_8422_2325);
        assert_eq!(fnv1a(b"a"), 0xAF63_DC4C_8601_EC8C);
    }

    #[test]
    fn shift_moves_the_scene() {
        let a = draw(64, 48, 0, 0);
        let b = draw(64, 48, 7, 5);
        for y in 5..48 {
            for x in 7..64 {
                assert_eq!(a.get(x - 7, y - 5), b.get(x, y));
            }
        }
    }
}
