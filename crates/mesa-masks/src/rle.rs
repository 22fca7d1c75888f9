//! COCO run-length encoding (RLE), compatible with pycocotools.
//!
//! A mask of `h × w` pixels is flattened in **column-major** (Fortran) order and stored as the
//! lengths of alternating runs, starting with a run of zeros (which may have length 0). The
//! counts sum to `h·w`.
//!
//! The compressed form (`"counts": "…"` string) is pycocotools' LEB128-like encoding: each count
//! (for index `i > 2`, the difference to `counts[i-2]`) is written as signed 5-bit groups, low
//! group first, each group as the character `48 + c` where bit `0x20` of `c` says "more groups
//! follow" and bit `0x10` of the last group is the sign.

use mesa_core::{Mask, PixelBox, Size};

/// Why an RLE could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RleError {
    /// A character outside the alphabet `'0'..='o'` (48..=111) in a compressed string.
    #[error("invalid character {found:?} at byte {offset} of the compressed counts")]
    BadChar {
        /// The offending character.
        found: char,
        /// Byte offset in the string.
        offset: usize,
    },
    /// The compressed string ends in the middle of a number.
    #[error("compressed counts end in the middle of a number (truncated?)")]
    Truncated,
    /// A number has more 5-bit groups than fit in 64 bits.
    #[error("a number in the compressed counts is too long (garbled?) at byte {offset}")]
    Overflow {
        /// Byte offset in the string.
        offset: usize,
    },
    /// A decoded count is negative or too large.
    #[error("count #{index} is {value}, outside 0..=h·w (garbled counts?)")]
    BadCount {
        /// Index of the count.
        index: usize,
        /// Its decoded value.
        value: i64,
    },
    /// The counts do not sum to `h·w`.
    #[error("counts sum to {sum} but the mask has {height}x{width} = {expected} pixels")]
    SumMismatch {
        /// Sum of the counts.
        sum: u64,
        /// Expected sum `h·w`.
        expected: u64,
        /// Declared height.
        height: u32,
        /// Declared width.
        width: u32,
    },
}

/// A COCO RLE: run lengths over a column-major `height × width` raster, zeros first.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rle {
    /// Raster height (`size[0]` in COCO JSON).
    pub height: u32,
    /// Raster width (`size[1]` in COCO JSON).
    pub width: u32,
    /// Alternating run lengths, starting with zeros; they sum to `height·width`.
    pub counts: Vec<u32>,
}

/// Accumulates runs in column-major order.
struct RunBuilder {
    counts: Vec<u32>,
    current: bool,
    run: u32,
}

impl RunBuilder {
    fn new() -> Self {
        Self {
            counts: Vec::new(),
            current: false,
            run: 0,
        }
    }
    #[inline]
    fn push(&mut self, value: bool, n: u32) {
        if n == 0 {
            return;
        }
        if value != self.current {
            self.counts.push(self.run);
            self.current = value;
            self.run = 0;
        }
        self.run += n;
    }
    fn finish(mut self) -> Vec<u32> {
        self.counts.push(self.run);
        self.counts
    }
}

impl Rle {
    /// Validated RLE from counts (e.g. an uncompressed COCO `counts` list).
    pub fn from_counts(height: u32, width: u32, counts: Vec<u32>) -> Result<Self, RleError> {
        let rle = Self {
            height,
            width,
            counts,
        };
        rle.check_sum()?;
        Ok(rle)
    }

    fn check_sum(&self) -> Result<(), RleError> {
        let sum: u64 = self.counts.iter().map(|&c| c as u64).sum();
        let expected = self.height as u64 * self.width as u64;
        if sum != expected {
            return Err(RleError::SumMismatch {
                sum,
                expected,
                height: self.height,
                width: self.width,
            });
        }
        Ok(())
    }

