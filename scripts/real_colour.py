"""Real colour without references, as JSON: per SUIM class, open water and haze on the fixed
held-out fifth of ``real_degraded/``, against ``clean_underwater/``'s colours, per method.

    python scripts/real_colour.py [--ckpt shipped] [--ckpt NAME=path.ckpt ...] [--part held_out]
                                  [--grid OUT.png --per-kind 4] [--size 256]

Targets (``ruig.real_colour``): each subject class's mean chroma (fish FV, reefs RI,
plants PF, divers HD, sea floor SR) within 0.85-1.15 of the same class in clean photographs;
open water (BW) within 30 deg of clean open water's hue with at least 0.6 of its chroma;
on hazy inputs (median dark channel >= 0.25) the output's dark channel below the input's
and its std L* above, on every one. ``--grid``: the first ``--per-kind`` photographs of each
water kind (green, teal, blue, warm, and hazy) beside each restorer and gray world.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from ruig.errors import RUIGError  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("RUIG_SHARED", REPO.parent / "shared"))


def grid_rows(photos: list[Path], per_kind: int, size: int) -> list[Path]:
    """The first ``per_kind`` photographs of each water kind, and of the hazy ones."""
    import kornia

    from ruig.real_colour import HAZY_DARK, _read, dark_channel, water_kind

    picked: dict[str, list[Path]] = {}
    for p in photos:
        x, _ = _read(p, size)
        kinds = [water_kind(kornia.color.rgb_to_lab(x[None])[0])]
        if float(dark_channel(x).median()) >= HAZY_DARK:
            kinds.append("hazy")
        for k in kinds:
            if len(picked.setdefault(k, [])) < per_kind:
                picked[k].append(p)
    return [p for k in ("green", "teal", "blue", "warm", "hazy") for p in picked.get(k, [])]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ckpt", action="append", default=None,
                    help="shipped, a path, or NAME=path (repeatable; default: the shipped restorer)")
    ap.add_argument("--degraded", type=Path, default=SHARED / "data" / "real_degraded")
    ap.add_argument("--clean", type=Path, default=SHARED / "data" / "clean_underwater")
    ap.add_argument("--part", choices=("held_out", "train", "all"), default="held_out")
    ap.add_argument("--size", type=int, default=256, help="long side of the working copies")
    ap.add_argument("--grid", type=Path, default=None, help="also write a grid of photographs per water kind")
    ap.add_argument("--per-kind", type=int, default=4)
    args = ap.parse_args()
    if not 32 <= args.size <= 4096:
        ap.error(f"--size must be 32-4096 pixels, got {args.size}")
    from ruig.baselines import gray_world
    from ruig.lit.checkpoint import named_restorers
    from ruig.real_colour import clean_statistics, colour_report, degraded_photos

    try:
        photos = degraded_photos(args.degraded, args.part)
        methods = dict(named_restorers(args.ckpt or ["shipped"]))
        methods["gray_world"] = gray_world
        clean = clean_statistics(args.clean, args.size)
        report = colour_report(methods, photos, clean, args.size)
        report["part"] = args.part
        if args.grid is not None:
            import numpy as np

            from restored_grid import row
            from ruig.io import write_image

            rows = grid_rows(photos, args.per_kind, args.size)
            named = {k: v for k, v in methods.items()}
            named["gray world"] = named.pop("gray_world")
            strips = [row(p, named, 160) for p in rows]
            width = max(s.shape[-1] for s in strips)
            grid = torch.cat([F.pad(s, (0, width - s.shape[-1])) for s in strips], 1)
            write_image(args.grid, (grid.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8))
            report["grid"] = {"path": str(args.grid), "rows": [p.name for p in rows]}
    except RUIGError as err:
        sys.exit(f"error: {err}")
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
