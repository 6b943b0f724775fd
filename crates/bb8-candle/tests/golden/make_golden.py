#!/usr/bin/env python3
"""Golden outputs of every bb8 net kind from an independent NumPy implementation.

Reads `weights.safetensors` (made by `cargo run -p bb8-candle --example make_fixtures`: coarse and fine
segmentation, corner net, Direct head, range classifier, mask and colour refiners, narrow configs with
the presets' layer types), builds each net from its architecture in the `bb8.nets` metadata (SPEC.md),
draws inputs from a seeded generator and writes `golden_io.safetensors`: `<net key>.input` and
`<net key>.output` (F32). `crates/bb8-candle/tests/golden.rs` checks candle's forward against them.

The reference shares no code with bb8: safetensors is parsed by hand, and a convolution is the sum over
its k x k taps of strided slices of the zero-padded input times the tap's weights, in float64.
It follows the config and refuses keys it does not know, so a new layer option (a normalisation, say)
fails here instead of being silently ignored.

    python3 crates/bb8-candle/tests/golden/make_golden.py        # needs numpy only
"""
import json
import struct
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DTYPES = {"F32": np.float32, "F16": np.float16, "F64": np.float64, "U8": np.uint8, "U32": np.uint32}
# Batch of the window nets' golden inputs (the nets must not mix samples); the larger segmentation
# inputs come one at a time.
BATCH = 2
# Input sizes of the segmentation nets: any size works fully convolutionally; odd sizes check the
# floor rules of stride and pooling. The coarse map stays at least as wide as its largest dilation
# (4), as at run time (24 x 32 cells).
SEG_INPUT_HW = {"coarse": (64, 80), "fine": (29, 37)}
LAYER_KEYS = {"c_out", "k", "stride", "dilation", "pool"}
NET_KEYS = {
    "seg": {"type", "n_objects", "layers", "stride_px"},
    "window": {"type", "kind", "input_px", "layers", "hidden", "out_dim"},
}
IN_CHANNELS = {"refiner_mask": 4, "refiner_color": 6, "candidate_verifier": 7}


def read_safetensors(path):
    """(tensors: name -> ndarray, metadata: dict) of a safetensors file."""
    b = Path(path).read_bytes()
    (n,) = struct.unpack("<Q", b[:8])
    header = json.loads(b[8 : 8 + n])
    meta = header.pop("__metadata__", {})
    base = 8 + n
    out = {}
    for name, info in header.items():
        lo, hi = info["data_offsets"]
        a = np.frombuffer(b[base + lo : base + hi], dtype=DTYPES[info["dtype"]])
        out[name] = a.reshape(info["shape"])
    return out, meta


def write_safetensors(path, tensors, meta):
    """Writes F32 tensors (sorted by name) and string metadata."""
    header, blobs, off = {}, [], 0
    for name in sorted(tensors):
        a = np.ascontiguousarray(tensors[name], dtype="<f4")
        header[name] = {"dtype": "F32", "shape": list(a.shape), "data_offsets": [off, off + a.nbytes]}
        blobs.append(a.tobytes())
        off += a.nbytes
    header["__metadata__"] = meta
    h = json.dumps(header, separators=(",", ":")).encode()
    h += b" " * (-len(h) % 8)
    tmp = Path(str(path) + ".partial")
    tmp.write_bytes(struct.pack("<Q", len(h)) + h + b"".join(blobs))
    tmp.replace(path)


