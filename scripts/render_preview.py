"""Render the embedded Motorcycle scene in all 10 Jerlov water types and save one grid PNG.

Usage: python scripts/render_preview.py OUT.png [--depth-m 5]
Physics only (k_veil 1), then auto-exposure so turbid types stay visible; the range of
each type is scaled so the scene's median optical depth at 550 nm is 1.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from ruig.data import Augment
from ruig.data.embedded import motorcycle
from ruig.data.dataset import prepare_clean
from ruig.data.sampling import c_at_550
from ruig.io import label_tile, write_image
from ruig.optics import WATER_TYPES
from ruig.render import RenderParams, Stages, render


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("out", type=Path)
    ap.add_argument("--depth-m", type=float, default=5.0)
    args = ap.parse_args()
    levels, range_m = prepare_clean(motorcycle(), Augment(None, 480, False), None)
    clean = levels.float() / 255
    median = float(range_m.median())
    tiles = [label_tile(clean, "clean (in air)")]
    for water in WATER_TYPES:
        params = RenderParams.plain([water], [args.depth_m])
        scale = 1.0 / (c_at_550(water) * median)
        img = render(levels[None], (range_m * scale)[None], params, Stages(white_balance=False, noise=False))[0]
        tiles.append(label_tile(img, f"Jerlov {water}, depth {args.depth_m:g} m, median c(550 nm) r = 1"))
    rows = [torch.cat(tiles[i : i + 4] + [torch.ones_like(clean)] * (4 - len(tiles[i : i + 4])), 2) for i in range(0, 12, 4)]
    grid = (torch.cat(rows, 1).permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
    half = Image.fromarray(grid).resize((grid.shape[1] // 2, grid.shape[0] // 2), Image.LANCZOS)
    write_image(args.out, np.asarray(half))
    print(f"wrote {args.out} (clean, then {', '.join(WATER_TYPES)} at {args.depth_m:g} m)")


if __name__ == "__main__":
    main()
