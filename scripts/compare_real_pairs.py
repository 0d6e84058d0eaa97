"""Compare restorers on real pairs scored per scene: pooled and per-scene means, the worst
scene against the input, and leave-one-scene-out ranges, as JSON.

    python scripts/compare_real_pairs.py NAME=results.json [NAME=results.json ...]

Each ``results.json`` comes from ``ruig-evaluate ... real.scenes=benchmarks/lsui_scenes.csv``
(its ``model`` column). The first one is the reference for the win counts: on how many of
the leave-one-scene-out splits (the mean of scene means with one scene left out) each other
run has the higher PSNR and the lower CIEDE2000. Choosing a recipe on these, not on the
pooled mean alone, keeps one large scene (61 of LSUI's 108 pairs are one seabed) from
deciding.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from statistics import mean


def summary(path: Path) -> dict:
    real = json.loads(path.read_text())["real"]
    scenes = real["scenes"]["per_scene"]
    model = {s: v["methods"]["model"] for s, v in scenes.items()}
    gain = {s: model[s]["PSNR"] - v["methods"]["input"]["PSNR"] for s, v in scenes.items()}
    worst = min(gain, key=gain.get)
    loso = {k: [mean(model[s][k] for s in model if s != out) for out in model] for k in ("PSNR", "CIEDE2000")}
    return {"pooled": {k: real["mean"]["model"][k] for k in real["mean"]["model"]},
            "per_scene_mean": {k: mean(m[k] for m in model.values()) for k in ("PSNR", "CIEDE2000")},
            "worst_scene_vs_input": {"scene": worst, "psnr_gain_db": gain[worst]},
            "loso": loso, "scenes": model}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+", help="NAME=path/to/results.json")
    args = ap.parse_args()
    runs = {}
    for item in args.runs:
        name, _, path = item.partition("=")
        if not path:
            raise SystemExit(f"error: {item}: expected NAME=results.json")
        try:
            runs[name] = summary(Path(path))
        except (OSError, ValueError, KeyError, TypeError) as err:  # unreadable, not JSON, or no per-scene table
            raise SystemExit(f"error: {path}: not a ruig-evaluate results.json with real.scenes "
                             f"({err.__class__.__name__}: {err})") from None
    first = next(iter(runs.values()))
    out = {}
    for name, r in runs.items():
        out[name] = {k: r[k] for k in ("pooled", "per_scene_mean", "worst_scene_vs_input")}
        out[name]["loso_range"] = {k: [min(v), max(v)] for k, v in r["loso"].items()}
        if r is not first:
            out[name]["loso_wins_vs_first"] = {
                "PSNR": sum(a > b for a, b in zip(r["loso"]["PSNR"], first["loso"]["PSNR"])),
                "CIEDE2000": sum(a < b for a, b in zip(r["loso"]["CIEDE2000"], first["loso"]["CIEDE2000"])),
                "splits": len(first["loso"]["PSNR"])}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
