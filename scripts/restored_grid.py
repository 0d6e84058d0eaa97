"""Real photographs side by side: input | each restorer | gray world | reference, one row per
photograph, each tile labelled, as one PNG (the model card's grids).

    python scripts/restored_grid.py OUT.png PHOTO_OR_FOLDER... [--ckpt shipped] [--ckpt NAME=path.ckpt ...]
                                    [--height 240] [--no-gray-world]

A folder stands for its photographs (``*_reference.*`` files are not rows). A photograph
named ``X_input.*`` with an ``X_reference.*`` beside it gets the reference as its last
tile, with each method's PSNR and CIEDE2000 against it at the tile's size. Videos are not
read: pass a frame saved as a photograph. OUT must not be one of the photographs.

Written by hand: no library lays out several restorers' outputs beside their references.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ruig.errors import InputFileError, RUIGError  # noqa: E402


def photos_of(args: list[Path]) -> list[Path]:
    """The photographs named, folders expanded (sorted, references left out)."""
    from ruig.io import PHOTO_SUFFIXES

    out = []
    for p in args:
        if p.is_dir():
            out += sorted(f for f in p.iterdir() if f.suffix.lower() in PHOTO_SUFFIXES and "_reference" not in f.stem)
        elif p.is_file():
            out.append(p)
        else:
            raise InputFileError(p, "no such photograph or folder")
    if not out:
        raise InputFileError(args[0] if args else Path("."), "holds no photographs")
    return out


def row(photo: Path, methods: dict, height: int) -> torch.Tensor:
    """One labelled strip (3, height, W) for ``photo``."""
    from torchmetrics.functional.image import peak_signal_noise_ratio

    from ruig.evaluate import ciede2000, reference_of
    from ruig.io import label_tile, read_photo

    def tile(img: torch.Tensor) -> torch.Tensor:
        h, w = img.shape[-2:]
        return F.interpolate(img[None], (height, max(1, round(w * height / h))), mode="bilinear",
                             antialias=True, align_corners=False)[0].clamp(0, 1)

    x = torch.from_numpy(read_photo(photo)[0]).permute(2, 0, 1)
    ref_path = reference_of(photo)
    ref = None
    if ref_path is not None:
        ref = torch.from_numpy(read_photo(ref_path)[0]).permute(2, 0, 1)
        if ref.shape != x.shape:
            raise InputFileError(ref_path, f"is {ref.shape[-1]}x{ref.shape[-2]} but its photograph {photo.name} is "
                                           f"{x.shape[-1]}x{x.shape[-2]}")
        ref = tile(ref)
    tiles = []
    for name, fn in {"input": None, **methods}.items():
        with torch.no_grad():
            out = tile(x if fn is None else fn(x[None])[0])
        text = f"{photo.stem} input" if fn is None else name
        if ref is not None:  # scored on the 8-bit tiles a reader sees
            o8, r8 = (torch.round(v * 255) / 255 for v in (out, ref))
            text += f" {float(peak_signal_noise_ratio(o8[None], r8[None], data_range=1.0)):.1f} dB dE {ciede2000(o8, r8):.1f}"
        tiles.append(label_tile(out, text))
    if ref is not None:
        tiles.append(label_tile(ref, "reference"))
    return torch.cat(tiles, 2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, help="the grid (PNG)")
    ap.add_argument("photos", type=Path, nargs="+", help="photographs or folders of them")
    ap.add_argument("--ckpt", action="append", default=None,
                    help="shipped, a path, or NAME=path (repeatable; default: the shipped restorer)")
    ap.add_argument("--height", type=int, default=240, help="height of each tile in pixels")
    ap.add_argument("--no-gray-world", action="store_true", help="leave out the gray-world column")
    args = ap.parse_args()
    if not 16 <= args.height <= 2048:
        ap.error(f"--height must be 16-2048 pixels, got {args.height}")
    from ruig.baselines import gray_world
    from ruig.io import write_image
    from ruig.lit.checkpoint import named_restorers

    try:
        photos = photos_of(args.photos)
        if any(args.out.resolve() == p.resolve() for p in photos):
            raise InputFileError(args.out, "is one of the photographs: it would be overwritten")
        methods = dict(named_restorers(args.ckpt or ["shipped"]))
        if not args.no_gray_world:
            methods["gray world"] = gray_world
        strips = [row(p, methods, args.height) for p in photos]
        width = max(s.shape[-1] for s in strips)
        grid = torch.cat([F.pad(s, (0, width - s.shape[-1])) for s in strips], 1)
        write_image(args.out, (grid.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8))
    except RUIGError as err:
        sys.exit(f"error: {err}")
    print(f"{args.out}: {len(photos)} photographs x {len(methods) + 1} columns, {grid.shape[-1]}x{grid.shape[-2]} px")


if __name__ == "__main__":
    main()
