#!/usr/bin/env python3
"""Writes a weights set with the corner net of one set and every other net of another.

For sets trained apart for the same objects: SEG (segmentation nets, range classifiers,
meshes, thresholds, window rule, input normalisation and the other metadata) and CORNERS
(its `corners.*` tensors and their `corners` entry in `bb8.nets`). The provenance records
both files' provenances (`segmentation_from`, `corners_from`). The verifier, fitted on
SEG's candidates and poses, is dropped: refit it on the mix (`bb8 fit-verifier`), as a
corner net changes the verifier's pose features.

Refuses sets for different objects or a CORNERS set whose corner net has another layout
than SEG's window rule expects (another window size or corner order), and never leaves
a half-written OUT behind (it writes OUT.partial and renames it).

needs: pip install numpy safetensors

usage: scripts/mix_sets.py SEG.safetensors CORNERS.safetensors OUT.safetensors
"""

import json
import os
import sys

from safetensors import safe_open
from safetensors.numpy import load_file, save_file


def metadata(path):
    with safe_open(path, "np") as f:
        return f.metadata() or {}


def main():
    if len(sys.argv) != 4:
        sys.exit(__doc__.strip().splitlines()[-1])  # the usage line
    seg_path, corners_path, out = sys.argv[1:4]
    for p in (seg_path, corners_path):
        if not os.path.isfile(p):
            sys.exit(f"error: {p}: no such weights file")
    if os.path.exists(out):
        sys.exit(f"error: {out}: already exists")
    seg_meta, corners_meta = metadata(seg_path), metadata(corners_path)
    for key in ("bb8.objects", "bb8.window_rule", "bb8.corner_order", "bb8.input"):
        if seg_meta.get(key) != corners_meta.get(key):
            sys.exit(f"error: {seg_path} and {corners_path} differ in {key}")
    seg_nets = json.loads(seg_meta["bb8.nets"])
    corners_nets = json.loads(corners_meta["bb8.nets"])
    if "corners" not in corners_nets:
        sys.exit(f"error: {corners_path}: no corner net")
    tensors = {k: v for k, v in load_file(seg_path).items() if not k.startswith("corners.")}
    tensors.update({k: v for k, v in load_file(corners_path).items() if k.startswith("corners.")})
    seg_nets["corners"] = corners_nets["corners"]
    meta = {k: v for k, v in seg_meta.items() if k != "bb8.verifier"}
    meta["bb8.nets"] = json.dumps(seg_nets)
    meta["bb8.provenance"] = json.dumps(
        {
            "mix": "scripts/mix_sets.py: the corner net of corners_from, every other net of segmentation_from",
            "segmentation_from": json.loads(seg_meta.get("bb8.provenance", "null")),
            "corners_from": json.loads(corners_meta.get("bb8.provenance", "null")),
        }
    )
    tmp = out + ".partial"
    save_file(tensors, tmp, metadata=meta)
    os.replace(tmp, out)
    print(f"wrote {out}: corner net of {corners_path}, the rest of {seg_path} (no verifier: refit it)")


if __name__ == "__main__":
    main()
