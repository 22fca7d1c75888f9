#!/usr/bin/env python3
"""OpenCV oracle for mesa-eval's two-view pose estimation (LoFTR protocol).

Reads correspondence sets as JSON and prints OpenCV's pose errors, one line per pair and run:

    name#run R_err t_err        (degrees; the `cargo xtask auc` format)

Input JSON: {"pairs": [{"name": str, "k0": [fx, fy, cx, cy], "k1": [...],
"cam1_from_cam0": [16 row-major], "matches": [[x0, y0, x1, y1], ...]}, ...]}.
Match coordinates are in the mesa-core image frame (centre of pixel (0, 0) at (0.5, 0.5));
intrinsics are OpenCV-convention, so 0.5 is subtracted before normalising, as mesa-eval does.

Protocol (LoFTR `estimate_pose`): points normalised by K; cv2.findEssentialMat(identity K,
threshold = thresh_px / mean(fx0, fy1, fx0, fy1), prob, method=RANSAC); every 3x3 candidate ->
cv2.recoverPose(E, p0, p1, identity, distanceThresh, mask); keep the candidate with most inliers.
Error: R = angle(R_est^T R_gt), t = angle between t's folded to <= 90 deg; failure -> 180, 180.

OpenCV's RANSAC uses a fixed internal seed, so run r > 0 feeds the correspondences in a
permutation drawn from numpy's default_rng([seed, r]) to sample other minimal sets.

Requires opencv-python-headless 4.x (pinned 4.14.0.94 in the project venv).
"""
import argparse
import json
import sys

import cv2
import numpy as np


METHODS = {"ransac": cv2.RANSAC, "magsac": cv2.USAC_MAGSAC}


def estimate_pose(kpts0, kpts1, k0, k1, thresh_px, conf, distance, method="ransac"):
    if len(kpts0) < 5:
        return None
    f_mean = np.mean([k0[0], k1[1], k0[0], k1[1]])
    norm_thresh = thresh_px / f_mean
    p0 = (kpts0 - 0.5 - np.array([k0[2], k0[3]])[None]) / np.array([k0[0], k0[1]])[None]
    p1 = (kpts1 - 0.5 - np.array([k1[2], k1[3]])[None]) / np.array([k1[0], k1[1]])[None]
    E, mask = cv2.findEssentialMat(p0, p1, np.eye(3), threshold=norm_thresh, prob=conf,
                                   method=METHODS[method])
    if E is None:
        return None
    best_num_inliers = 0
    ret = None
    for _E in np.split(E, len(E) / 3):
        n, R, t, _ = cv2.recoverPose(_E, p0, p1, np.eye(3), distance, mask=mask)
        if n > best_num_inliers:
            best_num_inliers = n
            ret = (R, t[:, 0], int(mask.sum()))
    return ret


def relative_pose_error(T_0to1, R, t):
    t_gt = T_0to1[:3, 3]
    n = np.linalg.norm(t) * np.linalg.norm(t_gt)
    with np.errstate(invalid="ignore", divide="ignore"):
        t_err = np.rad2deg(np.arccos(np.clip(np.dot(t, t_gt) / n, -1.0, 1.0)))
    t_err = np.minimum(t_err, 180 - t_err)
    R_gt = T_0to1[:3, :3]
    cos = np.clip((np.trace(np.dot(R.T, R_gt)) - 1) / 2, -1.0, 1.0)
    R_err = np.rad2deg(np.abs(np.arccos(cos)))
    fix = lambda v: 180.0 if np.isnan(v) else float(v)
    return fix(R_err), fix(t_err)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--input", required=True, help="correspondence sets (JSON, see above)")
    ap.add_argument("--output", help="write here instead of stdout")
    ap.add_argument("--runs", type=int, default=1, help="runs per pair (run 0 = input order)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the input permutations")
    ap.add_argument("--threshold", type=float, default=0.5, help="RANSAC threshold, px")
    ap.add_argument("--conf", type=float, default=0.99999, help="RANSAC confidence")
    ap.add_argument("--distance", type=float, default=50.0, help="recoverPose distanceThresh")
    ap.add_argument("--method", choices=sorted(METHODS), default="ransac",
                    help="findEssentialMat method: RANSAC (LoFTR protocol) or USAC_MAGSAC (MAGSAC++)")
    args = ap.parse_args()
    with open(args.input) as f:
        data = json.load(f)
    lines = [f"# opencv {cv2.__version__} findEssentialMat({args.method.upper()}, prob {args.conf}, "
             f"{args.threshold} px / mean focal) + recoverPose(distanceThresh {args.distance}); "
             f"runs {args.runs}, permutation seed {args.seed}"]
    for pair in data["pairs"]:
        m = np.asarray(pair["matches"], dtype=np.float64).reshape(-1, 4)
        T = np.asarray(pair["cam1_from_cam0"], dtype=np.float64).reshape(4, 4)
        for r in range(args.runs):
            order = np.arange(len(m)) if r == 0 else np.random.default_rng([args.seed, r]).permutation(len(m))
            mm = m[order]
            est = estimate_pose(mm[:, :2].copy(), mm[:, 2:].copy(), pair["k0"], pair["k1"],
                                args.threshold, args.conf, args.distance, args.method)
            if est is None:
                r_err, t_err = 180.0, 180.0
            else:
                r_err, t_err = relative_pose_error(T, est[0], est[1])
            lines.append(f"{pair['name']}#{r} {r_err:.6f} {t_err:.6f}")
    text = "\n".join(lines) + "\n"
    if args.output:
        with open(args.output, "w") as f:
            f.write(text)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
