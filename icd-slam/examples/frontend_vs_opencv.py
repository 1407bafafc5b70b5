#!/usr/bin/env python3
"""Front-end speed, icd-slam vs OpenCV, side by side (issue 22's benchmark).

Both sides run the same VINS-Fusion feature-tracker steps on the same frames and parameters,
one core each (OpenCV: cv2.setNumThreads(1)): CLAHE (3.0, 8x8), pyramidal LK of the previous
frame's points (21x21, maxLevel 3, 30 iterations / 0.01), the reverse check (maxLevel 1, initial
flow, <= 0.5 px), the 1-px border, the min-distance mask (long tracks first) and
goodFeaturesToTrack topping up to 150 features (quality 0.01, min distance 30 px at 752 px
width, scaled). PNG decoding is outside the timed part on both sides. Rounds alternate
(Rust, OpenCV, Rust, ...) in this one process tree, and the per-frame medians of each round
are reported with their ratio.

Sequences: the real EuRoC V1_01 frames (752x480, static), and a moving 346x260 sequence made
here from the first EuRoC frame: a virtual Davis-like camera (fx = 173 px) that rotates at up
to 2 rad/s at 30 Hz in front of the (undistorted-enough) image plane, rendered with bilinear
warps (cv2.warpPerspective). The moving frames are written as 8-bit PNGs so both sides read the
same pixels.

Usage (from the workspace root, after
`cargo build --release -p icd-slam --example bench_frontend`):
    python3 icd-slam/examples/frontend_vs_opencv.py [--rounds 5] [--data ../shared/data]
Needs numpy and opencv-python-headless (PyPI); neither is part of the project's build or tests.
"""
import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np

MAX_CNT = 150
QUALITY = 0.01
MIN_DIST_AT_752 = 30.0
CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01)


def in_border(p, w, h):
    x, y = int(round(float(p[0]))), int(round(float(p[1])))
    return 1 <= x < w - 1 and 1 <= y < h - 1


