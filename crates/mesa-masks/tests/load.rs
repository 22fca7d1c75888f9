//! Loading every input form, resizing, and every bad input → typed error naming the file.

mod common;

use std::path::Path;

use common::{npy_bytes, temp_dir, write_gray16, write_gray8};
use mesa_core::{Mask, Masks, PixelBox, Size};
use mesa_masks::{load, write_coco_rle_json, LoadOptions, MaskError, MaskFormat, Rle};

fn rect(frame: Size, x0: u32, y0: u32, x1: u32, y1: u32) -> Mask {
    Mask::from_fn(frame, PixelBox { x0, y0, x1, y1 }, |_, _| true)
}

fn drawn_masks(frame: Size) -> Masks {
    let mut m = Masks::new(frame);
    m.push(rect(frame, 2, 3, 10, 9), Some(0.9), None);
    m.push(
        Mask::from_fn(
            frame,
            PixelBox {
                x0: 0,
                y0: 0,
                x1: frame.width,
                y1: frame.height,
            },
            |x, y| (x as i32 - 12).pow(2) + (y as i32 - 8).pow(2) < 25,
        ),
        Some(0.5),
        None,
    );
    m.push(rect(frame, 0, 0, frame.width, 1), None, None);
    m
}

fn assert_names(e: &MaskError, path: &Path) {
    let msg = e.to_string();
    assert!(
        msg.contains(&path.display().to_string()),
        "{msg:?} does not name {}",
        path.display()
    );
    assert_eq!(e.path(), path);
}

#[test]
fn coco_written_then_loaded() {
    let d = temp_dir("coco_rt");
    let frame = Size::new(20, 15);
    let masks = drawn_masks(frame);
    let p = d.join("m.json");
    write_coco_rle_json(&p, &masks).unwrap();
    let l = load(&p, &LoadOptions::default()).unwrap();
    assert_eq!(l.format, MaskFormat::CocoRle);
    assert_eq!(l.native_size, frame);
    assert_eq!(l.masks.len(), 3);
    for (a, b) in l.masks.entries.iter().zip(&masks.entries) {
        assert_eq!(a.mask, b.mask);
        assert_eq!(a.score, b.score);
    }
    // The written record has the documented fields.
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    let r0 = &v[0];
    assert_eq!(r0["segmentation"]["size"], serde_json::json!([15, 20]));
    assert_eq!(r0["bbox"], serde_json::json!([2, 3, 8, 6]));
    assert_eq!(r0["area"], 48);
    assert_eq!(r0["id"], 0);
    assert!(r0["predicted_iou"].as_f64().unwrap() > 0.89);
    assert!(v[2].get("predicted_iou").is_none());
}

#[test]
fn coco_annotations_object_with_uncompressed_counts() {
    let d = temp_dir("coco_ann");
    let frame = Size::new(9, 7);
    let m = rect(frame, 1, 2, 5, 6);
    let rle = Rle::encode(&m);
    let json = serde_json::json!({
        "images": [],
        "annotations": [
            {"segmentation": {"size": [7, 9], "counts": rle.counts}, "predicted_iou": 0.75,
             "stability_score": 0.9, "bbox": [1, 2, 4, 4], "id": 42},
            {"segmentation": {"size": [7, 9], "counts": rle.to_compressed_string()}}
        ]
    });
    let p = d.join("ann.txt"); // no extension hint: detected by content
    std::fs::write(&p, serde_json::to_vec(&json).unwrap()).unwrap();
    let l = load(&p, &LoadOptions::default()).unwrap();
    assert_eq!(l.format, MaskFormat::CocoRle);
    assert_eq!(l.masks.entries[0].mask, m);
    assert_eq!(l.masks.entries[1].mask, m);
    assert_eq!(l.masks.entries[0].score, Some(0.75));
    assert_eq!(l.masks.entries[0].source_id.as_deref(), Some("42"));
}

