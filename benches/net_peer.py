#!/usr/bin/env python3
"""Peer timing for benches/nets.rs: the same nets, with the same weights, in ONNX Runtime.

Reads the weights files the `nets` bench writes (target/bench-weights/nets_1obj.safetensors and
nets_8obj.safetensors), builds each net of their `bb8.nets` metadata as an ONNX graph (Conv with the
config's padding, stride and dilation, Relu, 2x2 MaxPool, 1x1 head or Flatten + Gemm layers, as
weights_format/SPEC.md defines them), checks its output against the NumPy float64 reference of the
golden test (crates/bb8-candle/tests/golden/make_golden.py) on the bench's input shape, and prints the
median time per call. When criterion's results of the `nets` bench are present
(target/criterion/nets/<id>/t<threads>/new/estimates.json) it also prints bb8's median and bb8 / ORT.

    RAYON_NUM_THREADS=1 cargo bench -p bb8-benches --bench nets
    python3 benches/net_peer.py --threads 1        # right after, on the same machine

Batch 1, f32, ORT's default graph optimisations, intra_op_num_threads = --threads, sequential execution.
"""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto, helper, numpy_helper

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "crates/bb8-candle/tests/golden"))
import make_golden as ref  # noqa: E402  (the independent NumPy reference and safetensors reader)

# Input sizes of benches/nets.rs (`input_dims`).
COARSE_HW = (384, 512)
FINE_CROP_PX = 128
FILES = [("1obj", "nets_1obj.safetensors"), ("8obj", "nets_8obj.safetensors")]


def input_dims(cfg, key):
    if cfg["type"] == "seg":
        return (1, 3) + (COARSE_HW if key == "coarse" else (FINE_CROP_PX, FINE_CROP_PX))
    return (1, ref.IN_CHANNELS.get(cfg["kind"], 3), cfg["input_px"], cfg["input_px"])


def bench_input(dims):
    """The bench's input: value i is ((i * 7919) % 401) / 100 - 2."""
    i = np.arange(int(np.prod(dims)), dtype=np.int64)
    return (((i * 7919) % 401) / 100.0 - 2.0).astype(np.float32).reshape(dims)


def graph(cfg, t, key, dims):
    """The net as an ONNX model, weights from the safetensors tensors `t`."""
    nodes, inits = [], []
    cur = "x"
    p = key + "."

    def init(name, a):
        inits.append(numpy_helper.from_array(np.ascontiguousarray(a, dtype=np.float32), name))
        return name

    for i, layer in enumerate(cfg["layers"]):
        if set(layer) - ref.LAYER_KEYS:
            raise ValueError(f"{key}: layer {i} has keys this peer does not know")
        k, d, s = layer["k"], layer["dilation"], layer["stride"]
        pad = d * (k - 1) // 2
        w = init(f"w{i}", t[f"{p}trunk.{i}.weight"])
        b = init(f"b{i}", t[f"{p}trunk.{i}.bias"])
        nodes.append(helper.make_node("Conv", [cur, w, b], [f"c{i}"], kernel_shape=[k, k],
                                      pads=[pad] * 4, strides=[s, s], dilations=[d, d]))
        nodes.append(helper.make_node("Relu", [f"c{i}"], [f"r{i}"]))
        cur = f"r{i}"
        if layer["pool"]:
            nodes.append(helper.make_node("MaxPool", [cur], [f"p{i}"], kernel_shape=[2, 2], strides=[2, 2]))
            cur = f"p{i}"
    if cfg["type"] == "seg":
        w, b = init("hw", t[p + "head.weight"]), init("hb", t[p + "head.bias"])
        nodes.append(helper.make_node("Conv", [cur, w, b], ["y"], kernel_shape=[1, 1]))
    else:
        nodes.append(helper.make_node("Flatten", [cur], ["f"], axis=1))
        cur = "f"
        n_fc = len(cfg["hidden"]) + 1
        for j in range(n_fc):
            w, b = init(f"fw{j}", t[p + f"fc.{j}.weight"]), init(f"fb{j}", t[p + f"fc.{j}.bias"])
            out = "y" if j == n_fc - 1 else f"g{j}"
            nodes.append(helper.make_node("Gemm", [cur, w, b], [out], transB=1))
            cur = out
            if j < n_fc - 1:
                nodes.append(helper.make_node("Relu", [cur], [f"h{j}"]))
                cur = f"h{j}"
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, list(dims))
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, None)
    g = helper.make_graph(nodes, key, [x], [y], initializer=inits)
    return helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)])