def opencv_round(paths):
    """Per-frame wall times [ms] of the VINS steps in OpenCV over `paths`."""
    cv2.setNumThreads(1)
    images = [cv2.imread(p, cv2.IMREAD_GRAYSCALE) for p in paths]
    h, w = images[0].shape
    min_dist = MIN_DIST_AT_752 * w / 752.0
    clahe = cv2.createCLAHE(3.0, (8, 8))
    prev, prev_pts, track_cnt = None, np.zeros((0, 1, 2), np.float32), []
    times, counts = [], []
    for img in images:
        t0 = time.perf_counter()
        cur = clahe.apply(img)
        cur_pts = np.zeros((0, 1, 2), np.float32)
        cnt = []
        if len(prev_pts) > 0:
            nxt, st, _ = cv2.calcOpticalFlowPyrLK(prev, cur, prev_pts, None, winSize=(21, 21),
                                                  maxLevel=3, criteria=CRITERIA)
            rev, st2, _ = cv2.calcOpticalFlowPyrLK(cur, prev, nxt, prev_pts.copy(), winSize=(21, 21),
                                                   maxLevel=1, criteria=CRITERIA,
                                                   flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
            d = np.linalg.norm((rev - prev_pts).reshape(-1, 2), axis=1)
            keep = [bool(st[i] and st2[i] and d[i] <= 0.5 and in_border(nxt[i, 0], w, h))
                    for i in range(len(prev_pts))]
            cur_pts = nxt[np.array(keep, bool)]
            cnt = [track_cnt[i] + 1 for i in range(len(keep)) if keep[i]]
        mask = np.full((h, w), 255, np.uint8)
        order = sorted(range(len(cnt)), key=lambda i: -cnt[i])
        kept, kept_cnt = [], []
        r = int(round(min_dist))
        for i in order:
            x, y = int(round(float(cur_pts[i, 0, 0]))), int(round(float(cur_pts[i, 0, 1])))
            if mask[y, x] == 255:
                kept.append(cur_pts[i])
                kept_cnt.append(cnt[i])
                cv2.circle(mask, (x, y), r, 0, -1)
        n_max = MAX_CNT - len(kept)
        pts = list(kept)
        if n_max > 0:
            new = cv2.goodFeaturesToTrack(cur, n_max, QUALITY, min_dist, mask=mask)
            if new is not None:
                pts += list(new.astype(np.float32))
                kept_cnt += [1] * len(new)
        t1 = time.perf_counter()
        times.append(1e3 * (t1 - t0))
        counts.append(len(pts))
        prev = cur
        prev_pts = np.array(pts, np.float32).reshape(-1, 1, 2)
        track_cnt = kept_cnt
    return times, counts


def rust_round(binary, list_file):
    out = subprocess.run([binary, "--list", list_file, "--json"], check=True,
                         capture_output=True, text=True).stdout
    r = json.loads(out)
    return r["frame_ms"], r["features"]


def moving_sequence(first_frame, out_dir, frames=150, rate_hz=30.0):
    """346x260 frames of a virtual camera rotating in front of the first EuRoC frame."""
    src = cv2.imread(first_frame, cv2.IMREAD_GRAYSCALE)
    k_src = np.array([[458.654, 0, 367.215], [0, 457.296, 248.375], [0, 0, 1]])
    k_dst = np.array([[172.99, 0, 163.336], [0, 172.983, 134.995], [0, 0, 1]])
    paths = []
    for i in range(frames):
        t = i / rate_hz
        # Angular rate up to 2 rad/s (UZH-FPV's p99 |w| is 1-6 rad/s), angles within +-0.2 rad
        # so the view stays inside the source image.
        yaw = 0.2 * math.sin(2 * math.pi * 0.8 * t)
        pitch = 0.12 * math.sin(2 * math.pi * 1.1 * t + 0.7)
        roll = 0.15 * math.sin(2 * math.pi * 0.6 * t + 1.3)
        r, _ = cv2.Rodrigues(np.array([pitch, yaw, roll]))
        # dst pixel -> bearing -> rotated -> source pixel.
        h = k_src @ r @ np.linalg.inv(k_dst)
        img = cv2.warpPerspective(src, h, (346, 260), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                  borderMode=cv2.BORDER_REFLECT_101)
        p = os.path.join(out_dir, f"frame_{i:04d}.png")
        cv2.imwrite(p, img)
        paths.append(p)
    return paths


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--data", default=os.path.join(os.path.dirname(__file__), "../../../shared/data"))
    ap.add_argument("--binary", default="target/release/examples/bench_frontend")
    args = ap.parse_args()
    euroc = os.path.join(args.data, "euroc/V1_01_easy_first5s_images/mav0/cam0")
    names = [l.split(",")[1].strip() for l in open(os.path.join(euroc, "data.csv")) if not l.startswith("#")]
    euroc_paths = [os.path.join(euroc, "data", n) for n in names]
    with tempfile.TemporaryDirectory() as tmp:
        moving = moving_sequence(euroc_paths[0], tmp)
        results = {}
        for label, paths in [("euroc_752x480", euroc_paths), ("moving_346x260", moving)]:
            lst = os.path.join(tmp, label + ".txt")
            with open(lst, "w") as f:
                f.write("\n".join(paths) + "\n")
            rust, cv = [], []
            for _ in range(args.rounds):
                t, n_rust = rust_round(args.binary, lst)
                rust.append(statistics.median(t[1:]))
                t, n_cv = opencv_round(paths)
                cv.append(statistics.median(t[1:]))
            results[label] = {
                "rust_ms_per_frame_median_of_rounds": statistics.median(rust),
                "opencv_ms_per_frame_median_of_rounds": statistics.median(cv),
                "ratio_rust_over_opencv": statistics.median([a / b for a, b in zip(rust, cv)]),
                "rust_rounds_ms": rust,
                "opencv_rounds_ms": cv,
                "rust_mean_features": sum(n_rust) / len(n_rust),
                "opencv_mean_features": sum(n_cv) / len(n_cv),
                "frames": len(paths),
            }
        print(json.dumps(results, indent=2))


if __name__ == "__main__":
    sys.exit(main())
