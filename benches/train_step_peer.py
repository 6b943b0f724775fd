#!/usr/bin/env python3
"""PyTorch CPU peer of `benches/train_step.rs`: the same nets, shapes, losses and optimiser.

The corner net g (`WindowNetConfig::corners_tiny(1)`, 64x64 windows) and the coarse
segmentation net f1 (`SegNetConfig::coarse_tiny(1)`, 512x384 frames), batch 16, timed as forward,
forward + backward, and the full step with AdamW (lr 1e-3, betas 0.9/0.999, eps 1e-8,
weight decay 0.01, as bb8-train's defaults). The `_batch_norm` cases put a BatchNorm2d (train
mode, batch statistics) between each conv and its ReLU, as `bb8 train` trains a net from scratch
(the Rust bench's `_batch_norm` cases). Run it right after the Rust bench, with the same thread
count:

    python3 benches/train_step_peer.py --threads 1
    python3 benches/train_step_peer.py --threads 2

Needs `pip install torch numpy`. Prints the median over `--samples` timed runs (after warm-up).
"""

import argparse
import statistics
import time

import torch
from torch import nn

BATCH = 16

# (c_out, kernel, stride, dilation) of each conv -> ReLU layer; padding = dilation * (k - 1) / 2,
# the same tables as crates/bb8-candle/src/nets/{window_net,seg}.rs.
CORNER_LAYERS = [(16, 3, 2, 1), (32, 3, 1, 1), (64, 3, 2, 1), (64, 3, 1, 1),
                 (128, 3, 2, 1), (128, 3, 1, 1), (128, 3, 2, 1)]
COARSE_LAYERS = [(8, 3, 2, 1), (16, 3, 2, 1), (32, 3, 2, 1), (48, 3, 2, 1),
                 (48, 3, 1, 2), (48, 3, 1, 4)]


def trunk(c_in, layers, norm):
    mods = []
    for c_out, k, s, d in layers:
        mods.append(nn.Conv2d(c_in, c_out, k, stride=s, padding=d * (k - 1) // 2, dilation=d))
        if norm:
            mods.append(nn.BatchNorm2d(c_out, eps=1e-5, momentum=0.1))
        mods.append(nn.ReLU())
        c_in = c_out
    return mods, c_in


def corner_net(norm=False):
    mods, c = trunk(3, CORNER_LAYERS, norm)
    side = 64
    for _, _, s, _ in CORNER_LAYERS:
        side = (side + 2 - 2 - 1) // s + 1
    return nn.Sequential(*mods, nn.Flatten(), nn.Linear(c * side * side, 256), nn.ReLU(),
                         nn.Linear(256, 16))


def coarse_net(norm=False):
    mods, c = trunk(3, COARSE_LAYERS, norm)
    return nn.Sequential(*mods, nn.Conv2d(c, 1, 1))


def corner_loss(pred, target):
    # Eq. 4 as bb8_train::losses::corner_loss: sum of squares / (batch * corners).
    return (pred - target).pow(2).sum() / (pred.shape[0] * pred.shape[1] // 2)


def seg_loss(logits, s):
    # Eq. 1 as bb8_train::losses::seg_loss.
    return (torch.sigmoid(logits) - s).pow(2).mean()


def median_ms(fn, samples, warmup):
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(samples):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--samples", type=int, default=10)
    ap.add_argument("--warmup", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(7)

    cases = []
    for suffix, norm in [("", False), ("_batch_norm", True)]:
        cases += [
            ("corners_tiny_64x64" + suffix, corner_net(norm), corner_loss,
             torch.rand(BATCH, 3, 64, 64) * 4 - 2, torch.rand(BATCH, 16) * 2 - 1),
            ("coarse_tiny_512x384" + suffix, coarse_net(norm), seg_loss,
             torch.rand(BATCH, 3, 384, 512) * 4 - 2, torch.rand(BATCH, 1, 24, 32)),
        ]
    print(f"torch {torch.__version__}, {torch.get_num_threads()} thread(s), batch {BATCH}")
    for name, net, loss_fn, x, t in cases:
        opt = torch.optim.AdamW(net.parameters(), lr=1e-3, betas=(0.9, 0.999), eps=1e-8,
                                weight_decay=0.01)

        def forward():
            with torch.no_grad():
                net(x)

        def forward_backward():
            net.zero_grad(set_to_none=True)
            loss_fn(net(x), t).backward()

        def step():
            opt.zero_grad(set_to_none=True)
            loss_fn(net(x), t).backward()
            opt.step()

        for stage, fn in [("forward", forward), ("forward_backward", forward_backward),
                          ("step", step)]:
            ms = median_ms(fn, args.samples, args.warmup)
            print(f"{name}/{stage}/{args.threads}: median {ms:.2f} ms")


if __name__ == "__main__":
    main()
