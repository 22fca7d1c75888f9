#!/usr/bin/env python3
"""MegaDepth-1500 (LoFTR's scene-info npz files) -> SuperGlue `pairs_with_gt` text lines.

The npz files (`megadepth_test_1500_scene_info/*.npz`) hold pickled object arrays, which only
numpy reads, so this one step runs in Python (the project venv has numpy); the result is read by
`cargo xtask eval pairs --root MEGADEPTH_ROOT --pairs OUT.txt` (pose metrics; MegaDepth's HDF5
depth is not read).

Per pair `(i, j)` of `pair_infos`: `image_paths[i] image_paths[j] 0 0 K_i(9) K_j(9) T_0to1(16)`
with `poses` = camera-from-world 4x4 (LoFTR's convention), so T_0to1 = poses[j] @ inv(poses[i]).
Intrinsics are those of the images as stored (no resizing). Usage:

    .venv/bin/python tools/megadepth_pairs.py SCENE.npz [SCENE.npz ...] > megadepth_1500.txt
"""

import argparse
import sys

import numpy as np


def lines_for(npz_path):
    info = np.load(npz_path, allow_pickle=True)
    for key in ("image_paths", "intrinsics", "poses", "pair_infos"):
        if key not in info:
            raise SystemExit(f"{npz_path}: no `{key}` array (not a LoFTR scene-info file)")
    paths, ks, poses = info["image_paths"], info["intrinsics"], info["poses"]
    for n, pair in enumerate(info["pair_infos"]):
        (i, j) = pair[0]
        if paths[i] is None or paths[j] is None:
            raise SystemExit(f"{npz_path}: pair {n} refers to an image without a path")
        k0 = np.asarray(ks[i], dtype=np.float64).reshape(3, 3)
        k1 = np.asarray(ks[j], dtype=np.float64).reshape(3, 3)
        p0 = np.asarray(poses[i], dtype=np.float64).reshape(4, 4)
        p1 = np.asarray(poses[j], dtype=np.float64).reshape(4, 4)
        t = p1 @ np.linalg.inv(p0)
        nums = [0, 0, *k0.ravel(), *k1.ravel(), *t.ravel()]
        yield " ".join([str(paths[i]), str(paths[j])] + [repr(float(v)) for v in nums])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("npz", nargs="+", help="LoFTR scene-info npz files")
    args = ap.parse_args()
    count = 0
    for path in args.npz:
        for line in lines_for(path):
            print(line)
            count += 1
    print(f"{count} pairs", file=sys.stderr)


if __name__ == "__main__":
    main()
