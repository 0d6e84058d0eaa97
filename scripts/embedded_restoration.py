"""The embedded Motorcycle RGB-D scene (shipped with scikit-image) rendered in a few waters
and restored, beside its clean version: a picture with ground truth that the repository may
ship (the model card's), and its scores as JSON.

    python scripts/embedded_restoration.py OUT.png [--ckpt shipped] [--ckpt NAME=path.ckpt ...]
                                           [--waters II:5,3C:5,IB:10] [--height 200]

Each row is one water (Jerlov type : vertical depth in metres, a median optical depth of 0.6,
no camera stages): clean | rendered | each restorer | gray world, each tile captioned with
its PSNR and CIEDE2000 against the clean scene; the JSON adds each method's mean chroma
over the clean scene's and the red subject's (the motorcycle's tank: CIELab a* > 25 in the
clean scene) hue and chroma.

Written by hand: no library lays out restorers against a rendered ground truth.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ruig.errors import RUIGError  # noqa: E402


def parse_waters(text: str) -> list[tuple[str, float]]:
    """``"II:5,3C:5"`` -> [("II", 5.0), ("3C", 5.0)], or ValueError naming the bad item."""
    from ruig.optics.report import parse_water_types

    out = []
    for item in text.split(","):
        name, _, depth = item.partition(":")
        try:
            out.append((parse_water_types([name.strip()])[0], float(depth)))
        except (ValueError, RUIGError) as err:
            raise ValueError(f"--waters: {item!r} is not TYPE:DEPTH_M ({err})") from None
    return out


def rendered(water: str, depth_m: float) -> tuple[torch.Tensor, torch.Tensor]:
    """(clean, rendered), each (1, 3, H, W) sRGB in [0, 1], of the Motorcycle scene."""
    from ruig.data.embedded import motorcycle
    from ruig.data.sampling import c_at_550
    from ruig.render import RenderParams, Stages, render

    frame = motorcycle()
    levels = torch.from_numpy(frame.rgb).permute(2, 0, 1)[None]
    rng = torch.from_numpy(frame.depth_m)[None].float()
    rng = rng * 0.6 / (c_at_550(water) * float(rng.nanmedian()))
    img = render(levels, rng, RenderParams.plain([water], [depth_m]), Stages(white_balance=False, noise=False))
    return levels.float() / 255.0, (img * 255).round() / 255


def colour_of(lab: torch.Tensor, mask: torch.Tensor) -> dict:
    a, b = float(lab[1][mask].mean()), float(lab[2][mask].mean())
    return {"chroma": round(float(lab[1:, mask].norm(dim=0).mean()), 1), "hue_deg": round(math.degrees(math.atan2(b, a)))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, help="the figure (PNG)")
    ap.add_argument("--ckpt", action="append", default=None,
                    help="shipped, a path, or NAME=path (repeatable; default: the shipped restorer)")
    ap.add_argument("--waters", default="II:5,3C:5,IB:10")
    ap.add_argument("--height", type=int, default=200)
    args = ap.parse_args()
    if not 16 <= args.height <= 2048:
        ap.error(f"--height must be 16-2048 pixels, got {args.height}")
    try:
        waters = parse_waters(args.waters)
    except ValueError as err:
        ap.error(str(err))
    import kornia
    from torchmetrics.functional.image import peak_signal_noise_ratio

    from ruig.baselines import gray_world
    from ruig.evaluate import ciede2000
    from ruig.io import label_tile, write_image
    from ruig.lit.checkpoint import named_restorers

    try:
        methods = dict(named_restorers(args.ckpt or ["shipped"]))
    except RUIGError as err:
        sys.exit(f"error: {err}")
    methods["gray world"] = gray_world

    def tile(img: torch.Tensor) -> torch.Tensor:
        h, w = img.shape[-2:]
        return F.interpolate(img, (args.height, round(w * args.height / h)), mode="bilinear", antialias=True,
                             align_corners=False)[0].clamp(0, 1)

    strips, report = [], {"scene": "skimage.data.stereo_motorcycle", "median_optical_depth": 0.6, "waters": {}}
    for water, depth in waters:
        clean, x = rendered(water, depth)
        lab_clean = kornia.color.rgb_to_lab(clean)[0]
        red = lab_clean[1] > 25
        ref_chroma = float(lab_clean[1:].norm(dim=0).mean())
        outs = {"rendered": x}
        with torch.no_grad():
            outs.update({name: fn(x).clamp(0, 1) for name, fn in methods.items()})
        row = {"clean": {"red_subject": colour_of(lab_clean, red)}}
        tiles = [label_tile(tile(clean), f"clean ({water}, {depth:g} m)")]
        for name, o in outs.items():
            o8 = (o * 255).round() / 255
            psnr = float(peak_signal_noise_ratio(o8, clean, data_range=1.0))
            de = ciede2000(o8[0], clean[0])
            lab = kornia.color.rgb_to_lab(o8)[0]
            row[name] = {"PSNR": round(psnr, 2), "CIEDE2000": round(de, 2),
                         "chroma_vs_clean": round(float(lab[1:].norm(dim=0).mean()) / ref_chroma, 3),
                         "red_subject": colour_of(lab, red)}
            tiles.append(label_tile(tile(o8), f"{name} {psnr:.1f} dB dE {de:.1f}"))
        strips.append(torch.cat(tiles, 2))
        report["waters"][f"{water}:{depth:g}"] = row
    grid = torch.cat(strips, 1)
    try:
        write_image(args.out, (grid.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8))
    except RUIGError as err:
        sys.exit(f"error: {err}")
    report["figure"] = str(args.out)
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
