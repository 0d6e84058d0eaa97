"""How long a user waits for one restored photograph: the shipped restorer (or a given
checkpoint) on 1280x720 and other sizes, against gray world in the same run, as JSON.

    python scripts/bench_restore.py [--ckpt PATH] [--sizes 1280x720,1920x1080] [--repeat 5]

Times the whole ``restore_tensor`` call (the network at its working size, the upsampled
colour transforms applied at full resolution); median of ``--repeat`` runs after a warm-up.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ruig.baselines import gray_world  # noqa: E402
from ruig.lit import load_restorer  # noqa: E402
from ruig.lit.inference import restore_tensor  # noqa: E402
from ruig.native import cpu_name  # noqa: E402


def median_time(fn, repeat: int) -> float:
    fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ckpt", default=None, help="checkpoint or .safetensors (default: the shipped restorer)")
    ap.add_argument("--sizes", default="1280x720,640x480,1920x1080")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    model = load_restorer(args.ckpt)
    out = {"cpu": cpu_name(), "threads": torch.get_num_threads(), "model": args.ckpt or "shipped", "sizes": {}}
    for size in args.sizes.split(","):
        w, h = (int(v) for v in size.split("x"))
        x = torch.rand(3, h, w, generator=torch.Generator().manual_seed(0))
        t_model = median_time(lambda: restore_tensor(model, x), args.repeat)
        t_gray = median_time(lambda: gray_world(x[None]), args.repeat)
        out["sizes"][size] = {"model_s": round(t_model, 4), "gray_world_s": round(t_gray, 4),
                              "model_over_gray_world": round(t_model / t_gray, 2)}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
