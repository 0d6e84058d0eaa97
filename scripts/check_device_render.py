"""Same parameters, same image on the CPU and on an accelerator; prints JSON, exits 1 on a miss.

Renders a batch of embedded scenes with sampled parameters (every camera stage on, every
water type) on the CPU and on ``--device`` (default cuda), and reports:
- ``linear_max_abs``: the largest difference with quantisation off (must be <= 1e-5);
- ``levels_off_fraction``: with 8-bit output, the fraction of values one level apart (floating
  point rounding near a level boundary; must stay below 1e-3) and the largest difference;
- ``render_on_device``: the DataModule's render-after-transfer path against rendering in
  the workers, as training uses it.
On the CPU the default render (``backend="auto"``) runs the C kernel, on an accelerator the
torch stages; ``--torch-on-device`` runs the device side with ``backend="torch"`` even where
it is the CPU, so that ``--device cpu`` checks everything but the accelerator's arithmetic.
Usage: python scripts/check_device_render.py [--device cuda] [--batch 8] [--torch-on-device]
"""

from __future__ import annotations

import argparse
import json
import sys

import torch

from ruig.data import EmbeddedScenes, ParameterSampler, UnderwaterDataset
from ruig.data.dataset import collate, render_batch
from ruig.render import RenderParams, Stages, render


def compare(cpu: torch.Tensor, dev: torch.Tensor) -> dict:
    diff = (cpu - dev.cpu()).abs()
    return {"max_abs": float(diff.max()), "off_fraction": float((diff > 1e-6).float().mean())}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--torch-on-device", action="store_true", help="the device side without the C kernel")
    args = ap.parse_args()
    device_backend = "torch" if args.torch_on_device else "auto"

    if args.device.startswith("cuda") and not torch.cuda.is_available():
        print(json.dumps({"error": "no CUDA device"}))
        return 2
    ds = UnderwaterDataset(EmbeddedScenes(args.batch + 2), ParameterSampler())  # rendered as in the workers
    batch = collate([ds[i] for i in range(args.batch)])
    levels = (batch["clean"] * 255).round().to(torch.uint8)
    params = RenderParams.collate(batch["params"])
    report, ok = {"device": str(torch.device(args.device)), "batch": args.batch,
                  "water": params.water}, True
    with torch.no_grad():
        lin_cpu = render(levels, batch["range_m"], params, Stages(quantize=False))
        q_cpu = render(levels, batch["range_m"], params)
        on_dev = levels.to(args.device), batch["range_m"].to(args.device), params
        lin_dev = render(*on_dev, Stages(quantize=False), backend=device_backend)
        q_dev = render(*on_dev, backend=device_backend)
    lin, q = compare(lin_cpu, lin_dev), compare(q_cpu, q_dev)
    report["eager"] = {"linear_max_abs": lin["max_abs"], "levels_off_fraction": q["off_fraction"],
                       "levels_max_abs": q["max_abs"]}
    ok &= lin["max_abs"] <= 1e-5 and q["off_fraction"] < 1e-3 and q["max_abs"] <= 1 / 255 + 1e-6
    moved = {k: (v.to(args.device) if isinstance(v, torch.Tensor) else v) for k, v in batch.items() if k != "degraded"}
    report["render_on_device"] = compare(batch["degraded"], render_batch(moved, Stages(), device_backend))
    ok &= report["render_on_device"]["off_fraction"] < 1e-3
    report["ok"] = bool(ok)
    print(json.dumps(report, indent=1))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
