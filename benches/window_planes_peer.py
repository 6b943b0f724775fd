#!/usr/bin/env python3
"""Peer timing for benches/pipeline.rs's window_to_planes_64x64_{asis,greyworld}: NumPy on one thread.

The same work on a 64 x 64 RGB8 window: interleaved bytes to channel-major f32 planes normalised as
`(v / 255 - 0.5) / 0.25`, and with grey world first (per-channel gains m / m_c, held to [0.25, 4],
each byte times its gain capped at 255). Prints the median wall time per call. Run it right after
the criterion bench, on the same machine:

    RAYON_NUM_THREADS=1 cargo bench -p bb8-benches --bench pipeline -- window_to_planes
    OMP_NUM_THREADS=1 python3 benches/window_planes_peer.py [--reps 20000]
"""
import argparse
import statistics
import time

import numpy as np

S = 64
A, B = 1.0 / (255.0 * 0.25), -0.5 / 0.25


def as_is(win):
    return (win.astype(np.float32) * A + B).transpose(2, 0, 1).copy()


def grey_world(win):
    sums = win.reshape(-1, 3).sum(0, dtype=np.uint64).astype(np.float64)
    all_ = sums.sum() / 3.0
    gain = np.where(sums == 0, 1.0, np.clip(all_ / np.maximum(sums, 1), 0.25, 4.0)).astype(np.float32)
    v = np.minimum(win.astype(np.float32) * gain, 255.0)
    return (v * A + B).transpose(2, 0, 1).copy()


def median_us(fn, win, reps):
    fn(win)
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn(win)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e6


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--reps", type=int, default=20000)
    reps = p.parse_args().reps
    rng = np.random.default_rng(0)
    win = rng.integers(0, 256, (S, S, 3), dtype=np.uint8)
    for name, fn in (("asis", as_is), ("greyworld", grey_world)):
        print(f"window_to_planes_64x64_{name}: {median_us(fn, win, reps):.2f} us (NumPy {np.__version__})")


if __name__ == "__main__":
    main()
