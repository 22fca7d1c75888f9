//! Strict JPEG decoding: a JPEG damaged inside its entropy-coded data (bytes overwritten or
//! removed, the file otherwise complete) is refused with an error naming the file and saying
//! what is wrong, unless decoding is lenient; an undamaged file gives the same pixels in both
//! modes, and the same as libjpeg-turbo called directly with OpenCV's settings. Every image is
//! made here (baseline, restart intervals, progressive).

use std::ops::Range;
use std::path::{Path, PathBuf};

use mesa_image::{
    decode_rgb, decode_rgb_with, load_rgb, load_rgb_with, DecodeOptions, ImageError, JpegStrictness,
};

const LENIENT: DecodeOptions = DecodeOptions {
    jpeg: JpegStrictness::Lenient,
};

/// A fresh, empty folder for one test.
fn temp_dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("mesa-image-strict-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A 320×240 picture with structure in every channel, encoded by the `image` crate (baseline,
/// 4:2:0, no restart markers).
fn jpeg() -> Vec<u8> {
    let img = image::RgbImage::from_fn(320, 240, |x, y| {
        image::Rgb([
            (x * 7 % 256) as u8,
            (y * 5 % 256) as u8,
            ((x ^ y) * 3 % 256) as u8,
        ])
    });
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90)
        .encode_image(&img)
        .unwrap();
    out
}

/// A 320×240 RGB picture (4:4:4, so an MCU is 8×8 pixels) with a restart marker after every
/// MCU row. mozjpeg's API sets no restart interval, so the file is put together from strips
/// of 8 rows encoded alone with the same (standard) tables: each strip's entropy-coded data is
/// what one restart interval holds (DC prediction from zero, padded to a byte).
fn jpeg_with_restarts() -> Vec<u8> {
    let (w, h, strip_rows) = (320usize, 240usize, 8usize);
    let pixel = |x: usize, y: usize| {
        [
            (x * 7 % 256) as u8,
            (y * 5 % 256) as u8,
            ((x ^ y) * 3 % 256) as u8,
        ]
    };
    let encode_strip = |y0: usize| {
        let pixels: Vec<u8> = (y0..y0 + strip_rows)
            .flat_map(|y| (0..w).flat_map(move |x| pixel(x, y)))
            .collect();
        let mut c = mozjpeg::Compress::new(mozjpeg::ColorSpace::JCS_RGB);
        c.set_fastest_defaults();
        c.set_optimize_coding(false);
        c.set_size(w, strip_rows);
        c.set_quality(90.0);
        c.set_chroma_sampling_pixel_sizes((1, 1), (1, 1));
        let mut started = c.start_compress(Vec::new()).unwrap();
        started.write_scanlines(&pixels).unwrap();
        started.finish().unwrap()
    };
    let strips: Vec<Vec<u8>> = (0..h).step_by(strip_rows).map(encode_strip).collect();
    // The headers of the first strip, with the frame's height set to the whole picture's and a
    // DRI segment (restart interval: one MCU row) before SOS.
    let first = &strips[0];
    let sos = first
        .windows(2)
        .position(|m| m == [0xFF, 0xDA])
        .expect("an SOS marker");
    let sof = first
        .windows(2)
        .position(|m| m == [0xFF, 0xC0])
        .expect("a baseline SOF0 marker");
    let mut out = first[..sos].to_vec();
    out[sof + 5..sof + 7].copy_from_slice(&(h as u16).to_be_bytes());
    let mcus_per_row = (w / 8) as u16;
    out.extend_from_slice(&[0xFF, 0xDD, 0x00, 0x04]);
    out.extend_from_slice(&mcus_per_row.to_be_bytes());
    let scan = scan_data(first);
    out.extend_from_slice(&first[sos..scan.start]);
    for (i, strip) in strips.iter().enumerate() {
        if i > 0 {
            out.extend_from_slice(&[0xFF, 0xD0 + ((i - 1) % 8) as u8]);
        }
        out.extend_from_slice(&strip[scan_data(strip)]);
    }
    out.extend_from_slice(&[0xFF, 0xD9]);
    out
}