#[test]
fn label_png_8_and_16_bit_with_ignore_value() {
    let d = temp_dir("label_png");
    let (w, h) = (12u32, 8u32);
    let label = |x: u32, y: u32| -> u16 {
        if x < 4 {
            0
        } else if y < 4 {
            7
        } else {
            1000
        }
    };
    let p16 = d.join("l16.png");
    write_gray16(
        &p16,
        w,
        h,
        (0..w * h).map(|i| label(i % w, i / w)).collect(),
    );
    let l = load(&p16, &LoadOptions::default()).unwrap();
    assert_eq!(l.format, MaskFormat::LabelPng);
    assert_eq!(l.masks.len(), 2);
    let ids: Vec<_> = l
        .masks
        .entries
        .iter()
        .map(|e| e.source_id.clone().unwrap())
        .collect();
    assert_eq!(ids, ["7", "1000"]);
    assert_eq!(l.masks.entries[0].mask, rect(Size::new(w, h), 4, 0, 12, 4));
    // 8-bit, with 7 as the ignore value: labels 0 and 200 remain.
    let p8 = d.join("l8.bin");
    write_gray8(
        &p8,
        w,
        h,
        (0..w * h)
            .map(|i| (label(i % w, i / w) % 256) as u8)
            .map(|v| if v == 232 { 200 } else { v })
            .collect(),
    );
    let opts = LoadOptions {
        label_ignore: 7,
        ..Default::default()
    };
    let l = load(&p8, &opts).unwrap();
    let ids: Vec<_> = l
        .masks
        .entries
        .iter()
        .map(|e| e.source_id.clone().unwrap())
        .collect();
    assert_eq!(ids, ["0", "200"]);
    assert_eq!(l.masks.entries[0].mask, rect(Size::new(w, h), 0, 0, 4, 8));
}

#[test]
fn npy_bool_and_u8_stacks_and_label_map() {
    let d = temp_dir("npy");
    let frame = Size::new(5, 4);
    let masks = [
        rect(frame, 0, 0, 2, 2),
        rect(frame, 1, 1, 5, 4),
        Mask::empty(frame),
    ];
    let mut data = Vec::new();
    for m in &masks {
        data.extend(m.to_full().iter().map(|&b| b as u8));
    }
    for descr in ["|b1", "|u1"] {
        let p = d.join(format!("stack{}.npy", &descr[1..]));
        std::fs::write(&p, npy_bytes(descr, false, &[3, 4, 5], &data)).unwrap();
        let l = load(&p, &LoadOptions::default()).unwrap();
        assert_eq!(l.format, MaskFormat::NpyStack);
        assert_eq!(l.masks.len(), 2, "the empty mask is dropped");
        assert_eq!(l.empty_dropped, 1);
        assert!(l.warnings.iter().any(|w| w.contains("empty")));
        assert_eq!(l.masks.entries[0].mask, masks[0]);
        assert_eq!(l.masks.entries[1].mask, masks[1]);
    }
    // Fortran order of the same stack.
    let (n, h, w) = (3usize, 4usize, 5usize);
    let mut fdata = vec![0u8; n * h * w];
    for k in 0..n {
        for y in 0..h {
            for x in 0..w {
                fdata[k + n * (y + h * x)] = data[(k * h + y) * w + x];
            }
        }
    }
    let p = d.join("fortran.npy");
    std::fs::write(&p, npy_bytes("|u1", true, &[3, 4, 5], &fdata)).unwrap();
    let l = load(&p, &LoadOptions::default()).unwrap();
    assert_eq!(l.masks.entries[1].mask, masks[1]);
    // int32 label map with -1 pixels as a label of its own and 0 unlabelled.
    let labels: Vec<i32> = (0..20)
        .map(|i| {
            if i % 5 < 2 {
                0
            } else if i < 10 {
                3
            } else {
                -1
            }
        })
        .collect();
    let raw: Vec<u8> = labels.iter().flat_map(|v| v.to_le_bytes()).collect();
    let p = d.join("labels.dat");
    std::fs::write(&p, npy_bytes("<i4", false, &[4, 5], &raw)).unwrap();
    let l = load(&p, &LoadOptions::default()).unwrap();
    assert_eq!(l.format, MaskFormat::NpyLabelMap);
    assert_eq!(l.masks.len(), 2);
    assert_eq!(l.masks.entries[0].mask, rect(frame, 2, 0, 5, 2));
}

#[test]
fn sam_folder() {
    let d = temp_dir("sam");
    let (w, h) = (10u32, 6u32);
    let masks = [
        rect(Size::new(w, h), 0, 0, 3, 3),
        rect(Size::new(w, h), 5, 2, 10, 6),
    ];
    let mut csv = String::from("id,area,bbox_x0,bbox_y0,bbox_w,bbox_h,point_input_x,point_input_y,predicted_iou,stability_score,crop_box_x0,crop_box_y0,crop_box_w,crop_box_h\n");
    for (i, m) in masks.iter().enumerate() {
        write_gray8(
            &d.join(format!("{i}.png")),
            w,
            h,
            m.to_full()
                .iter()
                .map(|&b| if b { 255 } else { 0 })
                .collect(),
        );
        csv.push_str(&format!(
            "{i},{},0,0,1,1,1.5,1.5,0.{}5,0.9,0,0,{w},{h}\n",
            m.pixel_count(),
            8 - i
        ));
    }
    std::fs::write(d.join("metadata.csv"), csv).unwrap();
    let l = load(&d, &LoadOptions::default()).unwrap();
    assert_eq!(l.format, MaskFormat::SamFolder);
    assert_eq!(l.masks.entries[0].mask, masks[0]);
    assert_eq!(l.masks.entries[1].mask, masks[1]);
    assert_eq!(l.masks.entries[1].score, Some(0.75));
    // The metadata.csv path itself works too.
    let l2 = load(&d.join("metadata.csv"), &LoadOptions::default()).unwrap();
    assert_eq!(l2.masks, l.masks);
    // A missing PNG names the PNG.
    std::fs::remove_file(d.join("1.png")).unwrap();
    let e = load(&d, &LoadOptions::default()).unwrap_err();
    assert_names(&e, &d.join("1.png"));
}

