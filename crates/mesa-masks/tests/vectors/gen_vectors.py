"""Generates pycocotools RLE test vectors (run once; output committed).

Command (from the repo root):
    .venv/bin/python crates/mesa-masks/tests/vectors/gen_vectors.py > crates/mesa-masks/tests/vectors/pycocotools_rle.json
"""
import json

import numpy as np
from pycocotools import mask as maskUtils

rng = np.random.default_rng(20261212)
cases = []


def add(name, m, draw=None):
    m = np.asfortranarray(m.astype(np.uint8))
    rle = maskUtils.encode(m)
    h, w = m.shape
    cases.append({
        "name": name,
        "size": [int(h), int(w)],
        # Small masks list their rows; big ones give fill ops [y0, y1, x0, x1, value] applied
        # in order to a zero mask instead.
        **({"draw": draw} if draw else {"rows": ["".join("1" if v else "0" for v in row) for row in m]}),
        "counts": rle["counts"].decode("ascii"),
        "area": int(maskUtils.area(rle)),
        "bbox_xywh": [float(v) for v in maskUtils.toBbox(rle)],
    })


add("empty_5x7", np.zeros((5, 7)))
add("full_5x7", np.ones((5, 7)))
add("single_pixel", np.eye(1, 9 * 6, 23).reshape(6, 9))
r = np.zeros((24, 32)); r[5:17, 3:29] = 1
add("rectangle_32x24", r)
yy, xx = np.mgrid[0:40, 0:50]
add("disc_50x40", (xx - 24.5) ** 2 + (yy - 19.5) ** 2 < 15 ** 2)
add("ring_50x40", ((xx - 24.5) ** 2 + (yy - 19.5) ** 2 < 18 ** 2) & ((xx - 24.5) ** 2 + (yy - 19.5) ** 2 > 9 ** 2))
add("checker_16x12", (xx[:12, :16] + yy[:12, :16]) % 2)
add("random_sparse_40x30", rng.random((30, 40)) < 0.1)
add("random_dense_40x30", rng.random((30, 40)) < 0.6)
big = np.zeros((480, 640)); big[100:400, 50:600] = 1; big[200:300, 200:260] = 0
add("big_640x480_hole", big, draw=[[100, 400, 50, 600, 1], [200, 300, 200, 260, 0]])
print(json.dumps(cases))
