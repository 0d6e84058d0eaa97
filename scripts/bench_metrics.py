"""Speed of the no-reference metrics on this machine; prints JSON.

(a) UIQM + UCIQE + CCF of one 1280x720 image together (a real underwater photograph from
``shared/data/real_underwater`` resized bicubically when that folder is beside the checkout,
else noise), median of 5 runs, against the public Python reference UIQM's time. That time is
measured in the same run on the same image: ``reference_style_uiqm`` below computes the
reference's convention (§1.1, ``funiegan``) the way the reference does it (Python's
``sorted`` and ``sum`` for the trimmed means, ``scipy.ndimage.sobel``, a Python loop over the
10x10 blocks), and its value is checked against ``ruig.metrics.uiqm``. On a quiet machine it
takes the 0.84 s (1280x720) and 0.055 s (256x256) that the project's metrics issue gives for
the reference; the ratio to that stated constant is printed too.
The torch code (what runs where the kernel was not built) is timed too.
(b) batched throughput at 256x256, images/s per metric. The process keeps freed memory for
reuse, as the command-line programs do (``ruig.memory``).
(c) the same ratio as (a) over a varied set of 1280x720 images (photographs, a smooth
upscaled one, flat regions, noise), and its worst case; and which vector extensions the
metric kernel was compiled for. Usage: python scripts/bench_metrics.py
"""

from __future__ import annotations

import functools
import json
import math
import os
import statistics
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ruig.memory import retain_freed_memory
from ruig.metrics import ccf, uciqe, uiqm
from ruig.metrics.kernel import kernel
from ruig.native import cpu_name

REFERENCE_UIQM_1280x720_S = 0.84
SHARED = Path(os.environ.get("RUIG_SHARED", Path(__file__).resolve().parents[2] / "shared"))
PHOTO = SHARED / "data" / "real_underwater" / "berman_shipwreck_input.jpg"


