#!/usr/bin/env python3
"""Where a BOP19 results CSV goes wrong, per object: localisation or depth.

For each image of a BOP split that annotates an object and has an estimate of it
(the image counts once per object), prints the distance [px] between the projections
of the estimated and the ground-truth translation (the object origin: is the
window on the object?) and the ratio of estimated to ground-truth depth
(t_z; above 1, the estimate is too far, as when the predicted corner
projections shrink towards their mean). Medians per object, and how many
centres are within --near px. Then the rotation error [deg] (the least over the
object's discrete symmetries in models_eval/models_info.json, when there is one),
and the depth ratio again for the estimates whose rotation is within --good-deg
and for the others: when only the second is above 1, the corner net's
projections shrink where it is unsure of the rotation (an L2 regression's
pull towards the mean), not because the window's scale is wrong.

usage: scripts/localisation_errors.py RESULTS.csv DATASET [--split test] [--near 20] [--good-deg 15]

Standard library only. An object with several instances in an image is
compared with the instance nearest to the estimate.
"""

import argparse
import csv
import json
import math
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


def rotation_error_deg(r_est, r_gt, syms):
    """Angle [deg] of R_est^T R_gt S, least over the symmetry rotations S (row-major 3x3)."""
    best = 180.0
    for s in syms:
        rs = [sum(r_gt[3 * i + k] * s[3 * k + j] for k in range(3)) for i in range(3) for j in range(3)]
        trace = sum(r_est[3 * k + i] * rs[3 * k + i] for i in range(3) for k in range(3))
        best = min(best, math.degrees(math.acos(max(-1.0, min(1.0, (trace - 1.0) / 2.0)))))
    return best


def symmetry_rotations(dataset):
    """Object id -> rotations of its discrete symmetries, the identity first."""
    ident = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    info = Path(dataset) / "models_eval" / "models_info.json"
    if not info.is_file():
        info = Path(dataset) / "models" / "models_info.json"
    out = {}
    if info.is_file():
        for k, v in json.loads(info.read_text()).items():
            m = v.get("symmetries_discrete") or []
            out[int(k)] = [ident] + [[t[0], t[1], t[2], t[4], t[5], t[6], t[8], t[9], t[10]] for t in m]
    return out


def med(v, fmt=".2f"):
    return format(statistics.median(v), fmt) if v else "-"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results")
    ap.add_argument("dataset")
    ap.add_argument("--split", default="test")
    ap.add_argument("--near", type=float, default=20.0, help="centre distance counted as on the object [px]")
    ap.add_argument("--good-deg", type=float, default=15.0, help="rotation error counted as good [deg]")
    a = ap.parse_args()
    split = Path(a.dataset) / a.split
    if not split.is_dir():
        sys.exit(f"error: {split}: no such split folder")
    est = {}
    try:
        with open(a.results, newline="") as f:
            for row in csv.DictReader(f):
                t = [float(x) for x in row["t"].split()]
                r = [float(x) for x in row["R"].split()]
                if len(t) != 3 or len(r) != 9:
                    raise ValueError(f"row {row}: R needs 9 values and t 3")
                est[(int(row["scene_id"]), int(row["im_id"]), int(row["obj_id"]))] = (r, t)
    except (OSError, KeyError, ValueError) as e:
        sys.exit(f"error: {a.results}: {e}")
    syms = symmetry_rotations(a.dataset)
    per_obj = {}
    for scene in sorted(p for p in split.iterdir() if p.is_dir()):
        sid = int(scene.name)
        gt = json.loads((scene / "scene_gt.json").read_text())
        cam = json.loads((scene / "scene_camera.json").read_text())
        for im, insts in gt.items():
            k = cam[im]["cam_K"]
            by_obj = {}
            for g in insts:
                by_obj.setdefault(g["obj_id"], []).append((g["cam_R_m2c"], g["cam_t_m2c"]))
            for obj, gts in by_obj.items():
                rec = per_obj.setdefault(obj, {"images": 0, "dist": [], "ratio": [], "rot": []})
                rec["images"] += 1
                e = est.get((sid, int(im), obj))
                pe = project(k, e[1]) if e else None
                if pe is None:
                    continue
                best = None
                for r, t in gts:
                    pg = project(k, t)
                    if pg is None:
                        continue
                    d = ((pe[0] - pg[0]) ** 2 + (pe[1] - pg[1]) ** 2) ** 0.5
                    if best is None or d < best[0]:
                        rot = rotation_error_deg(e[0], r, syms.get(obj, [[1, 0, 0, 0, 1, 0, 0, 0, 1]]))
                        best = (d, e[1][2] / t[2], rot)
                if best:
                    rec["dist"].append(best[0])
                    rec["ratio"].append(best[1])
                    rec["rot"].append(best[2])
    print(f"{'object':>6} {'images':>7} {'estimates':>9} {'centre px (median)':>18} "
          f"{'within ' + format(a.near, 'g') + ' px':>14} {'depth est/gt (median)':>21} "
          f"{'rot deg (median)':>16} {'depth, rot good':>15} {'depth, rot bad':>14}")
    g = a.good_deg
    for obj in sorted(per_obj):
        r = per_obj[obj]
        n = len(r["dist"])
        near = sum(d <= a.near for d in r["dist"])
        good = [q for q, rot in zip(r["ratio"], r["rot"]) if rot < g]
        bad = [q for q, rot in zip(r["ratio"], r["rot"]) if rot >= g]
        print(f"{obj:>6} {r['images']:>7} {n:>9} {med(r['dist'], '.1f'):>18} {near:>14} "
              f"{med(r['ratio']):>21} {med(r['rot'], '.1f'):>16} "
              f"{med(good) + f' ({len(good)})':>15} {med(bad) + f' ({len(bad)})':>14}")


if __name__ == "__main__":
    main()
