#!/usr/bin/env python3
"""Peer timing for benches/resample.rs: OpenCV's cv2.resize on the same sizes, one thread.

OpenCV computes other pixels (fixed-point weights; INTER_AREA averages whole source pixels,
INTER_LINEAR takes one bilinear sample per output pixel), so this is a speed reference only.
The windows are integer crops of the frame (a view, no copy) resized to 64 x 64. Prints the
median wall and thread-CPU time per call with the ids of resample.rs.

    pip install opencv-python-headless numpy
    python3 benches/resample_peer.py [--reps 300]
"""
import argparse
import statistics
import time

import cv2
import numpy as np

FRAME_W, FRAME_H = 640, 480
WINDOW_PX = 64


def frame():
    """The textured frame of resample.rs (same bytes)."""
    x = np.arange(FRAME_W, dtype=np.uint32)[None, :]
    y = np.arange(FRAME_H, dtype=np.uint32)[:, None]
    hsh = (x * np.uint32(2_654_435_761)) ^ (y * np.uint32(40_503))
    img = np.empty((FRAME_H, FRAME_W, 3), np.uint8)
    img[..., 0] = ((x * 255 // FRAME_W).astype(np.uint8)) ^ (hsh >> 27).astype(np.uint8)
    img[..., 1] = np.broadcast_to((y * 255 // FRAME_H).astype(np.uint8), (FRAME_H, FRAME_W))
    img[..., 2] = (hsh >> 13).astype(np.uint8)
    return img


def median_times(fn, reps):
    fn()
    wall, cpu = [], []
    for _ in range(reps):
        w0, c0 = time.perf_counter(), time.thread_time()
        fn()
        cpu.append(time.thread_time() - c0)
        wall.append(time.perf_counter() - w0)
    return statistics.median(wall), statistics.median(cpu)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=300)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    img = frame()
    win150 = img[165:315, 245:395]
    edge = img[390:480, 0:75]  # the in-image part of the edge window
    win40 = img[200:240, 300:340]
    size = (WINDOW_PX, WINDOW_PX)
    cases = [
        ("frame_640x480_to_512x384 INTER_AREA", lambda: cv2.resize(img, (512, 384), interpolation=cv2.INTER_AREA)),
        ("frame_640x480_to_512x384 INTER_LINEAR", lambda: cv2.resize(img, (512, 384), interpolation=cv2.INTER_LINEAR)),
        ("window_150px_to_64x64/plain INTER_AREA", lambda: cv2.resize(win150, size, interpolation=cv2.INTER_AREA)),
        ("window_150px_to_64x64/mirror INTER_AREA+flip",
         lambda: cv2.flip(cv2.resize(win150, size, interpolation=cv2.INTER_AREA), 1)),
        ("window_150px_to_64x64_edge INTER_AREA (in-image part)",
         lambda: cv2.resize(edge, (32, 38), interpolation=cv2.INTER_AREA)),
        ("window_40px_to_64x64 INTER_LINEAR", lambda: cv2.resize(win40, size, interpolation=cv2.INTER_LINEAR)),
    ]
    print(f"OpenCV {cv2.__version__}, 1 thread, median of {args.reps} calls")
    for name, fn in cases:
        wall, cpu = median_times(fn, args.reps)
        print(f"{name:55s} wall {wall * 1e6:9.1f} us   thread CPU {cpu * 1e6:9.1f} us")


if __name__ == "__main__":
    main()