def session(model, threads):
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    return ort.InferenceSession(model.SerializeToString(), so, providers=["CPUExecutionProvider"])


def median_ms(sess, x, samples, sample_s):
    """Measured as criterion measures (benches/nets.rs: 30 samples, 3 s warm-up): the median over
    `samples` samples of the mean time of one call, each sample a run of calls lasting about
    `sample_s`, so that time lost to other processes counts the same way on both sides (a per-call
    median would drop it, criterion's per-sample means keep it)."""
    feed = {"x": x}
    t_end, n = time.perf_counter() + 3.0, 0
    while time.perf_counter() < t_end:
        sess.run(None, feed)
        n += 1
    per_sample = max(1, int(n / 3.0 * sample_s))
    ts = []
    for _ in range(samples):
        t0 = time.perf_counter()
        for _ in range(per_sample):
            sess.run(None, feed)
        ts.append((time.perf_counter() - t0) / per_sample)
    return float(np.median(ts)) * 1e3


def flops(cfg, dims):
    """2 x multiply-adds, as the configs' flops() count them (no bias, ReLU or pooling)."""
    total, (c, h, w) = 0, dims[1:]
    for layer in cfg["layers"]:
        k, d, s = layer["k"], layer["dilation"], layer["stride"]
        pad = d * (k - 1) // 2
        oh, ow = (h + 2 * pad - d * (k - 1) - 1) // s + 1, (w + 2 * pad - d * (k - 1) - 1) // s + 1
        total += 2 * oh * ow * layer["c_out"] * c * k * k
        c, h, w = layer["c_out"], (oh // 2 if layer["pool"] else oh), (ow // 2 if layer["pool"] else ow)
    if cfg["type"] == "seg":
        return total + 2 * h * w * c * cfg["n_objects"]
    prev = c * h * w
    for n in cfg["hidden"] + [cfg["out_dim"]]:
        total += 2 * prev * n
        prev = n
    return total


def criterion_ms(bench_id, threads):
    f = ROOT / f"target/criterion/nets/{bench_id}/t{threads}/new/estimates.json"
    if not f.exists():
        return None
    return json.loads(f.read_text())["median"]["point_estimate"] / 1e6


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--samples", type=int, default=30)
    ap.add_argument("--sample-seconds", type=float, default=0.2)
    ap.add_argument("--dir", type=Path, default=ROOT / "target/bench-weights")
    a = ap.parse_args()
    print(f"onnxruntime {ort.__version__}, {a.threads} thread(s), batch 1, f32")
    print(f"{'net':22s} {'MFLOP':>8s} {'ORT ms':>8s} {'GFLOP/s':>8s} {'bb8 ms':>8s} {'bb8/ORT':>8s} {'max err':>9s}")
    for label, name in FILES:
        path = a.dir / name
        if not path.exists():
            sys.exit(f"{path} is missing: run `cargo bench -p bb8-benches --bench nets` first")
        t, meta = ref.read_safetensors(path)
        for key, cfg in sorted(json.loads(meta["bb8.nets"]).items()):
            dims = input_dims(cfg, key)
            x = bench_input(dims)
            sess = session(graph(cfg, t, key, dims), a.threads)
            y = sess.run(None, {"x": x})[0]
            want = ref.forward(cfg, t, key, x.astype(np.float64))
            err = float(np.abs(y - want).max() / max(1.0, np.abs(want).max()))
            ms = median_ms(sess, x, a.samples, a.sample_seconds)
            fl = flops(cfg, dims)
            bench_id = f"{label}_{key.replace('.', '_')}"
            ours = criterion_ms(bench_id, a.threads)
            ours_s = f"{ours:8.3f} {ours / ms:8.2f}" if ours else f"{'-':>8s} {'-':>8s}"
            print(f"{bench_id:22s} {fl / 1e6:8.1f} {ms:8.3f} {fl / ms / 1e6:8.1f} {ours_s} {err:9.1e}")


if __name__ == "__main__":
    main()