/// Offsets of the entropy-coded data of each scan: from just past its `SOS` segment to the next
/// marker other than `RSTn` (markers walked from `SOI` by their lengths).
fn scans(bytes: &[u8]) -> Vec<Range<usize>> {
    let mut out = Vec::new();
    let mut i = 2;
    loop {
        assert_eq!(bytes[i], 0xFF, "a marker at byte {i}");
        while bytes[i] == 0xFF {
            i += 1;
        }
        let marker = bytes[i];
        i += 1;
        if marker == 0xD9 {
            return out;
        }
        let len = usize::from(u16::from_be_bytes([bytes[i], bytes[i + 1]]));
        i += len;
        if marker == 0xDA {
            let start = i;
            while !(bytes[i] == 0xFF && bytes[i + 1] != 0 && !(0xD0..=0xD7).contains(&bytes[i + 1]))
            {
                i += 1;
            }
            out.push(start..i);
        }
    }
}

/// The entropy-coded data of a JPEG of one scan.
fn scan_data(bytes: &[u8]) -> Range<usize> {
    let scans = scans(bytes);
    assert_eq!(scans.len(), 1, "one scan");
    scans[0].clone()
}

/// The scan whose data holds `at..at + n`.
fn scan_holding(bytes: &[u8], at: usize, n: usize) -> Range<usize> {
    scans(bytes)
        .into_iter()
        .find(|s| s.start <= at && at + n + 1 < s.end)
        .unwrap_or_else(|| panic!("no scan holds {at}..{}", at + n))
}

/// `bytes` with `n` bytes of the scan data overwritten by `0x55` (`0x56` where it was `0x55`),
/// from `at` on or from the first offset after it that does not follow an `FF`: never `FF` and
/// never the `00` of a stuffed `FF 00`, so the marker structure stays intact and only the
/// entropy-coded data is damaged.
fn overwritten_at(bytes: &[u8], at: usize, n: usize) -> Vec<u8> {
    let mut at = at;
    while bytes[at - 1] == 0xFF {
        at += 1;
    }
    scan_holding(bytes, at, n);
    let mut out = bytes.to_vec();
    for b in &mut out[at..at + n] {
        *b = if *b == 0x55 { 0x56 } else { 0x55 };
    }
    out
}

/// [`overwritten_at`] the middle of the scan data.
fn overwritten(bytes: &[u8], n: usize) -> Vec<u8> {
    let scan = scan_data(bytes);
    overwritten_at(bytes, (scan.start + scan.end) / 2, n)
}

/// `bytes` with `n` bytes of the scan data removed from `at` on, or from the first offset
/// after it where no `FF` is cut off from the byte after it (so no stuffed `FF 00` or marker
/// is cut in two).
fn deleted_at(bytes: &[u8], at: usize, n: usize) -> Vec<u8> {
    let mut at = at;
    while bytes[at - 1..at + n + 1].contains(&0xFF) {
        at += 1;
    }
    scan_holding(bytes, at, n);
    let mut out = bytes[..at].to_vec();
    out.extend_from_slice(&bytes[at + n..]);
    out
}

/// [`deleted_at`] the middle of the scan data.
fn deleted(bytes: &[u8], n: usize) -> Vec<u8> {
    let scan = scan_data(bytes);
    deleted_at(bytes, (scan.start + scan.end) / 2, n)
}

/// A progressive JPEG of the picture of [`jpeg`] (libjpeg's simple progression: spectral
/// selection and successive approximation, DC and AC refinement scans), 4:2:0.
fn progressive_jpeg() -> Vec<u8> {
    let img = image::load_from_memory(&jpeg()).unwrap().into_rgb8();
    let (w, h) = img.dimensions();
    let mut c = mozjpeg::Compress::new(mozjpeg::ColorSpace::JCS_RGB);
    c.set_size(w as usize, h as usize);
    c.set_quality(90.0);
    c.set_progressive_mode();
    let mut started = c.start_compress(Vec::new()).unwrap();
    started.write_scanlines(img.as_raw()).unwrap();
    started.finish().unwrap()
}

