//! The marker structure of a JPEG file: its frame size from the header, and the walk from
//! `SOI` to `EOI` that finds a file cut short and gives the segments the scan check reads.

use std::ops::Range;

/// Whether `m` is a start-of-frame marker (`SOF0`–`SOF15` but `DHT`, `JPG` and `DAC`).
pub(crate) fn is_sof(m: u8) -> bool {
    matches!(m, 0xC0..=0xCF) && !matches!(m, 0xC4 | 0xC8 | 0xCC)
}

/// Width and height of the first `SOFn` segment met walking the markers from `SOI` (segments
/// skipped by their length, so a thumbnail inside `APP1` is not looked into).
pub(crate) fn jpeg_sof_dimensions(bytes: &[u8]) -> Option<(u32, u32)> {
    let mut i = 2usize;
    if bytes.get(..2)? != [0xFF, 0xD8] {
        return None;
    }
    loop {
        while *bytes.get(i)? != 0xFF {
            i += 1;
        }
        while *bytes.get(i)? == 0xFF {
            i += 1;
        }
        let m = *bytes.get(i)?;
        i += 1;
        if matches!(m, 0x00 | 0x01 | 0xD0..=0xD8) {
            continue;
        }
        if m == 0xD9 || m == 0xDA {
            return None; // End of image or the first scan: no frame header before it.
        }
        let len = usize::from(u16::from_be_bytes([*bytes.get(i)?, *bytes.get(i + 1)?]));
        if is_sof(m) {
            let h = u16::from_be_bytes([*bytes.get(i + 3)?, *bytes.get(i + 4)?]);
            let w = u16::from_be_bytes([*bytes.get(i + 5)?, *bytes.get(i + 6)?]);
            return Some((u32::from(w), u32::from(h)));
        }
        i += len.max(2);
    }
}

/// A marker segment of a JPEG (offsets into the file).
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct MarkerSegment {
    /// The marker's second byte (`FF xx`): `0xC4` for `DHT`, `0xDA` for `SOS`, …
    pub marker: u8,
    /// The segment's content after its two length bytes.
    pub payload: Range<usize>,
    /// For `SOS`, its entropy-coded data: from the end of the segment to the next marker that is
    /// not `RSTn` (restart markers and stuffed `FF 00` included); empty for other markers.
    pub scan_data: Range<usize>,
}

/// A JPEG's marker structure, walked from `SOI` to `EOI`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct JpegStructure {
    /// The marker segments in file order (standalone markers such as `RSTn` outside a scan
    /// left out).
    pub segments: Vec<MarkerSegment>,
    /// The offset just past `EOI`.
    pub end: usize,
}

/// Walks the marker structure of a JPEG from `SOI` to `EOI` (`FF D9`): marker segments are
/// skipped by their length, entropy-coded data after `SOS` is scanned to the next marker (`FF`
/// followed by a byte other than `00`, fill `FF` or `RSTn`). `Ok` with the segments and the
/// offset just past `EOI` (the bytes after it are not looked at); `Err` saying where the data
/// ends when it ends first.
pub(crate) fn jpeg_structure(bytes: &[u8]) -> Result<JpegStructure, String> {
    let n = bytes.len();
    let cut = |what: &str| {
        format!(
            "the file ends ({n} bytes) {what}, before the end-of-image marker (FF D9): \
             the rest of the picture is missing"
        )
    };
    if bytes.get(..2) != Some(&[0xFF, 0xD8][..]) {
        return Err(cut("inside the start-of-image marker"));
    }
    let mut i = 2usize;
    let mut scans = 0usize;
    let mut segments = Vec::new();
    loop {
        // Between segments: skip stray bytes to the next marker, then its fill bytes.
        while i < n && bytes[i] != 0xFF {
            i += 1;
        }
        while i < n && bytes[i] == 0xFF {
            i += 1;
        }
        let Some(&m) = bytes.get(i) else {
            return Err(if scans == 0 {
                cut("in the headers, before any image data")
            } else {
                cut(&format!("after scan {scans}"))
            });
        };
        i += 1;
        match m {
            0xD9 => return Ok(JpegStructure { segments, end: i }),
            0x00 | 0x01 | 0xD0..=0xD8 => continue,
            _ => {}
        }
        let (Some(&hi), Some(&lo)) = (bytes.get(i), bytes.get(i + 1)) else {
            return Err(cut(&format!("inside the length of marker FF {m:02X}")));
        };
        let len = usize::from(u16::from_be_bytes([hi, lo]));
        if len < 2 || i + len > n {
            return Err(cut(&format!(
                "inside the segment of marker FF {m:02X} at byte {} (declared {len} bytes long)",
                i - 2
            )));
        }
        let payload = i + 2..i + len;
        i += len;
        if m != 0xDA {
            segments.push(MarkerSegment {
                marker: m,
                payload,
                scan_data: i..i,
            });
            continue;
        }
        // Entropy-coded data of a scan: up to the next marker that is not RSTn.
        scans += 1;
        let start = i;
        loop {
            while i < n && bytes[i] != 0xFF {
                i += 1;
            }
            let mut j = i;
            while j < n && bytes[j] == 0xFF {
                j += 1;
            }
            match bytes.get(j) {
                None => {
                    return Err(cut(&format!(
                        "inside the entropy-coded data of scan {scans} (which starts at byte \
                         {start})"
                    )))
                }
                Some(0x00) | Some(0xD0..=0xD7) => i = j + 1,
                Some(_) => break, // A marker: `i` is at its first FF.
            }
        }
        segments.push(MarkerSegment {
            marker: m,
            payload,
            scan_data: start..i,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sof_markers() {
        assert!(is_sof(0xC0) && is_sof(0xC2) && is_sof(0xCF));
        assert!(!is_sof(0xC4) && !is_sof(0xC8) && !is_sof(0xCC) && !is_sof(0xDA));
    }

    #[test]
    fn structure_walk_skips_stuffed_bytes_and_restart_markers() {
        // SOI, SOS (len 2, no components: only the walk cares), data with FF 00 and RST0, EOI.
        let jpeg = [
            0xFF, 0xD8, 0xFF, 0xDA, 0x00, 0x02, 0x12, 0xFF, 0x00, 0x34, 0xFF, 0xD0, 0x56, 0xFF,
            0xFF, 0xD9, 0x00, 0x00,
        ];
        let structure = jpeg_structure(&jpeg).unwrap();
        assert_eq!(structure.end, 16);
        assert_eq!(
            structure.segments,
            [MarkerSegment {
                marker: 0xDA,
                payload: 6..6,
                scan_data: 6..13
            }]
        );
        assert!(jpeg_structure(&jpeg[..13]).is_err());
        assert!(jpeg_structure(&jpeg[..15]).is_err());
        assert!(jpeg_structure(&[0xFF]).is_err());
        assert!(jpeg_structure(&[]).is_err());
    }
}