#[test]
fn resized_to_the_graph_frame_with_aspect_warning() {
    let d = temp_dir("resize");
    let frame = Size::new(32, 24);
    let mut masks = Masks::new(frame);
    masks.push(rect(frame, 8, 6, 24, 18), None, None);
    let p = d.join("m.json");
    write_coco_rle_json(&p, &masks).unwrap();
    let opts = LoadOptions {
        graph_frame: Some(Size::new(64, 48)),
        expected_image_size: Some(Size::new(320, 240)),
        label_ignore: 0,
    };
    let l = load(&p, &opts).unwrap();
    assert!(l.warnings.is_empty(), "{:?}", l.warnings);
    assert_eq!(l.native_size, frame);
    assert_eq!(l.masks.frame, Size::new(64, 48));
    assert_eq!(
        l.masks.entries[0].mask,
        rect(Size::new(64, 48), 16, 12, 48, 36)
    );
    // 3% aspect difference: warned, still loaded.
    let opts = LoadOptions {
        expected_image_size: Some(Size::new(330, 240)),
        ..opts
    };
    let l = load(&p, &opts).unwrap();
    assert!(
        l.warnings.iter().any(|w| w.contains("aspect")),
        "{:?}",
        l.warnings
    );
}

// ------------------------------------------------------------------------------ bad inputs

