#!/usr/bin/env python3
"""Where a BOP19 results CSV goes wrong, per object: localisation or depth.

For each image of a BOP split that annotates an object and has an estimate of it
(the image counts once per object), prints the distance [px] between the projections
of the estimated and the ground-truth translation (the object origin: is the
window on the object?) and the ratio of estimated to ground-truth depth
(t_z; above 1, the estimate is too far, as when the predicted corner
projections shrink towards their mean). Medians per object, and how many
centres are within --near px.

usage: scripts/localisation_errors.py RESULTS.csv DATASET [--split test] [--near 20]

Standard library only. An object with several instances in an image is
compared with the instance nearest to the estimate.
"""

import argparse
import csv
import json
import statistics
import sys
from pathlib import Path


def project(k, t):
    """Pixel of camera-frame point t [mm] under row-major 3x3 K."""
    if t[2] <= 0:
        return None
    u = (k[0] * t[0] + k[1] * t[1] + k[2] * t[2]) / t[2]
    v = (k[3] * t[0] + k[4] * t[1] + k[5] * t[2]) / t[2]
    return u, v


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results")
    ap.add_argument("dataset")
    ap.add_argument("--split", default="test")
    ap.add_argument("--near", type=float, default=20.0, help="centre distance counted as on the object [px]")
    a = ap.parse_args()
    split = Path(a.dataset) / a.split
    if not split.is_dir():
        sys.exit(f"error: {split}: no such split folder")
    est = {}
    try:
        with open(a.results, newline="") as f:
            for row in csv.DictReader(f):
                t = [float(x) for x in row["t"].split()]
                est[(int(row["scene_id"]), int(row["im_id"]), int(row["obj_id"]))] = t
    except (OSError, KeyError, ValueError) as e:
        sys.exit(f"error: {a.results}: {e}")
    per_obj = {}
    for scene in sorted(p for p in split.iterdir() if p.is_dir()):
        sid = int(scene.name)
        gt = json.loads((scene / "scene_gt.json").read_text())
        cam = json.loads((scene / "scene_camera.json").read_text())
        for im, insts in gt.items():
            k = cam[im]["cam_K"]
            by_obj = {}
            for g in insts:
                by_obj.setdefault(g["obj_id"], []).append(g["cam_t_m2c"])
            for obj, ts in by_obj.items():
                rec = per_obj.setdefault(obj, {"images": 0, "dist": [], "ratio": []})
                rec["images"] += 1
                e = est.get((sid, int(im), obj))
                pe = project(k, e) if e else None
                if pe is None:
                    continue
                best = None
                for t in ts:
                    pg = project(k, t)
                    if pg is None:
                        continue
                    d = ((pe[0] - pg[0]) ** 2 + (pe[1] - pg[1]) ** 2) ** 0.5
                    if best is None or d < best[0]:
                        best = (d, e[2] / t[2])
                if best:
                    rec["dist"].append(best[0])
                    rec["ratio"].append(best[1])
    print(f"{'object':>6} {'images':>7} {'estimates':>9} {'centre px (median)':>18} "
          f"{'within ' + format(a.near, 'g') + ' px':>14} {'depth est/gt (median)':>21}")
    for obj in sorted(per_obj):
        r = per_obj[obj]
        n = len(r["dist"])
        med = f"{statistics.median(r['dist']):.1f}" if n else "-"
        ratio = f"{statistics.median(r['ratio']):.2f}" if n else "-"
        near = sum(d <= a.near for d in r["dist"])
        print(f"{obj:>6} {r['images']:>7} {n:>9} {med:>18} {near:>14} {ratio:>21}")


if __name__ == "__main__":
    main()
