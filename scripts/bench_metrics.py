"""Speed of the no-reference metrics on this machine; prints JSON.

(a) UIQM + UCIQE + CCF of one 1280x720 image together, against the public Python reference
UIQM's time on this machine (0.84 s at 1280x720, figure given with the project's metrics
issue; the reference code is not shipped, so its time is a stated constant, not re-measured);
(b) batched throughput at 256x256, images/s per metric. Usage: python scripts/bench_metrics.py
"""

from __future__ import annotations

import json
import time

import torch

from ruig.metrics import ccf, uciqe, uiqm

REFERENCE_UIQM_1280x720_S = 0.84


def seconds(fn, *args, repeat: int = 3) -> float:
    fn(*args)
    start = time.perf_counter()
    for _ in range(repeat):
        fn(*args)
    return (time.perf_counter() - start) / repeat


def main() -> None:
    gen = torch.Generator().manual_seed(0)
    big = torch.rand(1, 3, 720, 1280, generator=gen)
    t_uiqm, t_uciqe, t_ccf = (seconds(f, big) for f in (uiqm, uciqe, ccf))
    batch = torch.rand(16, 3, 256, 256, generator=gen)
    rates = {f.__name__: round(16 / seconds(f, batch, repeat=1), 2) for f in (uiqm, uciqe, ccf)}
    total = t_uiqm + t_uciqe + t_ccf
    print(json.dumps({
        "threads": torch.get_num_threads(),
        "s_1280x720": {"uiqm[paper]": round(t_uiqm, 4), "uciqe[matlab]": round(t_uciqe, 4), "ccf[matlab]": round(t_ccf, 4),
                       "all_three": round(total, 4)},
        "reference_uiqm_1280x720_s": REFERENCE_UIQM_1280x720_S,
        "all_three_over_reference_uiqm": round(total / REFERENCE_UIQM_1280x720_S, 3), "target": 0.1,
        "images_per_s_256x256_batch16": rates,
    }, indent=1))


if __name__ == "__main__":
    main()
