"""Speed of the no-reference metrics on this machine; prints JSON.

(a) UIQM + UCIQE + CCF of one 1280x720 image together (a real underwater photograph from
``shared/data/real_underwater`` resized bicubically when that folder is beside the checkout,
else noise), median of 5 runs, against the public Python reference UIQM's time on this
machine (0.84 s at 1280x720, figure given with the project's metrics issue; the reference
code is not shipped, so its time is a stated constant, not re-measured);
(b) batched throughput at 256x256, images/s per metric. The process keeps freed memory for
reuse, as the command-line programs do (``ruig.memory``). Usage: python scripts/bench_metrics.py
"""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ruig.memory import retain_freed_memory
from ruig.metrics import ccf, uciqe, uiqm

REFERENCE_UIQM_1280x720_S = 0.84
PHOTO = Path(__file__).resolve().parents[2] / "shared" / "data" / "real_underwater" / "berman_shipwreck_input.jpg"


def seconds(fn, *args, repeat: int = 5) -> float:
    fn(*args)
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn(*args)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def test_image(gen: torch.Generator) -> tuple[torch.Tensor, str]:
    if PHOTO.is_file():
        from ruig.io import read_photo

        rgb = torch.from_numpy(np.ascontiguousarray(read_photo(PHOTO)[0])).permute(2, 0, 1)[None]
        return F.interpolate(rgb, (720, 1280), mode="bicubic", align_corners=False).clamp(0, 1), PHOTO.name
    return torch.rand(1, 3, 720, 1280, generator=gen), "uniform noise"


def main() -> None:
    retain_freed_memory()  # as ruig-evaluate does: large buffers are reused, not page-faulted in again
    gen = torch.Generator().manual_seed(0)
    big, source = test_image(gen)
    t_uiqm, t_uciqe, t_ccf = (seconds(f, big) for f in (uiqm, uciqe, ccf))
    batch = torch.rand(16, 3, 256, 256, generator=gen)
    rates = {f.__name__: round(16 / seconds(f, batch, repeat=1), 2) for f in (uiqm, uciqe, ccf)}
    total = t_uiqm + t_uciqe + t_ccf
    print(json.dumps({
        "threads": torch.get_num_threads(), "image": source,
        "s_1280x720": {"uiqm[paper]": round(t_uiqm, 4), "uciqe[matlab]": round(t_uciqe, 4), "ccf[matlab]": round(t_ccf, 4),
                       "all_three": round(total, 4)},
        "reference_uiqm_1280x720_s": REFERENCE_UIQM_1280x720_S,
        "all_three_over_reference_uiqm": round(total / REFERENCE_UIQM_1280x720_S, 3), "target": 0.1,
        "images_per_s_256x256_batch16": rates,
    }, indent=1))


if __name__ == "__main__":
    main()