/// The share of `damage(bytes, at)` for `at` every 97 bytes of each scan's entropy-coded data
/// that strict decoding refuses, each refusal checked to name the file; every one decodes
/// leniently.
fn refused_share(bytes: &[u8], damage: impl Fn(&[u8], usize) -> Vec<u8>) -> f64 {
    let p = Path::new("/nowhere/swept.jpg");
    let (mut refused, mut tried) = (0usize, 0usize);
    for scan in scans(bytes) {
        if scan.len() < 400 {
            continue;
        }
        for at in (scan.start + 8..scan.end - 100).step_by(97) {
            let bad = damage(bytes, at);
            tried += 1;
            if let Err(e) = decode_rgb(p, &bad) {
                assert_damaged(&e, p);
                refused += 1;
            }
            if let Err(e) = decode_rgb_with(p, &bad, LENIENT) {
                panic!("lenient, damage at {at}: {e}");
            }
        }
    }
    assert!(tried > 100, "{tried} positions");
    refused as f64 / tried as f64
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// Asserts that `e` is the strict refusal of damaged data in `path`.
fn assert_damaged(e: &ImageError, path: &Path) {
    let msg = e.to_string();
    assert!(
        matches!(e, ImageError::Corrupt { format: "JPEG", .. }),
        "not Corrupt JPEG: {e:?}"
    );
    assert_eq!(e.path(), path);
    assert!(
        msg.contains(&path.display().to_string()),
        "{msg:?} does not name {}",
        path.display()
    );
    assert!(
        msg.contains("damaged image data"),
        "{msg:?} does not say the data is damaged"
    );
}

/// Writes `bad` to `dir/name` and checks that strict loading refuses it naming the file, and
/// that lenient loading gives libjpeg's pixels of it, damage included (as before strict
/// decoding); returns those pixels and the error.
fn refused_strict_decoded_lenient(dir: &Path, name: &str, bad: &[u8]) -> (Vec<u8>, ImageError) {
    let p = write(dir, name, bad);
    let e = match load_rgb(&p) {
        Ok(_) => panic!("{name}: strict decoding accepts damaged data"),
        Err(e) => e,
    };
    assert_damaged(&e, &p);
    let lenient = load_rgb_with(&p, LENIENT).unwrap_or_else(|e| panic!("{name}: lenient: {e}"));
    assert_eq!(lenient.as_raw(), &libjpeg_pixels(bad).2, "{name}: lenient");
    (lenient.into_raw(), e)
}

/// libjpeg-turbo's RGB pixels of `bytes` with OpenCV's and PIL's settings, called directly (the
/// decoder's own error manager: warnings ignored).
fn libjpeg_pixels(bytes: &[u8]) -> (usize, usize, Vec<u8>) {
    let mut d = mozjpeg::Decompress::new_mem(bytes).unwrap();
    d.dct_method(mozjpeg::DctMethod::IntegerSlow);
    d.do_fancy_upsampling(true);
    let mut started = d.rgb().unwrap();
    let (w, h) = (started.width(), started.height());
    let pixels = started.read_scanlines::<u8>().unwrap();
    started.finish().unwrap();
    (w, h, pixels)
}

#[test]
fn undamaged_jpeg_decodes_the_same_pixels_strict_and_lenient() {
    let d = temp_dir("intact");
    for (name, bytes) in [
        ("plain.jpg", jpeg()),
        ("restarts.jpg", jpeg_with_restarts()),
        ("progressive.jpg", progressive_jpeg()),
    ] {
        let p = write(&d, name, &bytes);
        let strict = load_rgb(&p).unwrap_or_else(|e| panic!("{name}: {e}"));
        let lenient = load_rgb_with(&p, LENIENT).unwrap();
        let (w, h, reference) = libjpeg_pixels(&bytes);
        assert_eq!((strict.width(), strict.height()), (w as u32, h as u32));
        assert_eq!(strict.as_raw(), &reference, "{name}: strict != libjpeg");
        assert_eq!(lenient.as_raw(), &reference, "{name}: lenient != libjpeg");
        assert_eq!(
            decode_rgb(&p, &bytes).unwrap().as_raw(),
            strict.as_raw(),
            "{name}: decode_rgb != load_rgb"
        );
    }
}

#[test]
fn overwritten_scan_bytes_are_refused_naming_the_file() {
    let d = temp_dir("overwritten");
    let good = jpeg();
    for n in [1, 16, 200] {
        let bad = overwritten(&good, n);
        let name = format!("overwritten-{n}.jpg");
        let (lenient, _) = refused_strict_decoded_lenient(&d, &name, &bad);
        assert_ne!(
            lenient,
            libjpeg_pixels(&good).2,
            "the damage shows in the pixels"
        );
    }
}

#[test]
fn deleted_scan_bytes_are_refused_naming_the_file() {
    let d = temp_dir("deleted");
    let good = jpeg();
    for n in [6, 16, 200] {
        let bad = deleted(&good, n);
        assert_eq!(bad.len(), good.len() - n);
        refused_strict_decoded_lenient(&d, &format!("deleted-{n}.jpg"), &bad);
    }
}

#[test]
fn damage_between_restart_markers_is_refused() {
    let d = temp_dir("restarts");
    let good = jpeg_with_restarts();
    assert!(
        good.windows(2).any(|w| w == [0xFF, 0xD0]),
        "the file has restart markers"
    );
    for (name, bad) in [
        ("overwritten.jpg", overwritten(&good, 16)),
        ("deleted-1.jpg", deleted(&good, 1)),
        ("deleted-16.jpg", deleted(&good, 16)),
    ] {
        refused_strict_decoded_lenient(&d, name, &bad);
    }
}

#[test]
fn a_missing_restart_marker_is_refused() {
    let d = temp_dir("restart-marker");
    let good = jpeg_with_restarts();
    let scan = scan_data(&good);
    // The restart marker nearest the middle of the scan, renumbered (RSTn → RSTn+1): libjpeg
    // finds a marker other than the one it expects ("found marker … instead of RSTn").
    let mid = (scan.start + scan.end) / 2;
    let rst = (scan.start..scan.end - 1)
        .filter(|&i| good[i] == 0xFF && (0xD0..=0xD7).contains(&good[i + 1]))
        .min_by_key(|&i| i.abs_diff(mid))
        .expect("a restart marker");
    let mut bad = good.clone();
    bad[rst + 1] = 0xD0 + (bad[rst + 1] - 0xD0 + 1) % 8;
    let (_, e) = refused_strict_decoded_lenient(&d, "renumbered.jpg", &bad);
    assert!(
        e.to_string().contains("instead of RST"),
        "{e} names the restart marker"
    );
}

#[test]
fn strict_is_the_default() {
    assert_eq!(DecodeOptions::default().jpeg, JpegStrictness::Strict);
    let bad = overwritten(&jpeg(), 16);
    let p = Path::new("/nowhere/damaged.jpg");
    let e = decode_rgb(p, &bad).expect_err("decode_rgb is strict");
    assert_damaged(&e, p);
}

/// 16 bytes overwritten or removed anywhere in the entropy-coded data: strict decoding refuses
/// most cases (JPEG has no checksum, so not all). The bounds sit a few points under what the
/// exact walk of the Huffman-coded data gives (plain 0.87 / 0.89, restarts 0.70 / 0.77,
/// progressive 0.90 / 0.97); libjpeg's warnings alone give 0.48 / 0.52, 0.47 / 0.60 and
/// 0.71 / 0.95.
#[test]
fn most_damage_anywhere_in_the_scans_is_refused() {
    let n = 16;
    for (name, good, min_overwritten, min_deleted) in [
        ("plain", jpeg(), 0.8, 0.8),
        ("restarts", jpeg_with_restarts(), 0.6, 0.7),
        ("progressive", progressive_jpeg(), 0.85, 0.9),
    ] {
        let over = refused_share(&good, |b, at| overwritten_at(b, at, n));
        let del = refused_share(&good, |b, at| deleted_at(b, at, n));
        assert!(
            over >= min_overwritten && del >= min_deleted,
            "{name}: refused {over:.3} of overwritten runs (at least {min_overwritten}), \
             {del:.3} of deleted runs (at least {min_deleted})"
        );
    }
}

mod no_panic {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]
        /// Bytes flipped anywhere in a complete JPEG (headers, tables, scans) of each kind give
        /// `Ok` or a typed error naming the file, never a panic (the walk of the Huffman-coded
        /// data indexes user bytes).
        #[test]
        fn flipped_bytes_never_panic(
            kind in 0usize..3,
            flips in proptest::collection::vec((0.0f64..1.0, any::<u8>()), 1..6),
        ) {
            let mut bytes = match kind {
                0 => jpeg(),
                1 => jpeg_with_restarts(),
                _ => progressive_jpeg(),
            };
            for (at, v) in flips {
                let i = 2 + (at * (bytes.len() - 2) as f64) as usize % (bytes.len() - 2);
                bytes[i] = v;
            }
            let p = Path::new("fuzz.jpg");
            for options in [DecodeOptions::default(), LENIENT] {
                if let Err(e) = decode_rgb_with(p, &bytes, options) {
                    prop_assert_eq!(e.path(), p);
                }
            }
        }
    }
}

