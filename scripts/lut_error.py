"""Interpolation error of the renderer's lookup tables against the direct spectral integral.

For every water type (Nikon D90 by default): random vertical depths in [0, 30] m and ranges
(a quarter in [0, 0.5] m, the rest in [0, 40] m), relative error of T, B and the Mallett
matrices M where the exact value exceeds 1e-6 of white. Prints JSON.
Usage: python scripts/lut_error.py [--points 2000] [--camera nikon_d90]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from ruig.optics import WATER_TYPES, backscatter, batch_optics, spectral_model, transmission
from ruig.optics.lut import get_lut
from ruig.optics.wideband import reflectance_matrix
from ruig.optics.lut import backscatter_at, interp_range, transmission_at


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=2000)
    ap.add_argument("--camera", default="nikon_d90")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    n = args.points
    report = {}
    for water in WATER_TYPES:
        lut = get_lut(water, args.camera, True)
        depth = rng.uniform(0, 30, n)
        ranges = np.concatenate([rng.uniform(0, 0.5, n // 4), rng.uniform(0, 40, n - n // 4)])
        optics = batch_optics([water] * n, [args.camera] * n, torch.tensor(depth), with_mallett=True, dtype=torch.float64)
        r = torch.tensor(ranges).reshape(n, 1, 1)
        got = {"T": transmission_at(optics, r).reshape(n, 3).numpy(),
               "B": backscatter_at(optics, r).reshape(n, 3).numpy(),
               "M": interp_range(optics.reflectance.flatten(1, 2), r, optics.range_step_m).reshape(n, 3, 3).numpy()}
        model = spectral_model(water, args.camera)
        exact = {"T": transmission(model, depth, ranges), "B": backscatter(model, depth, ranges),
                 "M": reflectance_matrix(model, depth, ranges)}
        report[water] = {"range_step_m": round(lut.range_step_m, 4), "range_max_m": round(lut.range_max_m, 1),
                         "range_nodes": lut.n_range}
        for k in got:
            mask = exact[k] > 1e-6
            report[water][f"max_rel_err_{k}_percent"] = round(float(np.max(np.abs(got[k][mask] / exact[k][mask] - 1))) * 100, 4)
    worst = {k: max(v[f"max_rel_err_{k}_percent"] for v in report.values()) for k in "TBM"}
    print(json.dumps({"camera": args.camera, "points_per_type": n, "worst_percent": worst, "per_type": report}, indent=1))


if __name__ == "__main__":
    main()
