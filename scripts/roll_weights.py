#!/usr/bin/env python3
"""Turns a corner net trained on views rolled 180 degrees into one for upright views.

Until session 8, bb8's pose sampler (bb8_data::synth::sampler::look_at_rotation)
built its cameras upside down: every LM-O training view showed the objects rolled
by 180 degrees about the optical axis next to the real images. This script rewrites
the corner net `corners` of a weights set so that, on a window W, it computes what
the old net computes on W rotated by 180 degrees about the window centre, with the
predicted corners rotated back; the result is a warm start for training on the
corrected views (`bb8 train --warm-start OUT`). Every other tensor and the metadata
are copied unchanged.

How: flipping every 3x3 kernel of the trunk reverses the trunk, but its four
stride-2 layers sample the reversed window on a grid offset by 1 + 2 + 4 + 8 =
15 px, so the flipped trunk sees the window rotated about (24, 24) instead of its
centre (31.5, 31.5). The first fully connected layer absorbs the rotation and a
shift of one 16 px feature cell: new weight [., c, i, j] = old [., c, 4 - i, 4 - j]
for i, j >= 1 and 0 for the cells of row or column 0 (what the old net read from
outside the shifted window); 1 px of the 16 stays off. The output layer is negated
(window coordinates are normalised to [-1, 1] about the centre). Approximate, then:
a start that training finishes.

needs: pip install numpy safetensors

usage: scripts/roll_weights.py IN.safetensors OUT.safetensors
"""

import json
import sys

import numpy as np
from safetensors.numpy import load_file, save_file
from safetensors import safe_open


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__.strip().splitlines()[-1])  # the usage line
    src, dst = sys.argv[1], sys.argv[2]
    with safe_open(src, "np") as f:
        meta = f.metadata()
    tensors = load_file(src)
    nets = json.loads(meta["bb8.nets"])
    cfg = nets.get("corners")
    if cfg is None:
        sys.exit(f"error: {src}: no corner net")
    strides = [layer["stride"] for layer in cfg["layers"]]
    total = int(np.prod(strides))
    if total != 16 or any(layer["k"] != 3 or layer["pool"] for layer in cfg["layers"]):
        sys.exit("error: this rewrite is for trunks of 3x3 convs with four stride-2 layers (total stride 16)")
    cells = cfg["input_px"] // total
    out = dict(tensors)
    for i in range(len(cfg["layers"])):
        w = tensors[f"corners.trunk.{i}.weight"]
        out[f"corners.trunk.{i}.weight"] = np.ascontiguousarray(w[:, :, ::-1, ::-1])
    w0 = tensors["corners.fc.0.weight"]
    c_last = cfg["layers"][-1]["c_out"]
    w4 = w0.astype(np.float32).reshape(w0.shape[0], c_last, cells, cells)
    new = np.zeros_like(w4)
    # new[i, j] = old[cells - i, cells - j] for i, j in 1..cells-1.
    new[:, :, 1:, 1:] = w4[:, :, cells - 1:0:-1, cells - 1:0:-1]
    out["corners.fc.0.weight"] = new.reshape(w0.shape).astype(w0.dtype)
    last = len(cfg["hidden"])
    for part in ("weight", "bias"):
        key = f"corners.fc.{last}.{part}"
        out[key] = (-tensors[key].astype(np.float32)).astype(tensors[key].dtype)
    save_file(out, dst, metadata=meta)
    print(f"{dst}: corner net rolled 180 degrees ({len(cfg['layers'])} conv layers, {cells}x{cells} cells)")


if __name__ == "__main__":
    main()