/// `bytes` with `padding` inserted just before the end-of-image marker.
fn padded_before_eoi(bytes: &[u8], padding: &[u8]) -> Vec<u8> {
    let eoi = bytes.len() - 2;
    assert_eq!(&bytes[eoi..], &[0xFF, 0xD9], "the file ends with EOI");
    [&bytes[..eoi], padding, &bytes[eoi..]].concat()
}

/// Padding some cameras write (a few bytes after the last scan, before EOI; stray bytes between
/// header segments) is no damage: OpenCV and PIL read such files, and so does strict mode, with
/// the same pixels as the file without it. A long run before EOI is still refused.
#[test]
fn camera_padding_is_accepted_and_long_runs_before_eoi_are_not() {
    let good = jpeg();
    let reference = decode_rgb(Path::new("good.jpg"), &good).unwrap();
    for padding in [&[0x00][..], &[0x00, 0x00, 0x00, 0x00, 0x00], &[0xAB; 16]] {
        let padded = padded_before_eoi(&good, padding);
        let img = decode_rgb(Path::new("padded.jpg"), &padded)
            .unwrap_or_else(|e| panic!("{} bytes before EOI: {e}", padding.len()));
        assert_eq!(img, reference, "{} bytes before EOI", padding.len());
    }
    // Two stray bytes before the quantisation table segment (after SOI's APP0, or SOI itself).
    let dqt = good
        .windows(2)
        .position(|w| w == [0xFF, 0xDB])
        .expect("a DQT segment");
    let stray = [&good[..dqt], &[0x00, 0x00][..], &good[dqt..]].concat();
    let img = decode_rgb(Path::new("stray.jpg"), &stray).unwrap();
    assert_eq!(img, reference);
    // 64 bytes of data after the last block are not padding.
    let long = padded_before_eoi(&good, &[0x55; 64]);
    let dir = temp_dir("long-padding");
    let path = write(&dir, "long.jpg", &long);
    let e = load_rgb(&path).unwrap_err();
    assert_damaged(&e, &path);
}