def conv2d(x, w, b, stride, dilation, pad):
    """x [n, c, h, w], w [o, c, k, k], b [o]: zero padding `pad`, output floor((h + 2 pad - d (k - 1) - 1) / s) + 1."""
    n, c, h, wd = x.shape
    o, c2, k, k2 = w.shape
    assert c == c2 and k == k2, (x.shape, w.shape)
    xp = np.zeros((n, c, h + 2 * pad, wd + 2 * pad))
    xp[:, :, pad : pad + h, pad : pad + wd] = x
    oh = (h + 2 * pad - dilation * (k - 1) - 1) // stride + 1
    ow = (wd + 2 * pad - dilation * (k - 1) - 1) // stride + 1
    y = np.zeros((n, o, oh, ow)) + b.reshape(1, o, 1, 1)
    for i in range(k):
        for j in range(k):
            r0, c0 = i * dilation, j * dilation
            patch = xp[:, :, r0 : r0 + stride * (oh - 1) + 1 : stride, c0 : c0 + stride * (ow - 1) + 1 : stride]
            y += np.einsum("nchw,oc->nohw", patch, w[:, :, i, j])
    return y


def max_pool2x2(x):
    """2x2 max pool, stride 2, odd rows and columns dropped (floor)."""
    n, c, h, w = x.shape
    x = x[:, :, : h // 2 * 2, : w // 2 * 2]
    return x.reshape(n, c, h // 2, 2, w // 2, 2).max(axis=(3, 5))


def trunk(x, layers, t, prefix):
    for i, layer in enumerate(layers):
        unknown = set(layer) - LAYER_KEYS
        if unknown:
            raise ValueError(f"{prefix}: layer {i} has keys {sorted(unknown)} the reference does not know")
        k, d = layer["k"], layer["dilation"]
        w, b = t[f"{prefix}trunk.{i}.weight"], t[f"{prefix}trunk.{i}.bias"]
        assert w.shape == (layer["c_out"], x.shape[1], k, k), (prefix, i, w.shape)
        x = np.maximum(conv2d(x, w.astype(np.float64), b.astype(np.float64), layer["stride"], d, d * (k - 1) // 2), 0.0)
        if layer["pool"]:
            x = max_pool2x2(x)
    return x


def forward(cfg, t, key, x):
    """The net `key` of architecture `cfg` (SPEC.md) on x [n, c, h, w], float64."""
    unknown = set(cfg) - NET_KEYS[cfg["type"]]
    if unknown:
        raise ValueError(f"net {key}: keys {sorted(unknown)} the reference does not know")
    p = key + "."
    y = trunk(x, cfg["layers"], t, p)
    if cfg["type"] == "seg":
        return conv2d(y, t[p + "head.weight"].astype(np.float64), t[p + "head.bias"].astype(np.float64), 1, 1, 0)
    y = y.reshape(y.shape[0], -1)  # NCHW order
    n_fc = len(cfg["hidden"]) + 1
    for j in range(n_fc):
        y = y @ t[p + f"fc.{j}.weight"].astype(np.float64).T + t[p + f"fc.{j}.bias"].astype(np.float64)
        if j < n_fc - 1:
            y = np.maximum(y, 0.0)
    return y


def input_shape(cfg, key):
    if cfg["type"] == "seg":
        return (1, 3) + SEG_INPUT_HW[key]
    c = IN_CHANNELS.get(cfg["kind"], 3)
    return (BATCH, c, cfg["input_px"], cfg["input_px"])


def main():
    weights = HERE / "weights.safetensors"
    t, meta = read_safetensors(weights)
    nets = json.loads(meta["bb8.nets"])
    rng = np.random.default_rng(20170101)
    out = {}
    for key in sorted(nets):
        cfg = nets[key]
        x = rng.uniform(-2.0, 2.0, input_shape(cfg, key)).astype(np.float32)
        y = forward(cfg, t, key, x.astype(np.float64))
        out[key + ".input"] = x
        out[key + ".output"] = y
        print(f"{key:16s} in {list(x.shape)} -> out {list(y.shape)}, |y| max {np.abs(y).max():.3f}")
    write_safetensors(
        HERE / "golden_io.safetensors",
        out,
        {"made_by": "crates/bb8-candle/tests/golden/make_golden.py (NumPy float64 reference)",
         "weights": "weights.safetensors"},
    )
    print(f"wrote {HERE / 'golden_io.safetensors'}")


if __name__ == "__main__":
    sys.exit(main())
