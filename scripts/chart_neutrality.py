"""How neutral do restorers leave a real colour chart's grey patches? JSON per method.

The SQUID frame of ``real_underwater/`` holds a colour chart on the seabed whose grey row
is neutral in the scene: a restorer that removes the water's cast brings those patches to
a* = b* = 0 whatever it does to the rest. Per method (the input, gray world and each
restorer, run on the full-resolution photograph): each patch's CIELab (kornia, D65), and the
mean chroma C* and a*, b* of the five lighter patches (the black one is mostly noise).

    python scripts/chart_neutrality.py [--ckpt shipped] [--ckpt NAME=path.ckpt ...]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
from pathlib import Path

import kornia
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ruig.baselines import gray_world  # noqa: E402
from ruig.errors import InputFileError, RUIGError  # noqa: E402
from ruig.io import read_photo  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("RUIG_SHARED", REPO.parent / "shared"))
PATCHES = REPO / "benchmarks" / "squid_grey_patches.csv"
PHOTO = "squid_RGT_5450_input_rgb.jpg"
SIZE = (684, 1024)  # (h, w) at which the patches were located


def read_patches(path: Path) -> list[tuple[int, int, int]]:
    """(x, y, half) per patch, white to black, from the CSV (``#`` lines are comments)."""
    rows = [r for r in csv.DictReader(line for line in path.read_text().splitlines() if not line.startswith("#"))]
    try:
        return [(int(r["x"]), int(r["y"]), int(r["half"])) for r in rows]
    except (KeyError, TypeError, ValueError) as err:
        raise InputFileError(path, f"expected patch,x,y,half rows of integers ({err})") from None


def patch_lab(image: torch.Tensor, patches) -> torch.Tensor:
    """Mean CIELab (n, 3) of each square patch of an sRGB image (1, 3, H, W) in [0, 1]; the
    coordinates scale with the image's size against :data:`SIZE`."""
    lab = kornia.color.rgb_to_lab(image.clamp(0, 1))[0]
    sy, sx = image.shape[-2] / SIZE[0], image.shape[-1] / SIZE[1]
    out = []
    for x, y, half in patches:
        cx, cy, hx, hy = round(x * sx), round(y * sy), max(1, round(half * sx)), max(1, round(half * sy))
        out.append(lab[:, cy - hy:cy + hy + 1, cx - hx:cx + hx + 1].mean((1, 2)))
    return torch.stack(out)


#: The grey patches summarised, white first: all but the black one, which is mostly noise.
LIGHT_PATCHES = 5


def neutrality(lab: torch.Tensor) -> dict:
    """The grey row's summary: mean C*, a*, b* of the :data:`LIGHT_PATCHES` lighter patches,
    and every patch's CIELab."""
    light = lab[:LIGHT_PATCHES]
    return {"chroma": round(float(light[:, 1:].norm(dim=1).mean()), 2), "a": round(float(light[:, 1].mean()), 2),
            "b": round(float(light[:, 2].mean()), 2), "patches_lab": [[round(float(v), 1) for v in p] for p in lab]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photo", type=Path, default=SHARED / "data" / "real_underwater" / PHOTO)
    ap.add_argument("--ckpt", action="append", default=None,
                    help="shipped, a path, or NAME=path (repeatable; default: the shipped restorer)")
    args = ap.parse_args()
    from ruig.lit.checkpoint import named_restorers

    if not args.photo.is_file():
        sys.exit(f"{args.photo}: not found (set RUIG_SHARED or --photo)")
    try:
        patches = read_patches(PATCHES)
    except InputFileError as err:
        sys.exit(str(err))
    x = torch.from_numpy(np.ascontiguousarray(read_photo(args.photo)[0])).permute(2, 0, 1)[None]  # sRGB in [0, 1]
    methods = {"input": x, "gray_world": gray_world(x)}
    try:
        models = named_restorers(args.ckpt or ["shipped"])
    except RUIGError as err:  # a missing or unreadable checkpoint: one line, no traceback
        sys.exit(str(err))
    with torch.no_grad():
        methods.update({name: model(x) for name, model in models.items()})
    out = {"photo": str(args.photo), "patches": str(PATCHES.relative_to(REPO)),
           "methods": {k: neutrality(patch_lab(v, patches)) for k, v in methods.items()}}
    print(json.dumps(out).replace(']]}, "', ']]},\n "'))  # one line per method


if __name__ == "__main__":
    main()
