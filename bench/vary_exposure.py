#!/usr/bin/env python3
"""Make an exposure-varied copy of an opaque NeRF-synthetic dataset (e.g. ../shared/data/garden).

Each image i (every split) is decoded from sRGB to linear light, multiplied per channel by
2^u_i (1 + v_ic) with u_i uniform in [-stops, stops] and v_ic uniform in [-wb, wb] (seeded, the
same formula as `cnerf synth`'s `exposure`), clipped to [0, 1] and encoded back to 8-bit sRGB.
The factors are written to DST/exposure.json.

    python3 bench/vary_exposure.py ../shared/data/garden /tmp/garden_exposure --stops 0.5 --wb 0.1
"""
import argparse, json, os, shutil
import numpy as np
from PIL import Image

def to_lin(c):
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)

def to_srgb(c):
    c = np.clip(c, 0.0, 1.0)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * c ** (1 / 2.4) - 0.055)

ap = argparse.ArgumentParser()
ap.add_argument("src"); ap.add_argument("dst")
ap.add_argument("--stops", type=float, default=0.5)
ap.add_argument("--wb", type=float, default=0.1)
ap.add_argument("--seed", type=int, default=0)
a = ap.parse_args()
rng = np.random.default_rng(a.seed)
os.makedirs(a.dst, exist_ok=True)
factors = {}
for split in ["train", "val", "test"]:
    tj = os.path.join(a.src, f"transforms_{split}.json")
    if not os.path.exists(tj):
        continue
    shutil.copy(tj, a.dst)
    meta = json.load(open(tj))
    os.makedirs(os.path.join(a.dst, split), exist_ok=True)
    factors[split] = []
    for f in meta["frames"]:
        rel = f["file_path"].lstrip("./")
        src = os.path.join(a.src, rel + ".png")
        im = np.asarray(Image.open(src)).astype(np.float64) / 255.0
        if im.shape[2] == 4:
            raise SystemExit(f"{src}: has alpha; this script is for opaque datasets")
        g = 2.0 ** rng.uniform(-a.stops, a.stops)
        wb = 1.0 + rng.uniform(-a.wb, a.wb, 3)
        k = g * wb
        out = to_srgb(to_lin(im) * k[None, None, :])
        Image.fromarray(np.round(out * 255).astype(np.uint8), "RGB").save(os.path.join(a.dst, rel + ".png"))
        factors[split].append({"file": rel, "gain": g, "factors": k.tolist()})
for extra in ["scene_info.json"]:
    p = os.path.join(a.src, extra)
    if os.path.exists(p):
        shutil.copy(p, a.dst)
json.dump({"stops": a.stops, "white_balance": a.wb, "seed": a.seed, "per_image": factors}, open(os.path.join(a.dst, "exposure.json"), "w"), indent=1)
print(f"{sum(len(v) for v in factors.values())} images -> {a.dst}")
