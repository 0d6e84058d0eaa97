"""What an affine restorer's colour transforms do on real pairs, against what the references
need, as JSON.

    python scripts/transform_stats.py [--ckpt PATH] [--pairs DIR] [--size 256] [--smooth 0,2,4,8]

For each ``*_input.*`` / ``*_reference.*`` pair of ``--pairs`` (default
``RUIG_SHARED/data/real_paired_lsui``), resized to ``--size`` square as ``ruig-evaluate``
does:

- ``restorer``: the share of the transforms' coefficient weight in the cross terms (that mix
  the channels), and ``chroma_over_grey``: the largest gain of the 3x3 part on colour
  differences (the plane orthogonal to grey) over its gain on grey (1 for the identity; under
  1 pulls colours towards grey), averaged over the grid and the pairs.
- ``references``: the same two numbers for the best single 3x4 transform (least squares in
  linear RGB) from each input to its reference, and the PSNR that it and the best gain and
  offset per channel reach: how far a global transform takes the input.
- ``output_to_reference``: the PSNR of the restorer's output after the best global 3x4, and
  after the best global grey gain and offset: the part of its error that one global
  correction removes.
- ``smooth``: PSNR and CIEDE2000 with the transforms blurred over the grid (a Gaussian, std
  in cells, kornia; the setting ``smooth`` of :class:`ruig.nn.AffineRestorer`); ``global``:
  one mean transform for the whole photograph.

Written by hand: no library reports these statistics.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
from pathlib import Path

import torch
from torchmetrics.functional.image import peak_signal_noise_ratio

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ruig.evaluate import _resize, ciede2000, reference_of  # noqa: E402
from ruig.errors import RUIGError  # noqa: E402
from ruig.io import read_photo  # noqa: E402
from ruig.lit import load_restorer  # noqa: E402
from ruig.nn.affine import blur_transforms  # noqa: E402
from ruig.render.functional import linear_to_srgb, srgb_to_linear  # noqa: E402

SHARED = Path(os.environ.get("RUIG_SHARED", Path(__file__).resolve().parents[2] / "shared"))
GREY_PLANE = torch.eye(3, dtype=torch.float64) - 1 / 3  # projection onto colour differences


def mixing(a: torch.Tensor) -> tuple[float, float]:
    """(cross-term share, chroma gain over grey gain), averaged over 3x3 matrices ``a`` (N, 3, 3)."""
    a = a.double()
    diag = torch.diagonal(a, dim1=-2, dim2=-1).abs().sum(-1)
    total = a.abs().sum((-2, -1))
    grey = (a @ torch.full((3,), 1 / math.sqrt(3), dtype=a.dtype)).norm(dim=-1)
    chroma = torch.linalg.matrix_norm(GREY_PLANE @ a @ GREY_PLANE, ord=2)
    return float(((total - diag) / total).mean()), float((chroma / grey).mean())


def fit(x: torch.Tensor, y: torch.Tensor, per_channel: bool = False) -> torch.Tensor:
    """Least-squares (3, 4) transform of linear RGB ``x`` (3, N) onto ``y`` (3, N); a gain and an
    offset per channel with ``per_channel``."""
    ones = torch.ones(1, x.shape[1], dtype=x.dtype)
    if not per_channel:
        return torch.linalg.lstsq(torch.cat([x, ones]).T, y.T).solution.T
    out = torch.zeros(3, 4, dtype=x.dtype)
    for c in range(3):
        gain, offset = torch.linalg.lstsq(torch.cat([x[c:c + 1], ones]).T, y[c:c + 1].T).solution[:, 0]
        out[c, c], out[c, 3] = gain, offset
    return out


def apply(t: torch.Tensor, x: torch.Tensor, shape) -> torch.Tensor:
    ones = torch.ones(1, x.shape[1], dtype=x.dtype)
    return linear_to_srgb((t @ torch.cat([x, ones])).clamp(0, 1).float().reshape(shape))


def psnr(a: torch.Tensor, b: torch.Tensor) -> float:
    return float(peak_signal_noise_ratio(a, b, data_range=1.0))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--ckpt", default=None, help="checkpoint or .safetensors of an affine restorer (default: the shipped one)")
    ap.add_argument("--pairs", default=str(SHARED / "data" / "real_paired_lsui"))
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--smooth", default="0,2,4,8", help="stds in grid cells; 'global' is always added")
    args = ap.parse_args()
    folder = Path(args.pairs)
    inputs = sorted(p for p in folder.glob("*_input.*")) if folder.is_dir() else []
    if not inputs:
        sys.exit(f"error: {folder}: no *_input.* photographs (set --pairs or RUIG_SHARED)")
    try:
        stds = sorted({0.0} | {float(v) for v in args.smooth.split(",") if v.strip()})
    except ValueError:
        sys.exit(f"error: --smooth must be comma-separated numbers (stds in grid cells), got {args.smooth!r}")
    try:
        net = load_restorer(args.ckpt).net.eval()
    except RUIGError as err:  # a missing or unreadable checkpoint: one line, no traceback
        sys.exit(f"error: {err}")
    if not hasattr(net, "coefficients"):
        sys.exit(f"error: {args.ckpt}: not an affine restorer (it predicts no colour transforms)")
    stds = stds + ["global"]
    rows = {k: [] for k in ("cross", "ratio", "ref_cross", "ref_ratio", "ref_3x4", "ref_gain", "out_3x4", "out_grey")}
    scores = {str(s): ([], []) for s in stds}
    for path in inputs:
        ref = reference_of(path)
        if ref is None:
            sys.exit(f"error: {path}: no matching *_reference photograph in {folder}")
        x = _resize(torch.from_numpy(read_photo(path)[0]).permute(2, 0, 1).float(), args.size)
        y = _resize(torch.from_numpy(read_photo(ref)[0]).permute(2, 0, 1).float(), args.size)
        xl, yl = (srgb_to_linear(v).reshape(3, -1).double() for v in (x, y))
        with torch.no_grad():
            coeffs = net.coefficients(x[None])
            grid = coeffs[0, :, :3].permute(2, 3, 0, 1).reshape(-1, 3, 3)
            for s in stds:
                if s == "global":
                    c = coeffs.mean((-2, -1), keepdim=True).expand_as(coeffs)
                elif s == 0:
                    c = coeffs
                else:
                    c = blur_transforms(coeffs, s)
                out = net.apply_coefficients(x[None], c)[0].clamp(0, 1)
                scores[str(s)][0].append(psnr(out, y))
                scores[str(s)][1].append(ciede2000(out, y))
                if s == 0:
                    restored = out
        cross, ratio = mixing(grid)
        rows["cross"].append(cross), rows["ratio"].append(ratio)
        t = fit(xl, yl)
        cross, ratio = mixing(t[None, :, :3])
        rows["ref_cross"].append(cross), rows["ref_ratio"].append(ratio)
        rows["ref_3x4"].append(psnr(apply(t, xl, y.shape), y))
        rows["ref_gain"].append(psnr(apply(fit(xl, yl, per_channel=True), xl, y.shape), y))
        ol = srgb_to_linear(restored).reshape(3, -1).double()
        rows["out_3x4"].append(psnr(apply(fit(ol, yl), ol, y.shape), y))
        # one gain and one offset shared by the three channels, fitted on the grey levels
        lum = torch.stack([ol.mean(0), torch.ones_like(ol[0])]).T
        gain, offset = torch.linalg.lstsq(lum, yl.mean(0)[:, None]).solution[:, 0]
        grey = torch.cat([torch.eye(3, dtype=ol.dtype) * gain, torch.full((3, 1), float(offset), dtype=ol.dtype)], 1)
        rows["out_grey"].append(psnr(apply(grey, ol, y.shape), y))
    m = {k: round(statistics.mean(v), 3) for k, v in rows.items()}
    print(json.dumps({
        "pairs": len(inputs), "size": args.size, "restorer": args.ckpt or "shipped",
        "restorer_transforms": {"cross_share": m["cross"], "chroma_over_grey": m["ratio"]},
        "references": {"cross_share": m["ref_cross"], "chroma_over_grey": m["ref_ratio"],
                       "psnr_best_global_3x4": m["ref_3x4"], "psnr_best_gain_offset_per_channel": m["ref_gain"]},
        "output_to_reference": {"psnr": round(statistics.mean(scores["0.0"][0]), 3),
                                "psnr_after_best_global_3x4": m["out_3x4"],
                                "psnr_after_best_grey_gain_offset": m["out_grey"]},
        "smooth": {s: {"PSNR": round(statistics.mean(v[0]), 3), "CIEDE2000": round(statistics.mean(v[1]), 3)}
                   for s, v in scores.items()},
    }, indent=1))


if __name__ == "__main__":
    main()
