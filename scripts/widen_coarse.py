#!/usr/bin/env python3
"""Grows the coarse segmentation net of a weights set into a wider one with the same function.

A warm start for `bb8 train --coarse-net wide --warm-start OUT`: the coarse net of IN
(for example the `tiny` preset, 8-48 channels) is rewritten with the layer widths
of the `wide` preset (bb8_candle::nets::SegNetConfig::coarse_wide, 16-64 channels),
and every other tensor and metadata entry is copied unchanged.

How: each layer keeps its old output channels with their old weights and gets new
ones. The new channels' incoming weights are random (He initialisation, halved;
biases 0) and every weight that reads a new channel is 0: in the next layer's old
rows and in the 1x1 head. The old channels therefore compute exactly what they
computed before and the logits are unchanged (up to the file's f16 rounding, which
the old tensors keep bit for bit), while the zero weights get gradients from the
first step on, so training can use the new channels.

needs: pip install numpy safetensors

usage: scripts/widen_coarse.py IN.safetensors OUT.safetensors [SEED]
"""

import json
import os
import sys

import numpy as np
from safetensors import safe_open
from safetensors.numpy import load_file, save_file

# The `wide` preset's output channels per trunk layer (SegNetConfig::coarse_wide).
WIDE_CHANNELS = [16, 24, 40, 64, 64, 64]


def main():
    if len(sys.argv) not in (3, 4):
        sys.exit(__doc__.strip().splitlines()[-1])  # the usage line
    src, dst = sys.argv[1], sys.argv[2]
    if not os.path.isfile(src):
        sys.exit(f"error: {src}: no such weights file")
    rng = np.random.default_rng(int(sys.argv[3]) if len(sys.argv) == 4 else 0)
    try:
        with safe_open(src, "np") as f:
            meta = f.metadata() or {}
        tensors = load_file(src)
        nets = json.loads(meta["bb8.nets"])
    except Exception as e:  # noqa: BLE001 (safetensors raises its own error type)
        sys.exit(f"error: {src}: not a bb8 weights file ({e})")
    cfg = nets.get("coarse")
    if cfg is None:
        sys.exit(f"error: {src}: no coarse net")
    layers = cfg["layers"]
    if len(layers) != len(WIDE_CHANNELS):
        sys.exit(f"error: {src}: the coarse net has {len(layers)} layers, the wide preset {len(WIDE_CHANNELS)}")
    for i, (layer, wide) in enumerate(zip(layers, WIDE_CHANNELS)):
        if layer["c_out"] > wide:
            sys.exit(f"error: {src}: coarse layer {i} has {layer['c_out']} channels, more than the wide preset's {wide}")
    out = dict(tensors)
    c_in_old, c_in_new = 3, 3
    names = [f"coarse.trunk.{i}.{p}" for i in range(len(layers)) for p in ("weight", "bias")]
    missing = [n for n in names + ["coarse.head.weight"] if n not in tensors]
    if missing:
        sys.exit(f"error: {src}: missing tensor(s) {', '.join(missing)}")
    for i, (layer, wide) in enumerate(zip(layers, WIDE_CHANNELS)):
        w = tensors[f"coarse.trunk.{i}.weight"]
        b = tensors[f"coarse.trunk.{i}.bias"]
        c_old, k = w.shape[0], w.shape[2]
        fan_in = c_in_new * k * k
        new_w = (rng.standard_normal((wide, c_in_new, k, k)) * 0.5 * np.sqrt(2.0 / fan_in)).astype(w.dtype)
        new_w[:c_old, :, :, :] = 0
        new_w[:c_old, :c_in_old, :, :] = w
        new_b = np.zeros(wide, dtype=b.dtype)
        new_b[:c_old] = b
        out[f"coarse.trunk.{i}.weight"] = new_w
        out[f"coarse.trunk.{i}.bias"] = new_b
        layer["c_out"] = wide
        c_in_old, c_in_new = c_old, wide
    head = tensors["coarse.head.weight"]
    new_head = np.zeros((head.shape[0], c_in_new, 1, 1), dtype=head.dtype)
    new_head[:, :c_in_old, :, :] = head
    out["coarse.head.weight"] = new_head
    meta = dict(meta)
    meta["bb8.nets"] = json.dumps(nets, separators=(",", ":"))
    # Written beside the destination and renamed, so a failed write leaves no half file.
    tmp = dst + ".partial"
    try:
        save_file(out, tmp, metadata=meta)
        os.replace(tmp, dst)
    except Exception as e:  # noqa: BLE001
        if os.path.exists(tmp):
            os.remove(tmp)
        sys.exit(f"error: {dst}: {e}")
    print(f"{dst}: coarse net widened to {WIDE_CHANNELS} channels, same function")


if __name__ == "__main__":
    main()