    /// Encodes a mask (column-major runs over its frame).
    pub fn encode(mask: &Mask) -> Self {
        let frame = mask.frame();
        let (w, h) = (frame.width, frame.height);
        let b = mask.bbox();
        let bits = mask.box_bits();
        let bw = b.width() as usize;
        let mut rb = RunBuilder::new();
        if mask.is_empty() {
            rb.push(false, w * h);
        } else {
            rb.push(false, b.x0 * h);
            for dx in 0..bw {
                rb.push(false, b.y0);
                let mut y = 0usize;
                let bh = b.height() as usize;
                while y < bh {
                    let v = bits[y * bw + dx];
                    let mut n = 1;
                    while y + n < bh && bits[(y + n) * bw + dx] == v {
                        n += 1;
                    }
                    rb.push(v, n as u32);
                    y += n;
                }
                rb.push(false, h - b.y1);
            }
            rb.push(false, (w - b.x1) * h);
        }
        Self {
            height: h,
            width: w,
            counts: rb.finish(),
        }
    }

    /// Encodes a full-frame **row-major** buffer of `height·width` booleans.
    ///
    /// Returns `None` when the buffer length does not match.
    pub fn encode_row_major(size: Size, full: &[bool]) -> Option<Self> {
        if full.len() != size.area() {
            return None;
        }
        let (w, h) = (size.width as usize, size.height as usize);
        let mut rb = RunBuilder::new();
        for x in 0..w {
            for y in 0..h {
                rb.push(full[y * w + x], 1);
            }
        }
        Some(Self {
            height: size.height,
            width: size.width,
            counts: rb.finish(),
        })
    }

    /// Number of set pixels (sum of the odd-indexed counts).
    pub fn area(&self) -> u64 {
        self.counts
            .iter()
            .skip(1)
            .step_by(2)
            .map(|&c| c as u64)
            .sum()
    }

    /// Decodes to a [`Mask`] over a `width × height` frame. Fails when the counts do not sum
    /// to `h·w`. Works inside the mask's box (memory is the box area, not the frame area).
    pub fn decode(&self) -> Result<Mask, RleError> {
        self.check_sum()?;
        let frame = Size::new(self.width, self.height);
        let h = self.height as u64;
        if h == 0 || self.area() == 0 {
            return Ok(Mask::empty(frame));
        }
        // Pass 1: the box of the set pixels.
        let (mut x0, mut y0, mut x1, mut y1) = (u64::MAX, u64::MAX, 0u64, 0u64);
        let mut pos = 0u64;
        for (i, &c) in self.counts.iter().enumerate() {
            let c = c as u64;
            if i % 2 == 1 && c > 0 {
                let (first, last) = (pos, pos + c - 1);
                let (fx, fy, lx, ly) = (first / h, first % h, last / h, last % h);
                x0 = x0.min(fx);
                x1 = x1.max(lx + 1);
                if fx == lx {
                    y0 = y0.min(fy);
                    y1 = y1.max(ly + 1);
                } else {
                    // The run wraps from the bottom of one column to the top of the next.
                    y0 = 0;
                    y1 = h;
                }
            }
            pos += c;
        }
        let bbox = PixelBox {
            x0: x0 as u32,
            y0: y0 as u32,
            x1: x1 as u32,
            y1: y1 as u32,
        };
        let bw = bbox.width() as u64;
        let mut bits = vec![false; (bw * bbox.height() as u64) as usize];
        // Pass 2: fill, one column segment at a time.
        let mut pos = 0u64;
        for (i, &c) in self.counts.iter().enumerate() {
            let c = c as u64;
            if i % 2 == 1 {
                let mut p = pos;
                let end = pos + c;
                while p < end {
                    let (x, y) = (p / h, p % h);
                    let seg_end = end.min((x + 1) * h);
                    for yy in y..y + (seg_end - p) {
                        bits[((yy - y0) * bw + (x - x0)) as usize] = true;
                    }
                    p = seg_end;
                }
            }
            pos += c;
        }
        Mask::from_box_bits(frame, bbox, bits).map_err(|_| RleError::SumMismatch {
            sum: pos,
            expected: frame.area() as u64,
            height: self.height,
            width: self.width,
        })
    }

    /// The compressed counts string, exactly as pycocotools' `rleToString` writes it.
    pub fn to_compressed_string(&self) -> String {
        let mut s = String::with_capacity(self.counts.len() * 2);
        for i in 0..self.counts.len() {
            let mut x = self.counts[i] as i64;
            if i > 2 {
                x -= self.counts[i - 2] as i64;
            }
            let mut more = true;
            while more {
                let mut c = (x & 0x1f) as u8;
                x >>= 5;
                more = if c & 0x10 != 0 { x != -1 } else { x != 0 };
                if more {
                    c |= 0x20;
                }
                s.push((c + 48) as char);
            }
        }
        s
    }

