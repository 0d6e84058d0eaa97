"""Restore held-back synthetic images with a trained checkpoint; write a side-by-side PNG.

Usage: python scripts/demo_restore.py CKPT OUT.png
Held-back scenes are the embedded test split (never trained on), rendered for four water
types with fixed parameters. Prints JSON with PSNR of the degraded input and of the
restoration against the clean image.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from torchmetrics.functional.image import peak_signal_noise_ratio

from ruig.data import Augment, EmbeddedScenes, ParameterSampler, SamplerConfig, UnderwaterDataset
from ruig.data.splits import EMBEDDED_TEST_OFFSET
from ruig.io import label_tile, write_image
from ruig.lit import load_restorer
from ruig.lit.inference import restore_tensor


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("ckpt", type=Path)
    ap.add_argument("out", type=Path)
    args = ap.parse_args()
    model = load_restorer(args.ckpt)
    scenes = EmbeddedScenes(4, include_real=False, offset=EMBEDDED_TEST_OFFSET, height=240, width=320)
    rows, report = [], []
    for water in ("I", "IB", "III", "3C"):
        ds = UnderwaterDataset(scenes, ParameterSampler(SamplerConfig(water_types=(water,), depth_m=(5.0, 5.0))),
                               seed=7, augment=Augment(None, 224, False), fixed_params=True)
        item = ds[len(rows) % len(scenes)]
        restored = restore_tensor(model, item["degraded"])
        psnr_in = float(peak_signal_noise_ratio(item["degraded"][None], item["clean"][None], data_range=1.0))
        psnr_out = float(peak_signal_noise_ratio(restored[None], item["clean"][None], data_range=1.0))
        report.append({"water": water, "psnr_input": round(psnr_in, 2), "psnr_restored": round(psnr_out, 2)})
        rows.append(torch.cat([label_tile(item["degraded"], f"input: Jerlov {water}, 5 m, {psnr_in:.1f} dB"),
                               label_tile(restored, f"restored, {psnr_out:.1f} dB"), label_tile(item["clean"], "clean")], 2))
    grid = (torch.cat(rows, 1).permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
    write_image(args.out, grid)
    mean_in = float(np.mean([r["psnr_input"] for r in report]))
    mean_out = float(np.mean([r["psnr_restored"] for r in report]))
    print(json.dumps({"images": report, "mean_psnr_input": round(mean_in, 2), "mean_psnr_restored": round(mean_out, 2),
                      "psnr_gain_db": round(mean_out - mean_in, 2), "figure": str(args.out)}, indent=1))


if __name__ == "__main__":
    main()
