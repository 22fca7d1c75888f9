//! `tools/sam_npy_to_rle.py`: a pickled list of SAM dicts → COCO RLE JSON that `load` reads.

mod common;

use std::process::Command;

use mesa_core::{Mask, PixelBox, Size};
use mesa_masks::{load, LoadOptions, MaskFormat};

#[test]
fn converts_pickled_sam_npy_to_rle_json() {
    let Some(py) = mesa_testkit::require_python_modules(&["numpy"]) else {
        return;
    };
    let d = common::temp_dir("sam_npy_tool");
    let npy = d.join("sam.npy");
    let json = d.join("sam.json");
    let (w, h) = (64u32, 48u32);
    // Rectangles [x0, y0, x1, y1] and one disc, drawn both here and in Python.
    let rects = [[0u32, 0, 64, 48], [10, 5, 30, 40], [40, 20, 41, 21]];
    let script = format!(
        r#"
import numpy as np
h, w = {h}, {w}
out = []
for i, (x0, y0, x1, y1) in enumerate({rects:?}):
    m = np.zeros((h, w), dtype=bool); m[y0:y1, x0:x1] = True
    out.append({{"segmentation": m, "bbox": [x0, y0, x1 - x0, y1 - y0], "area": int(m.sum()),
                "predicted_iou": 0.5 + 0.1 * i, "stability_score": 0.9}})
yy, xx = np.mgrid[0:h, 0:w]
m = (xx - 40) ** 2 + (yy - 30) ** 2 < 100
out.append({{"segmentation": m, "bbox": [0, 0, 1, 1], "area": int(m.sum()), "predicted_iou": 0.99}})
np.save(r"{}", np.array(out, dtype=object), allow_pickle=True)
"#,
        npy.display()
    );
    let st = Command::new(&py).args(["-c", &script]).status().unwrap();
    assert!(st.success(), "making the pickled npy failed");
    let tool = mesa_testkit::project_root().join("tools/sam_npy_to_rle.py");
    let out = Command::new(&py)
        .arg(&tool)
        .arg(&npy)
        .arg(&json)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let l = load(&json, &LoadOptions::default()).unwrap();
    assert_eq!(l.format, MaskFormat::CocoRle);
    assert_eq!(l.native_size, Size::new(w, h));
    let frame = Size::new(w, h);
    let mut expected: Vec<Mask> = rects
        .iter()
        .map(|r| {
            Mask::from_fn(
                frame,
                PixelBox {
                    x0: r[0],
                    y0: r[1],
                    x1: r[2],
                    y1: r[3],
                },
                |_, _| true,
            )
        })
        .collect();
    expected.push(Mask::from_fn(
        frame,
        PixelBox {
            x0: 0,
            y0: 0,
            x1: w,
            y1: h,
        },
        |x, y| (x as i32 - 40).pow(2) + (y as i32 - 30).pow(2) < 100,
    ));
    assert_eq!(l.masks.len(), expected.len());
    for (i, (got, want)) in l.masks.entries.iter().zip(&expected).enumerate() {
        assert_eq!(&got.mask, want, "mask {i}");
    }
    assert_eq!(l.masks.entries[3].score, Some(0.99));

    // A non-pickle input is refused with exit 2 and the file named.
    let bad = d.join("plain.npy");
    let st = Command::new(&py)
        .args([
            "-c",
            &format!(
                "import numpy as np; np.save(r'{}', np.zeros((2, 3)))",
                bad.display()
            ),
        ])
        .status()
        .unwrap();
    assert!(st.success());
    let out = Command::new(&py)
        .arg(&tool)
        .arg(&bad)
        .arg(d.join("x.json"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("plain.npy"));
}
