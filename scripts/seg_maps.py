#!/usr/bin/env python3
"""Where the coarse segmentation net fires on the images of a BOP split: a diagnostic.

Runs the coarse net of a weights file (the NumPy float64 forward of the golden test,
crates/bb8-candle/tests/golden/make_golden.py) on each image resized to the net's input, and
writes one sheet per image: for every object of the set, the image with the net's sigmoid map
over it in red and the ground-truth visible box in green. Prints, per object, over the images
that annotate it: the median of the map's highest cell, the median of the cell under the box
centre, and how many cells are above 0.5 (the pipeline's coarse threshold) inside and outside
the visible box.

usage: scripts/seg_maps.py WEIGHTS DATASET OUT_DIR [--split test] [--images N]

Needs numpy and Pillow. The image is resized with Pillow's bilinear filter, not bb8's own
resampler, so the maps are close to, not exactly, what the pipeline sees. For looking at
(which real development images are for), never for training or tuning.
"""

import argparse
import json
import statistics
import sys
from pathlib import Path

import numpy as np
from PIL import Image

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "crates/bb8-candle/tests/golden"))
import make_golden as ref  # noqa: E402  (the NumPy reference forward and safetensors reader)

THRESHOLD = 0.5
TILE_WH = (320, 240)
TILES_PER_ROW = 4


def coarse_maps(nets, tensors, spec, rgb):
    """Sigmoid maps [n_objects, gh, gw] of the coarse net on an RGB8 image."""
    sw, sh = spec["seg_input_wh"]
    x = np.asarray(Image.fromarray(rgb).resize((sw, sh), Image.BILINEAR), dtype=np.float64) / 255.0
    x = ((x - np.array(spec["mean_rgb"])) / np.array(spec["std_rgb"])).transpose(2, 0, 1)[None]
    y = ref.forward(nets["coarse"], tensors, "coarse", x)[0]
    return 1.0 / (1.0 + np.exp(-y))


def tile(rgb, prob, box):
    """The image darkened, the map in red over it, the box [x, y, w, h] in green."""
    h, w, _ = rgb.shape
    heat = np.asarray(Image.fromarray((prob * 255).astype(np.uint8)).resize((w, h), Image.NEAREST))
    out = rgb.astype(np.float64) * 0.5
    out[..., 0] += heat * 0.5
    out = out.clip(0, 255).astype(np.uint8)
    if box is not None and box[2] > 0 and box[3] > 0:
        x0, y0, bw, bh = box
        x1, y1 = min(x0 + bw, w - 1), min(y0 + bh, h - 1)
        out[y0:y1 + 1, [x0, x1]] = (0, 255, 0)
        out[[y0, y1], x0:x1 + 1] = (0, 255, 0)
    return Image.fromarray(out).resize(TILE_WH)


def main(argv):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("weights")
    p.add_argument("dataset")
    p.add_argument("out_dir")
    p.add_argument("--split", default="test")
    p.add_argument("--images", type=int, default=0, help="at most this many images (0: all)")
    a = p.parse_args(argv)
    tensors, meta = ref.read_safetensors(a.weights)
    nets = json.loads(meta["bb8.nets"])
    spec = json.loads(meta["bb8.input"])
    ids = [o["obj_id"] for o in json.loads(meta["bb8.objects"])]
    out = Path(a.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stats = {i: {"peak": [], "centre": [], "inside": 0, "outside": 0} for i in ids}
    done = 0
    for scene in sorted(Path(a.dataset, a.split).iterdir()):
        gt = json.loads((scene / "scene_gt.json").read_text())
        info = json.loads((scene / "scene_gt_info.json").read_text())
        for key in sorted(gt, key=int):
            if a.images and done >= a.images:
                break
            path = scene / "rgb" / f"{int(key):06d}.png"
            rgb = np.asarray(Image.open(path).convert("RGB"))
            maps = coarse_maps(nets, tensors, spec, rgb)
            gh, gw = maps.shape[1:]
            cell_u, cell_v = rgb.shape[1] / gw, rgb.shape[0] / gh
            boxes = {g["obj_id"]: i["bbox_visib"] for g, i in zip(gt[key], info[key])}
            tiles = []
            for oi, obj in enumerate(ids):
                prob, box = maps[oi], boxes.get(obj)
                tiles.append(tile(rgb, prob, box))
                if box is None or box[2] <= 0:
                    continue
                s = stats[obj]
                x0, y0, bw, bh = box
                cu = min(int((x0 + bw / 2) / cell_u), gw - 1)
                cv = min(int((y0 + bh / 2) / cell_v), gh - 1)
                s["peak"].append(float(prob.max()))
                s["centre"].append(float(prob[cv, cu]))
                on = prob > THRESHOLD
                inside = np.zeros_like(on)
                inside[int(y0 / cell_v):int((y0 + bh) / cell_v) + 1, int(x0 / cell_u):int((x0 + bw) / cell_u) + 1] = True
                s["inside"] += int((on & inside).sum())
                s["outside"] += int((on & ~inside).sum())
            rows = (len(tiles) + TILES_PER_ROW - 1) // TILES_PER_ROW
            sheet = Image.new("RGB", (TILE_WH[0] * TILES_PER_ROW, TILE_WH[1] * rows))
            for j, t in enumerate(tiles):
                sheet.paste(t, ((j % TILES_PER_ROW) * TILE_WH[0], (j // TILES_PER_ROW) * TILE_WH[1]))
            sheet.save(out / f"{scene.name}_{int(key):06d}.png")
            done += 1
    print(f"{'object':>6} {'images':>6} {'peak (median)':>14} {'at centre (median)':>19} "
          f"{'cells > 0.5 in box':>19} {'outside':>8}")
    for obj, s in stats.items():
        if not s["peak"]:
            continue
        print(f"{obj:>6} {len(s['peak']):>6} {statistics.median(s['peak']):>14.3f} "
              f"{statistics.median(s['centre']):>19.3f} {s['inside']:>19} {s['outside']:>8}")
    print(f"{done} sheets in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
