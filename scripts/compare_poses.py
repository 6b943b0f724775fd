#!/usr/bin/env python3
"""Compares the poses of two runs of the demo (or of `bb8 predict --json`): the same objects must be
found in the same images, with translations within MAX_DT_MM and rotations within MAX_DR_DEG.

usage: compare_poses.py A.json B.json [--labels=x86_64,aarch64]
Prints one line per estimate, side by side, and exits 1 on any difference beyond the tolerances.
"""
import json
import math
import sys

# Issue 6: the aarch64 run under qemu gives the same poses as the x86 run to within 0.1 mm / 0.01 deg.
MAX_DT_MM = 0.1
MAX_DR_DEG = 0.01


def estimates(path):
    with open(path, encoding="utf-8") as f:
        report = json.load(f)
    out = {}
    for rec in report["images"]:
        for e in rec["estimates"]:
            out[(rec["image"], e["obj_id"])] = (e["R"], e["t_mm"])
    return out


def rotation_angle_deg(ra, rb):
    """Angle of Ra^T Rb [deg], from its trace (both row-major 3x3)."""
    trace = sum(ra[3 * k + i] * rb[3 * k + i] for i in range(3) for k in range(3))
    return math.degrees(math.acos(max(-1.0, min(1.0, (trace - 1.0) / 2.0))))


def main(argv):
    args = [a for a in argv if not a.startswith("--labels")]
    labels = next((a.split("=", 1)[1] for a in argv if a.startswith("--labels=")), "A,B").split(",")
    if len(args) != 2 or len(labels) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    a, b = estimates(args[0]), estimates(args[1])
    bad = 0
    print(f"{'image':<30} {'obj':>4}  {'t ' + labels[0] + ' [mm]':>30}  {'t ' + labels[1] + ' [mm]':>30}  {'dt mm':>9} {'dR deg':>9}")
    for key in sorted(set(a) | set(b)):
        image, obj = key
        if key not in a or key not in b:
            where = labels[0] if key in a else labels[1]
            print(f"{image:<30} {obj:>4}  found by {where} only")
            bad += 1
            continue
        (ra, ta), (rb, tb) = a[key], b[key]
        dt = math.dist(ta, tb)
        dr = rotation_angle_deg(ra, rb)
        fmt = lambda t: "(" + ", ".join(f"{v:8.2f}" for v in t) + ")"
        flag = "" if dt <= MAX_DT_MM and dr <= MAX_DR_DEG else "  <-- differs"
        bad += flag != ""
        print(f"{image:<30} {obj:>4}  {fmt(ta):>30}  {fmt(tb):>30}  {dt:9.2e} {dr:9.2e}{flag}")
    n = len(set(a) | set(b))
    if n == 0:
        print("no estimates in either run: nothing compared", file=sys.stderr)
        return 1
    if bad:
        print(f"{bad} of {n} estimate(s) differ beyond {MAX_DT_MM} mm / {MAX_DR_DEG} deg", file=sys.stderr)
        return 1
    print(f"all {n} estimate(s) agree within {MAX_DT_MM} mm / {MAX_DR_DEG} deg")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