#[test]
fn truncated_rle_is_an_error_naming_the_file() {
    let d = temp_dir("bad_trunc");
    let p = d.join("t.json");
    // "T" starts a multi-group number and ends.
    std::fs::write(
        &p,
        r#"[{"segmentation": {"size": [10, 10], "counts": "T"}}]"#,
    )
    .unwrap();
    let e = load(&p, &LoadOptions::default()).unwrap_err();
    assert!(matches!(e, MaskError::Rle { record: 0, .. }), "{e}");
    assert_names(&e, &p);
    // A truncated JSON document.
    std::fs::write(&p, r#"[{"segmentation": {"size": [10, 10], "counts": "T3"#).unwrap();
    let e = load(&p, &LoadOptions::default()).unwrap_err();
    assert!(matches!(e, MaskError::Corrupt { .. }), "{e}");
    assert_names(&e, &p);
}

#[test]
fn garbled_rle_is_an_error_naming_the_file() {
    let d = temp_dir("bad_garbled");
    let p = d.join("g.json");
    std::fs::write(
        &p,
        r#"[{"segmentation": {"size": [10, 10], "counts": "T3 {~"}}]"#,
    )
    .unwrap();
    let e = load(&p, &LoadOptions::default()).unwrap_err();
    assert!(
        matches!(
            e,
            MaskError::Rle {
                source: mesa_masks::RleError::BadChar { .. },
                ..
            }
        ),
        "{e}"
    );
    assert_names(&e, &p);
    // Negative counts in an uncompressed list.
    std::fs::write(
        &p,
        r#"[{"segmentation": {"size": [2, 2], "counts": [1, -1, 4]}}]"#,
    )
    .unwrap();
    let e = load(&p, &LoadOptions::default()).unwrap_err();
    assert_names(&e, &p);
    // Polygons are not RLE.
    std::fs::write(&p, r#"[{"segmentation": [[0, 0, 1, 1, 2, 0]]}]"#).unwrap();
    let e = load(&p, &LoadOptions::default()).unwrap_err();
    assert!(e.to_string().contains("polygon"), "{e}");
    assert_names(&e, &p);
}

#[test]
fn counts_not_summing_to_h_w_is_an_error() {
    let d = temp_dir("bad_sum");
    let p = d.join("s.json");
    for counts in [r#""T3""#, "[10, 20, 30]"] {
        // 100 pixels expected: "T3" is 100 but the size says 9x10; the list sums to 60.
        std::fs::write(
            &p,
            format!(r#"[{{"segmentation": {{"size": [9, 10], "counts": {counts}}}}}]"#),
        )
        .unwrap();
        let e = load(&p, &LoadOptions::default()).unwrap_err();
        assert!(
            matches!(
                e,
                MaskError::Rle {
                    source: mesa_masks::RleError::SumMismatch { expected: 90, .. },
                    ..
                }
            ),
            "{e}"
        );
        assert_names(&e, &p);
    }
}

#[test]
fn png_of_the_wrong_size_is_an_error() {
    let d = temp_dir("bad_png_size");
    let p = d.join("l.png");
    write_gray8(&p, 100, 100, vec![1; 100 * 100]);
    let opts = LoadOptions {
        graph_frame: Some(Size::new(640, 480)),
        expected_image_size: Some(Size::new(640, 480)),
        label_ignore: 0,
    };
    let e = load(&p, &opts).unwrap_err();
    assert!(matches!(e, MaskError::SizeMismatch { .. }), "{e}");
    assert_names(&e, &p);
    // Masks exactly in the graph frame are accepted whatever the image's aspect.
    write_gray8(&p, 640, 480, vec![1; 640 * 480]);
    let opts_eth = LoadOptions {
        expected_image_size: Some(Size::new(739, 458)),
        ..opts
    };
    assert!(load(&p, &opts_eth).unwrap().warnings.is_empty());
    // Half the image size is fine (a resize).
    write_gray8(&p, 320, 240, vec![1; 320 * 240]);
    let l = load(&p, &opts).unwrap();
    assert_eq!(l.masks.entries[0].mask.pixel_count(), 640 * 480);
}

#[test]
fn empty_file_is_an_error() {
    let d = temp_dir("bad_empty");
    for name in ["e.json", "e.png", "e.npy", "e"] {
        let p = d.join(name);
        std::fs::write(&p, b"").unwrap();
        let e = load(&p, &LoadOptions::default()).unwrap_err();
        assert!(matches!(e, MaskError::EmptyFile { .. }), "{e}");
        assert_names(&e, &p);
    }
}

#[test]
fn zero_masks_is_an_error() {
    let d = temp_dir("bad_zero");
    let p = d.join("z.json");
    std::fs::write(&p, "[]").unwrap();
    let e = load(&p, &LoadOptions::default()).unwrap_err();
    assert!(matches!(e, MaskError::NoMasks { .. }), "{e}");
    assert_names(&e, &p);
    // All masks empty.
    std::fs::write(
        &p,
        r#"{"annotations": [{"segmentation": {"size": [4, 4], "counts": [16]}}]}"#,
    )
    .unwrap();
    let e = load(&p, &LoadOptions::default()).unwrap_err();
    assert!(matches!(e, MaskError::NoMasks { .. }), "{e}");
    // An all-zero label map.
    let p = d.join("z.png");
    write_gray8(&p, 8, 8, vec![0; 64]);
    let e = load(&p, &LoadOptions::default()).unwrap_err();
    assert!(matches!(e, MaskError::NoMasks { .. }), "{e}");
    assert_names(&e, &p);
}

#[test]
fn unknown_format_is_an_error() {
    let d = temp_dir("bad_unknown");
    let p = d.join("u.json");
    std::fs::write(&p, "hello, world").unwrap();
    let e = load(&p, &LoadOptions::default()).unwrap_err();
    assert!(matches!(e, MaskError::UnknownFormat { .. }), "{e}");
    assert_names(&e, &p);
    std::fs::write(&p, r#"{"masks": []}"#).unwrap();
    let e = load(&p, &LoadOptions::default()).unwrap_err();
    assert!(matches!(e, MaskError::UnknownFormat { .. }), "{e}");
    // A folder without metadata.csv.
    let e = load(&d, &LoadOptions::default()).unwrap_err();
    assert!(matches!(e, MaskError::UnknownFormat { .. }), "{e}");
    assert_names(&e, &d);
    // A missing file is an I/O error naming it.
    let e = load(&d.join("missing.json"), &LoadOptions::default()).unwrap_err();
    assert_names(&e, &d.join("missing.json"));
}

#[test]
fn bad_npy_files_are_errors() {
    let d = temp_dir("bad_npy");
    let p = d.join("b.npy");
    let cases: Vec<Vec<u8>> = vec![
        // Truncated data.
        npy_bytes("|u1", false, &[2, 4, 5], &[1; 10]),
        // Huge shape.
        npy_bytes("|u1", false, &[1 << 40, 1 << 40, 5], &[1; 10]),
        // Float dtype.
        npy_bytes("<f4", false, &[1, 1], &[0; 4]),
        // 1-D.
        npy_bytes("|u1", false, &[4], &[1; 4]),
        // Garbled header.
        b"\x93NUMPY\x01\x00\x10\x00{'descr': <<<<<".to_vec(),
    ];
    for (i, bytes) in cases.iter().enumerate() {
        std::fs::write(&p, bytes).unwrap();
        let e = load(&p, &LoadOptions::default()).unwrap_err();
        assert!(matches!(e, MaskError::Corrupt { .. }), "case {i}: {e}");
        assert_names(&e, &p);
    }
}

#[test]
fn corrupt_png_is_an_error() {
    let d = temp_dir("bad_png");
    let p = d.join("c.png");
    write_gray8(&p, 16, 16, vec![3; 256]);
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    let e = load(&p, &LoadOptions::default()).unwrap_err();
    assert!(matches!(e, MaskError::Corrupt { .. }), "{e}");
    assert_names(&e, &p);
}

#[test]
fn scannet_label_maps() {
    let Some(scene) = mesa_testkit::require_data("scannet-scene0002") else {
        return;
    };
    let dir = scene.join("label-filt");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let p = entry.unwrap().path();
        let opts = LoadOptions {
            graph_frame: Some(Size::new(640, 480)),
            expected_image_size: Some(Size::new(1296, 968)),
            label_ignore: 0,
        };
        let l = load(&p, &opts).unwrap();
        assert_eq!(l.format, MaskFormat::LabelPng);
        assert_eq!(l.native_size, Size::new(1296, 968));
        assert!(
            l.masks.len() >= 2,
            "{}: {} masks",
            p.display(),
            l.masks.len()
        );
        // Label masks are disjoint: their pixel counts sum to at most the frame.
        let total: u64 = l.masks.entries.iter().map(|e| e.mask.pixel_count()).sum();
        assert!(total <= 640 * 480);
        n += 1;
    }
    assert_eq!(n, 16);
}

/// Found by `cargo fuzz` (target `npy`): a header of nested brackets made npyz's header parser
/// take seconds; it must be refused at once, naming the file.
#[test]
fn npy_header_with_deeply_nested_brackets_is_refused_quickly() {
    let dir = temp_dir("npy-nesting");
    let path = dir.join("nested.npy");
    let mut header = String::from("{'descr': '|b1', 'fortran_order': False, 'shape': ");
    header.push_str(&"[".repeat(48));
    header.push_str("(2, 2), }");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    bytes.extend_from_slice(&[1, 0, 0, 1]);
    std::fs::write(&path, &bytes).unwrap();
    let e = load(&path, &LoadOptions::default()).unwrap_err();
    assert_names(&e, &path);
    assert!(e.to_string().contains("nests brackets"), "{e}");
}

/// SAM's automatic-mask output saved with `np.save` is a 1-D pickled object array: the hint to
/// convert it was only in the dtype check that runs after the shape check, which refuses 1-D
/// first, so the user saw "shape [N] has 1 dimensions" instead.
#[test]
fn pickled_sam_npy_gets_the_conversion_hint() {
    let d = temp_dir("pickled_npy");
    // A pickle (protocol 2) stream's first bytes stand in for the data: only the header is read.
    let pickle = b"\x80\x02cnumpy.core.multiarray\n_reconstruct\nq\x00cnumpy\nndarray\nq\x01K\x00.";
    for (name, shape) in [
        ("sam.npy", vec![3usize]),
        ("one.npy", vec![]),
        ("grid.npy", vec![2, 2]),
    ] {
        let p = d.join(name);
        std::fs::write(&p, npy_bytes("|O", false, &shape, pickle)).unwrap();
        let e = load(&p, &LoadOptions::default()).unwrap_err();
        assert!(matches!(e, MaskError::PickledNpy { .. }), "{name}: {e}");
        let msg = e.to_string();
        assert!(msg.contains("tools/sam_npy_to_rle.py"), "{name}: {msg}");
        assert!(msg.contains("pickled object array"), "{name}: {msg}");
        assert_names(&e, &p);
    }
    // A header npyz refuses (no `fortran_order`) that still declares `|O`: the hint, not "bad
    // header".
    let mut header = String::from("{'descr': '|O', 'shape': (3,), }");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    bytes.extend_from_slice(pickle);
    let p = d.join("odd-header.npy");
    std::fs::write(&p, bytes).unwrap();
    let e = load(&p, &LoadOptions::default()).unwrap_err();
    assert!(matches!(e, MaskError::PickledNpy { .. }), "{e}");
    assert_names(&e, &p);
}
