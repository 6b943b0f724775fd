#!/usr/bin/env python3
"""Colour changes to a BOP split's images, to ask what the seg nets key on: a diagnostic.

Writes a copy of a split (every file but the images copied as they are) with its images changed,
for `scripts/seg_maps.py` or `bb8 eval` to be run on:

  synthetic split with mask_visib (from `bb8 synth`), one of
    gain F          every pixel times F
    objects F       the targets' visible pixels times F
    background F    all other pixels times F
    warm            every pixel times (1, 0.95, 0.85)
    red|green|blue F  that channel of every pixel times F (also on a real split: session 22's
                    white-balance check)
  real split, with the two copies of it that `paste_renders` writes (our renders over the real objects
  at their true poses, PASTED; and one object per image on grey, `--background gray --isolate`, ISO):
    match-real      our pasted render of each object recoloured per channel to the real object's mean
                    colour (the mean over all the images of its pixels that the paste changed)
    match-grey      the same, with one gain for the three channels (their mean), so only the brightness

usage: scripts/recolour_diag.py SRC OUT MODE [F]              (the modes above; SRC a BOP folder)
       scripts/recolour_diag.py PASTED OUT MODE --real REAL --iso ISO   (match-*; REAL, ISO: BOP folders)

Session 20 found with it that a per-channel tint of a few percent hides the white objects from the
shipped coarse net while global changes do not (README "Train"). For looking at (the real
development images are for that), never for training or tuning. Needs numpy and Pillow.
"""

import argparse
import json
import shutil
from pathlib import Path

import numpy as np
from PIL import Image

WARM = np.array([1.0, 0.95, 0.85])
CHANNELS = {"red": 0, "green": 1, "blue": 2}


def load(p):
    return np.asarray(Image.open(p).convert("RGB"), dtype=np.float64)


def save(x, p):
    Image.fromarray(np.clip(x, 0, 255).round().astype(np.uint8)).save(p)


def synthetic(src, out, mode, f):
    for p in sorted(src.glob("test*/*/rgb/*.png")) + sorted(src.glob("train*/*/rgb/*.png")):
        x = load(p)
        m = np.zeros(x.shape[:2], bool)
        for mp in p.parent.parent.glob(f"mask_visib/{p.stem}_*.png"):
            m |= np.asarray(Image.open(mp)) > 0
        if mode == "gain":
            x = x * f
        elif mode == "objects":
            x[m] *= f
        elif mode == "background":
            x[~m] *= f
        elif mode in CHANNELS:
            x[..., CHANNELS[mode]] *= f
        else:
            x = x * WARM
        save(x, out / p.relative_to(src))


def iso_masks(iso):
    """{(scene folder, source image id): [(obj_id, mask)]} from the isolated copy (id = 100·src + k)."""
    masks = {}
    for scene in sorted(iso.glob("test/*")):
        gt = json.loads((scene / "scene_gt.json").read_text())
        for k, inst in gt.items():
            a = load(scene / "rgb" / f"{int(k):06d}.png")
            masks.setdefault((scene.name, int(k) // 100), []).append(
                (inst[0]["obj_id"], np.abs(a - a[0, 0]).sum(-1) > 0)
            )
    return masks


def matched(pasted, out, real, iso, mode):
    masks = iso_masks(iso)
    sums = {}
    pairs = {}
    for (scene, src), ms in masks.items():
        name = f"test/{scene}/rgb/{src:06d}.png"
        r, p = load(real / name), load(pasted / name)
        changed = np.abs(r - p).sum(-1) > 0
        pairs[name] = (p, [(o, m & changed) for o, m in ms])
        for o, m in pairs[name][1]:
            s = sums.setdefault(o, [np.zeros(3), np.zeros(3)])
            s[0] += r[m].sum(0)
            s[1] += p[m].sum(0)
    gains = {o: s[0] / np.maximum(s[1], 1e-9) for o, s in sums.items()}
    for o in sorted(gains):
        print(f"object {o}: real / ours per channel {np.round(gains[o], 3).tolist()}")
    for name, (p, ms) in pairs.items():
        q = p.copy()
        for o, m in ms:
            g = gains[o] if mode == "match-real" else gains[o].mean()
            q[m] = p[m] * g
        save(q, out / name)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("src", type=Path)
    ap.add_argument("out", type=Path)
    modes = ["gain", "objects", "background", "warm", *CHANNELS, "match-real", "match-grey"]
    ap.add_argument("mode", choices=modes)
    ap.add_argument("factor", type=float, nargs="?", default=1.0)
    ap.add_argument("--real", type=Path)
    ap.add_argument("--iso", type=Path)
    a = ap.parse_args()
    if a.out.exists():
        ap.error(f"{a.out} exists")
    if a.mode.startswith("match") and (a.real is None or a.iso is None):
        ap.error(f"{a.mode} needs --real and --iso")
    shutil.copytree(a.src, a.out)
    if a.mode.startswith("match"):
        matched(a.src, a.out, a.real, a.iso, a.mode)
    else:
        synthetic(a.src, a.out, a.mode, a.factor)


if __name__ == "__main__":
    main()