def reference_style_uiqm(rgb: np.ndarray) -> float:
    """UIQM ``funiegan`` of an (H, W, 3) uint8 image, computed as the public Python reference
    computes it (float32 planes, Python-level sort, sum and block loops): the baseline."""
    from scipy import ndimage

    x = rgb.astype(np.float32)
    r, g, b = x[..., 0], x[..., 1], x[..., 2]

    def trimmed_mean(v):
        s = sorted(v)
        k = len(s)
        t_l, t_r = math.ceil(0.1 * k), math.floor(0.1 * k)
        return sum(s[t_l + 1:k - t_r]) / (k - t_l - t_r)  # the reference's off-by-one (§1.1)

    rg, yb = (r - g).flatten(), ((r + g) / 2 - b).flatten()
    mu_rg, mu_yb = trimmed_mean(rg), trimmed_mean(yb)
    spread = np.mean((rg - mu_rg) ** 2) + np.mean((yb - mu_yb) ** 2)
    uicm = -0.0268 * math.sqrt(mu_rg**2 + mu_yb**2) + 0.1586 * math.sqrt(spread)

    def blocks(plane, size=10):
        for u in range(plane.shape[0] // size):
            for v in range(plane.shape[1] // size):
                yield plane[u * size:(u + 1) * size, v * size:(v + 1) * size]

    n_blocks = (x.shape[0] // 10) * (x.shape[1] // 10)
    emes = []
    for c in (r, g, b):
        mag = np.hypot(ndimage.sobel(c, 1), ndimage.sobel(c, 0))
        total = 0.0
        for block in blocks(mag * 255.0 / mag.max() * c):
            mx, mn = np.max(block), np.min(block)
            if mx != 0 and mn != 0:
                total += math.log(mx / mn)
        emes.append(2.0 / n_blocks * total)
    uism = 0.299 * emes[0] + 0.587 * emes[1] + 0.144 * emes[2]
    total = 0.0
    for block in blocks(x):
        mx, mn = float(np.max(block)), float(np.min(block))
        if mx - mn != 0 and mx + mn != 0:
            total += (mx - mn) / (mx + mn) * math.log((mx - mn) / (mx + mn))
    return 0.0282 * uicm + 0.2953 * uism + 3.5753 * (-total / n_blocks)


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


def varied_images(gen: torch.Generator) -> dict[str, torch.Tensor]:
    """1280x720 images that stress different parts of the metrics: photographs (when
    ``shared/data/real_underwater`` is beside the checkout), a smooth one (a photograph or
    noise upscaled 16x: FADE's flat-window path), flat regions (piecewise-constant shapes)
    and uniform noise (every Canny block busy)."""
    out = {}
    folder = PHOTO.parent
    photos = sorted(p for p in folder.glob("*_input.*")) if folder.is_dir() else []
    from ruig.io import read_photo

    for p in photos[:: max(1, len(photos) // 3)][:3]:
        rgb = torch.from_numpy(np.ascontiguousarray(read_photo(p)[0])).permute(2, 0, 1)[None]
        out[p.stem] = F.interpolate(rgb, (720, 1280), mode="bicubic", align_corners=False).clamp(0, 1)
    small = next(iter(out.values()), torch.rand(1, 3, 720, 1280, generator=gen))
    small = F.interpolate(small, (45, 80), mode="area")
    out["smooth (45x80 upscaled)"] = F.interpolate(small, (720, 1280), mode="bicubic", align_corners=False).clamp(0, 1)
    flat = torch.full((1, 3, 720, 1280), 0.45)
    for k in range(12):
        t, l = (int(v) for v in torch.randint(0, 600, (2,), generator=gen))
        flat[..., t : t + 120, l : l + 200] = torch.rand(3, 1, 1, generator=gen)
    out["flat regions"] = flat
    out["uniform noise"] = torch.rand(1, 3, 720, 1280, generator=gen)
    return out


def kernel_build() -> dict:
    k = kernel()
    if k is None:
        return {"built": False}
    from ruig.native import x86_level

    return {"built": True, "library": k.path.name, "level": k.level, "cpu_level": x86_level()}


def main() -> None:
    retain_freed_memory()  # as ruig-evaluate does: large buffers are reused, not page-faulted in again
    gen = torch.Generator().manual_seed(0)
    big, source = test_image(gen)
    t_uiqm, t_uciqe, t_ccf = (seconds(f, big) for f in (uiqm, uciqe, ccf))
    t_torch = {f.__name__: seconds(functools.partial(f, backend="torch"), big, repeat=3) for f in (uiqm, uciqe, ccf)}
    rgb = big[0].mul(255).round().clamp(0, 255).to(torch.uint8).permute(1, 2, 0).numpy()
    t_ref = seconds(reference_style_uiqm, rgb, repeat=3)
    ref_value, ours = reference_style_uiqm(rgb), float(uiqm(big, convention="funiegan"))
    batch = torch.rand(16, 3, 256, 256, generator=gen)
    rates = {f.__name__: round(16 / seconds(f, batch, repeat=1), 2) for f in (uiqm, uciqe, ccf)}
    total = t_uiqm + t_uciqe + t_ccf
    varied = []
    for name, img in varied_images(gen).items():
        times = {f.__name__: seconds(f, img, repeat=3) for f in (uiqm, uciqe, ccf)}
        ref = seconds(reference_style_uiqm, img[0].mul(255).round().clamp(0, 255).to(torch.uint8).permute(1, 2, 0).numpy(),
                      repeat=3)
        varied.append({"image": name, "s": {k: round(v, 4) for k, v in times.items()}, "reference_uiqm_s": round(ref, 4),
                       "all_three_over_reference_uiqm": round(sum(times.values()) / ref, 3)})
    worst = max(varied, key=lambda v: v["all_three_over_reference_uiqm"])
    print(json.dumps({
        "cpu": cpu_name(), "kernel_build": kernel_build(),
        "threads": torch.get_num_threads(), "image": source,
        "s_1280x720": {"uiqm[paper]": round(t_uiqm, 4), "uciqe[matlab]": round(t_uciqe, 4), "ccf[matlab]": round(t_ccf, 4),
                       "all_three": round(total, 4)},
        "native_kernel": kernel() is not None,
        "s_1280x720_torch_code": {k: round(v, 4) for k, v in t_torch.items()} | {"all_three": round(sum(t_torch.values()), 4)},
        "reference_style_uiqm_s": round(t_ref, 4),
        "reference_style_uiqm_value": round(ref_value, 6), "ruig_uiqm_funiegan_value": round(ours, 6),
        "all_three_over_reference_uiqm": round(total / t_ref, 3), "target": 0.1,
        "stated_reference_uiqm_s": REFERENCE_UIQM_1280x720_S,
        "all_three_over_stated_reference": round(total / REFERENCE_UIQM_1280x720_S, 3),
        "images_per_s_256x256_batch16": rates,
        "varied_1280x720": varied,
        "worst_all_three_over_reference_uiqm": {"image": worst["image"], "ratio": worst["all_three_over_reference_uiqm"]},
    }, indent=1))


if __name__ == "__main__":
    main()
