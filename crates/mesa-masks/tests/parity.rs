//! RLE parity with strings written by pycocotools (vectors/README.md).

use mesa_core::{Mask, Size};
use mesa_masks::Rle;
use serde_json::Value;

fn vectors() -> Vec<(String, Mask, String, u64, [f64; 4])> {
    let text = include_str!("vectors/pycocotools_rle.json");
    let v: Value = serde_json::from_str(text).unwrap();
    v.as_array()
        .unwrap()
        .iter()
        .map(|c| {
            let h = c["size"][0].as_u64().unwrap() as u32;
            let w = c["size"][1].as_u64().unwrap() as u32;
            let mut full = vec![false; (w * h) as usize];
            if let Some(rows) = c.get("rows") {
                for (y, row) in rows.as_array().unwrap().iter().enumerate() {
                    for (x, ch) in row.as_str().unwrap().bytes().enumerate() {
                        full[y * w as usize + x] = ch == b'1';
                    }
                }
            } else {
                for op in c["draw"].as_array().unwrap() {
                    let o: Vec<u64> = op
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|x| x.as_u64().unwrap())
                        .collect();
                    for y in o[0]..o[1] {
                        for x in o[2]..o[3] {
                            full[(y * w as u64 + x) as usize] = o[4] == 1;
                        }
                    }
                }
            }
            let bb: Vec<f64> = c["bbox_xywh"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            (
                c["name"].as_str().unwrap().to_string(),
                Mask::from_full(Size::new(w, h), &full).unwrap(),
                c["counts"].as_str().unwrap().to_string(),
                c["area"].as_u64().unwrap(),
                [bb[0], bb[1], bb[2], bb[3]],
            )
        })
        .collect()
}

#[test]
fn encode_matches_pycocotools_strings() {
    let vs = vectors();
    assert!(vs.len() >= 10);
    for (name, mask, counts, area, _) in &vs {
        let rle = Rle::encode(mask);
        assert_eq!(&rle.to_compressed_string(), counts, "{name}");
        assert_eq!(rle.area(), *area, "{name}");
    }
}

#[test]
fn decode_of_pycocotools_strings_gives_the_drawn_masks() {
    for (name, mask, counts, area, bbox) in vectors() {
        let f = mask.frame();
        let rle = Rle::from_compressed_str(f.height, f.width, &counts).unwrap();
        let back = rle.decode().unwrap();
        assert_eq!(back, mask, "{name}");
        assert_eq!(back.pixel_count(), area, "{name}");
        let b = back.bbox();
        assert_eq!(
            [
                b.x0 as f64,
                b.y0 as f64,
                b.width() as f64,
                b.height() as f64
            ],
            bbox,
            "{name}"
        );
    }
}
