#!/usr/bin/env python3
"""Peer timing: OpenCV's cv2.solvePnP on the 480 `bbox` problems of
testdata/pnp/problems.csv at 1 px noise (the problems of the criterion bench
`epnp_bbox8_sigma1` in benches/epnp.rs), one thread.

    pip install opencv-python-headless numpy   # if missing
    cargo bench -p bb8-benches --bench epnp -- epnp_bbox8   # ours, first
    python3 benches/opencv_pnp.py

Prints the median and mean microseconds per call for SOLVEPNP_EPNP, SQPNP and
ITERATIVE, and, when criterion's results for ours are in target/criterion,
the ratio of each to our medians (closed form and refined).
"""
import csv
import json
import pathlib
import statistics
import sys
import time

import cv2
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parent.parent
CSV = ROOT / "testdata" / "pnp" / "problems.csv"
CRITERION = ROOT / "target" / "criterion" / "epnp_bbox8_sigma1"
K = np.array([[572.4114, 0.0, 325.2611], [0.0, 573.57043, 242.04899], [0.0, 0.0, 1.0]])
FLAGS = [("EPNP", cv2.SOLVEPNP_EPNP), ("SQPNP", cv2.SOLVEPNP_SQPNP), ("ITERATIVE", cv2.SOLVEPNP_ITERATIVE)]
REPEATS = 40  # passes over the 480 problems per flag


def load():
    problems = []
    with open(CSV, newline="") as f:
        for row in csv.DictReader(f):
            if not row["set"].startswith("bbox") or float(row["sigma_px"]) != 1.0:
                continue
            obj = np.array(row["object_points_mm"].split(), dtype=np.float64).reshape(-1, 1, 3)
            img = np.array(row["image_points_px"].split(), dtype=np.float64).reshape(-1, 1, 2)
            problems.append((np.ascontiguousarray(obj), np.ascontiguousarray(img)))
    assert len(problems) == 480, len(problems)
    return problems


def time_flag(problems, flag):
    dist = np.zeros(5)
    for obj, img in problems:  # warm-up
        cv2.solvePnP(obj, img, K, dist, flags=flag)
    per_call = []
    clock = time.perf_counter_ns
    for _ in range(REPEATS):
        for obj, img in problems:
            t0 = clock()
            cv2.solvePnP(obj, img, K, dist, flags=flag)
            per_call.append(clock() - t0)
    return statistics.median(per_call) / 1e3, statistics.fmean(per_call) / 1e3


def ours():
    out = {}
    for name in ("closed_form", "refined"):
        est = CRITERION / name / "new" / "estimates.json"
        if est.exists():
            out[name] = json.loads(est.read_text())["median"]["point_estimate"] / 1e3
    return out


def main():
    cv2.setNumThreads(1)
    problems = load()
    print(f"OpenCV {cv2.__version__}, numpy {np.__version__}, python {sys.version.split()[0]}, 1 thread")
    print(f"480 bbox problems at sigma 1 px, {REPEATS} passes, time of each call\n")
    mine = ours()
    header = "| cv2.solvePnP flag | median us/call | mean us/call |"
    header += "".join(f" / ours {n} |" for n in mine)
    print(header)
    print("|---|---|---|" + "---|" * len(mine))
    for name, flag in FLAGS:
        med, mean = time_flag(problems, flag)
        ratios = "".join(f" {med / us:.1f}x |" for us in mine.values())
        print(f"| {name} | {med:.2f} | {mean:.2f} |{ratios}")
    for n, us in mine.items():
        print(f"\nours ({n}, criterion median from target/criterion): {us:.3f} us")


if __name__ == "__main__":
    main()
