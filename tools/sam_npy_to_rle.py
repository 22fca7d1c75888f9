#!/usr/bin/env python3
"""Convert the MESA authors' pickled SAM `.npy` to COCO RLE JSON (mesa-rs mask format 2).

The input is what the reference segmentor writes with `np.save`: a 1-D object array (a pickled
list) of SAM automatic-mask-generator dicts, each with `segmentation` (bool H×W) and `bbox`
(x, y, w, h), and usually `area`, `predicted_iou`, `stability_score`.

The output is a JSON list of records
    {"segmentation": {"size": [h, w], "counts": "<compressed RLE>"}, "area": n,
     "bbox": [x, y, w, h], "predicted_iou": s, "stability_score": s, "id": i}
with pycocotools-compatible compressed counts (implemented here with numpy only).

Usage: python tools/sam_npy_to_rle.py IN.npy OUT.json
Loading a pickle runs code from the file: only convert files you trust.
"""
import json
import sys

import numpy as np


def rle_counts(mask):
    """Column-major run lengths of a bool H×W mask, starting with a run of zeros."""
    flat = np.asarray(mask, dtype=bool).flatten(order="F")
    if flat.size == 0:
        return [0]
    change = np.flatnonzero(flat[1:] != flat[:-1]) + 1
    bounds = np.concatenate(([0], change, [flat.size]))
    runs = np.diff(bounds).tolist()
    if flat[0]:
        runs = [0] + runs
    return [int(r) for r in runs]


def counts_to_string(counts):
    """pycocotools' rleToString: LEB128-like 5-bit groups, delta against counts[i-2] for i > 2."""
    out = []
    for i, c in enumerate(counts):
        x = int(c)
        if i > 2:
            x -= int(counts[i - 2])
        more = True
        while more:
            ch = x & 0x1F
            x >>= 5  # arithmetic shift, as in C for the signed long
            more = (x != -1) if (ch & 0x10) else (x != 0)
            if more:
                ch |= 0x20
            out.append(chr(ch + 48))
    return "".join(out)


def convert(masks):
    records = []
    for i, m in enumerate(masks):
        if not isinstance(m, dict) or "segmentation" not in m:
            raise ValueError(f"element {i} is not a SAM dict with a 'segmentation'")
        seg = np.asarray(m["segmentation"])
        if seg.ndim != 2:
            raise ValueError(f"element {i}: segmentation has shape {seg.shape}, expected H×W")
        seg = seg.astype(bool)
        h, w = seg.shape
        counts = rle_counts(seg)
        rec = {
            "segmentation": {"size": [int(h), int(w)], "counts": counts_to_string(counts)},
            "area": int(seg.sum()),
        }
        if "bbox" in m:
            rec["bbox"] = [float(v) for v in m["bbox"]]
        for key in ("predicted_iou", "stability_score"):
            if key in m:
                rec[key] = float(m[key])
        rec["id"] = i
        records.append(rec)
    return records


def main(argv):
    if len(argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    src, dst = argv[1], argv[2]
    try:
        data = np.load(src, allow_pickle=True)
    except Exception as e:  # noqa: BLE001 - report any loading failure with the file name
        print(f"error: {src}: cannot load: {e}", file=sys.stderr)
        return 2
    if isinstance(data, np.ndarray) and data.dtype == object:
        masks = list(data.ravel()) if data.ndim > 0 else [data.item()]
        if len(masks) == 1 and isinstance(masks[0], (list, tuple)):
            masks = list(masks[0])
    else:
        print(f"error: {src}: not a pickled list of SAM dicts (dtype {getattr(data, 'dtype', '?')})",
              file=sys.stderr)
        return 2
    try:
        records = convert(masks)
    except ValueError as e:
        print(f"error: {src}: {e}", file=sys.stderr)
        return 2
    with open(dst, "w") as f:
        json.dump(records, f)
        f.write("\n")
    print(f"{src}: {len(records)} masks -> {dst}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