    /// Parses a compressed counts string (pycocotools' `rleFrString`) and validates the sum.
    pub fn from_compressed_str(height: u32, width: u32, s: &str) -> Result<Self, RleError> {
        // Counts are bounded by u32 here; a count above h·w shows up as a sum mismatch.
        let counts = decode_counts_string(s, u32::MAX as u64)?;
        Self::from_counts(height, width, counts)
    }
}

/// Decodes the counts of a compressed string without checking their sum; each count must lie
/// in `0..=max_count`.
pub fn decode_counts_string(s: &str, max_count: u64) -> Result<Vec<u32>, RleError> {
    let bytes = s.as_bytes();
    let mut counts: Vec<u32> = Vec::with_capacity(bytes.len() / 2 + 1);
    let mut p = 0usize;
    while p < bytes.len() {
        let mut x: i64 = 0;
        let mut k = 0u32;
        loop {
            let Some(&byte) = bytes.get(p) else {
                return Err(RleError::Truncated);
            };
            if !(48..48 + 64).contains(&byte) {
                // Report the (possibly multi-byte) character starting here.
                let found = s
                    .get(p..)
                    .and_then(|t| t.chars().next())
                    .unwrap_or(byte as char);
                return Err(RleError::BadChar { found, offset: p });
            }
            if 5 * k >= 64 {
                return Err(RleError::Overflow { offset: p });
            }
            let c = (byte - 48) as i64;
            x |= (c & 0x1f) << (5 * k);
            p += 1;
            k += 1;
            if c & 0x20 == 0 {
                if c & 0x10 != 0 && 5 * k < 64 {
                    x |= -1i64 << (5 * k);
                }
                break;
            }
        }
        let m = counts.len();
        if m > 2 {
            x = x
                .checked_add(counts[m - 2] as i64)
                .ok_or(RleError::BadCount {
                    index: m,
                    value: i64::MAX,
                })?;
        }
        if x < 0 || x as u64 > max_count || x > u32::MAX as i64 {
            return Err(RleError::BadCount { index: m, value: x });
        }
        counts.push(x as u32);
    }
    Ok(counts)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn mask_from_rows(rows: &[&str]) -> Mask {
        let h = rows.len();
        let w = rows[0].len();
        let full: Vec<bool> = rows
            .iter()
            .flat_map(|r| r.bytes().map(|b| b == b'#'))
            .collect();
        Mask::from_full(Size::new(w as u32, h as u32), &full).unwrap()
    }

    #[test]
    fn column_major_runs_start_with_zeros() {
        // 3x2 (w=3, h=2):
        // # . .
        // # # .
        // column-major: col0 = [1,1], col1 = [0,1], col2 = [0,0] → 1,1,0,1,0,0
        let m = mask_from_rows(&["#..", "##."]);
        let rle = Rle::encode(&m);
        assert_eq!(rle.counts, vec![0, 2, 1, 1, 2]);
        assert_eq!(rle.area(), 3);
        assert_eq!(rle.decode().unwrap(), m);
    }

    #[test]
    fn empty_and_full_masks() {
        let e = Mask::empty(Size::new(4, 3));
        assert_eq!(Rle::encode(&e).counts, vec![12]);
        let f = Mask::from_full(Size::new(4, 3), &[true; 12]).unwrap();
        assert_eq!(Rle::encode(&f).counts, vec![0, 12]);
        assert_eq!(Rle::encode(&f).decode().unwrap(), f);
        assert_eq!(Rle::encode(&e).decode().unwrap(), e);
    }

    #[test]
    fn known_compressed_strings() {
        // Hand-computed with pycocotools' algorithm: counts [0, 2, 1, 1, 2]:
        // 0 → '0'; 2 → '2'; 1 → '1'; 1-2 = -1 → 0x1f → 'O'; 2-1 = 1 → '1'.
        let rle = Rle::from_counts(2, 3, vec![0, 2, 1, 1, 2]).unwrap();
        assert_eq!(rle.to_compressed_string(), "021O1");
        assert_eq!(Rle::from_compressed_str(2, 3, "021O1").unwrap(), rle);
        // 100 = 0b11_00100: low group 4 (more) then 3 → chars 48+4+32='T', 48+3='3'.
        let rle = Rle::from_counts(10, 10, vec![100]).unwrap();
        assert_eq!(rle.to_compressed_string(), "T3");
    }

    #[test]
    fn bad_strings_are_errors() {
        assert!(matches!(
            Rle::from_compressed_str(2, 3, "T"),
            Err(RleError::Truncated)
        ));
        assert!(matches!(
            Rle::from_compressed_str(2, 3, "0 2"),
            Err(RleError::BadChar { offset: 1, .. })
        ));
        assert!(matches!(
            Rle::from_compressed_str(2, 3, "02"),
            Err(RleError::SumMismatch { sum: 2, .. })
        ));
        assert!(matches!(
            Rle::from_compressed_str(2, 3, "oooooooooooooooo0"),
            Err(RleError::Overflow { .. })
        ));
        // A negative first count.
        assert!(matches!(
            Rle::from_compressed_str(2, 3, "O"),
            Err(RleError::BadCount { index: 0, .. })
        ));
        assert!(Rle::from_counts(2, 3, vec![1, 2]).is_err());
    }

    fn arb_mask() -> impl Strategy<Value = Mask> {
        (1u32..24, 1u32..24).prop_flat_map(|(w, h)| {
            (
                Just(Size::new(w, h)),
                proptest::collection::vec(any::<bool>(), (w * h) as usize),
                0u32..4,
            )
                .prop_map(|(size, bits, mode)| match mode {
                    // Random bits.
                    0 => Mask::from_full(size, &bits).unwrap(),
                    // A rectangle.
                    1 => {
                        let x0 = size.width / 3;
                        let y0 = size.height / 4;
                        Mask::from_fn(
                            size,
                            PixelBox {
                                x0,
                                y0,
                                x1: size.width,
                                y1: size.height,
                            },
                            |x, y| x < x0 + 1 + size.width / 2 && y < y0 + 1 + size.height / 2,
                        )
                    }
                    // A disc.
                    2 => {
                        let (cx, cy) = (size.width as f32 / 2.0, size.height as f32 / 2.0);
                        let r = cx.min(cy);
                        Mask::from_fn(
                            size,
                            PixelBox {
                                x0: 0,
                                y0: 0,
                                x1: size.width,
                                y1: size.height,
                            },
                            |x, y| {
                                let dx = x as f32 + 0.5 - cx;
                                let dy = y as f32 + 0.5 - cy;
                                dx * dx + dy * dy <= r * r
                            },
                        )
                    }
                    _ => Mask::empty(size),
                })
        })
    }

    proptest! {
        #[test]
        fn encode_decode_round_trip(m in arb_mask()) {
            let rle = Rle::encode(&m);
            prop_assert_eq!(rle.area(), m.pixel_count());
            let sum: u64 = rle.counts.iter().map(|&c| c as u64).sum();
            prop_assert_eq!(sum, m.frame().area() as u64);
            // Runs after the first are non-empty.
            prop_assert!(rle.counts.iter().skip(1).all(|&c| c > 0));
            prop_assert_eq!(rle.decode().unwrap(), m.clone());
            let full = m.to_full();
            prop_assert_eq!(Rle::encode_row_major(m.frame(), &full).unwrap(), rle.clone());
            let s = rle.to_compressed_string();
            prop_assert_eq!(Rle::from_compressed_str(rle.height, rle.width, &s).unwrap(), rle);
        }

        #[test]
        fn compressed_counts_round_trip(counts in proptest::collection::vec(0u32..5_000_000, 0..40)) {
            let h = 1u32;
            let w: u64 = counts.iter().map(|&c| c as u64).sum();
            prop_assume!(w <= u32::MAX as u64);
            let rle = Rle { height: h, width: w as u32, counts };
            let s = rle.to_compressed_string();
            let back = decode_counts_string(&s, w).unwrap();
            prop_assert_eq!(back, rle.counts);
        }

        #[test]
        fn arbitrary_strings_never_panic(s in "\\PC{0,40}", h in 0u32..50, w in 0u32..50) {
            let _ = Rle::from_compressed_str(h, w, &s);
        }
    }
}
