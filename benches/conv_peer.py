#!/usr/bin/env python3
"""Peer timing for benches/conv.rs: the same 3x3 conv layers and 4-conv trunk in ONNX Runtime.

One thread (intra_op_num_threads=1), batch 1, f32, graph optimisations on (ORT's default CPU
execution provider). Prints the median time per call and GFLOP/s, with the ids of conv.rs.

    pip install onnxruntime onnx numpy
    python3 benches/conv_peer.py [--reps 2000] [--batch 1]

ORT has no training API here, so only the forward passes are compared.
"""
import argparse
import time

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto, helper, numpy_helper

# (c_in, c_out, hw): conv.rs LAYERS_128.
LAYERS_128 = [(3, 16, 128), (16, 32, 64), (32, 64, 32), (64, 64, 16)]


def conv_graph(layers, batch, trunk):
    """A graph of 3x3 pad-1 convs (no bias); with `trunk`, ReLU after each and 2x2 max pool
    after all but the last, as conv.rs trunk4_b1."""
    rng = np.random.default_rng(0)
    c0, _, hw0 = layers[0]
    nodes, inits = [], []
    cur = "x"
    for i, (ci, co, _) in enumerate(layers):
        w = rng.uniform(-1, 1, (co, ci, 3, 3)).astype(np.float32)
        inits.append(numpy_helper.from_array(w, f"w{i}"))
        nodes.append(helper.make_node("Conv", [cur, f"w{i}"], [f"c{i}"], kernel_shape=[3, 3], pads=[1, 1, 1, 1]))
        cur = f"c{i}"
        if trunk:
            nodes.append(helper.make_node("Relu", [cur], [f"r{i}"]))
            cur = f"r{i}"
            if i < len(layers) - 1:
                nodes.append(helper.make_node("MaxPool", [cur], [f"p{i}"], kernel_shape=[2, 2], strides=[2, 2]))
                cur = f"p{i}"
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [batch, c0, hw0, hw0])
    y = helper.make_tensor_value_info(cur, TensorProto.FLOAT, None)
    g = helper.make_graph(nodes, "conv", [x], [y], initializer=inits)
    return helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)]), (batch, c0, hw0, hw0)


def median_us(model, shape, reps):
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    sess = ort.InferenceSession(model.SerializeToString(), so, providers=["CPUExecutionProvider"])
    x = np.random.default_rng(1).uniform(-1, 1, shape).astype(np.float32)
    feed = {"x": x}
    for _ in range(max(10, reps // 20)):
        sess.run(None, feed)
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        sess.run(None, feed)
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)) * 1e6


def flops(layers, batch):
    return sum(2 * batch * co * ci * 9 * hw * hw for ci, co, hw in layers)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=2000)
    ap.add_argument("--batch", type=int, default=1)
    a = ap.parse_args()
    print(f"onnxruntime {ort.__version__}, onnx {onnx.__version__}, 1 thread, batch {a.batch}")
    for ci, co, hw in LAYERS_128:
        m, shape = conv_graph([(ci, co, hw)], a.batch, trunk=False)
        us = median_us(m, shape, a.reps)
        print(f"conv3x3_b{a.batch}/ort/{ci}to{co}_{hw}x{hw}: {us:9.1f} us  {flops([(ci, co, hw)], a.batch) / us / 1e3:6.1f} GFLOP/s")
    m, shape = conv_graph(LAYERS_128, a.batch, trunk=True)
    us = median_us(m, shape, a.reps)
    print(f"trunk4_b{a.batch}/ort/3x128x128: {us:9.1f} us  {flops(LAYERS_128, a.batch) / us / 1e3:6.1f} GFLOP/s")


if __name__ == "__main__":
    main()
