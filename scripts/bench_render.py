"""Rendering speed, single thread, on 640x480 RGB-D frames; prints JSON.

(a) the training path: resize-286 / random crop 256 / flip, z-depth -> range, sampling and
    rendering with every camera stage on, per sample (as a DataLoader worker does);
(b) full 640x480 frames (8-bit input, as read) with the same stages;
(e) ``render_one`` on float32 [0, 1] frames (physics only, float sRGB in and out);
(f) full frames from float32 input with every stage on;
(c) baseline: the constant-coefficient model most public generators use, plain numpy,
    I = J t + A (1 - t), t = N^r with one N per channel, on the same inputs;
(d) baseline: uint8 -> float32 plus one fused multiply-add (the memory-traffic floor).
Ratios are of images/s measured in this run, interleaved (median of 10 rounds of short
bursts per method). ``render(backend="auto")`` uses the C kernel of ``ruig.render.kernel``
where it was built (``"kernel_level"`` in the output: the x86-64 level of the build this CPU runs); ``--torch`` adds
(a), (b) and (e) with ``backend="torch"``; ``--builds`` adds (b) with the default-target build
(no AVX: what a CPU without AVX runs); ``--lamp`` adds (b) lit by a lamp at the camera
(``Stages(artificial_light=True)``, share 0.6: the torch stages); ``--noise-shared`` adds (b)
with 90 % of the noise shared by the channels (``noise_shared``, on the kernel). The
CPU is named in the output.
Usage: python scripts/bench_render.py [--seconds 3] [--torch] [--builds] [--lamp] [--noise-shared]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from ruig.data import Augment, EmbeddedScenes, RGBDFolder, UnderwaterDataset
from ruig.data.dataset import median_range, worker_init_fn
from ruig import native
from ruig.render import NYU_INTRINSICS, RenderParams, Stages, depth_to_range, kernel, render, render_one

SHARED_RGBD = Path(__file__).resolve().parents[2] / "shared" / "data" / "rgbd"


def burst(fn, seconds: float) -> float:
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        fn()
        n += 1
    return n / (time.perf_counter() - start)


def interleaved_rates(fns: dict, seconds: float, rounds: int = 10) -> dict:
    """Images/s of each function: short bursts in round-robin order, median over rounds, so
    that drift of the machine's speed hits every method alike."""
    for fn in fns.values():
        fn()  # warm-up (tables, caches)
    per_round = {name: [] for name in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            per_round[name].append(burst(fn, seconds / rounds))
    return {name: float(np.median(v)) for name, v in per_round.items()}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--torch", action="store_true", help="also measure backend='torch'")
    ap.add_argument("--builds", action="store_true", help="also measure the baseline build (no AVX)")
    ap.add_argument("--lamp", action="store_true", help="also measure (b) lit by a lamp at the camera (share 0.6)")
    ap.add_argument("--noise-shared", action="store_true", help="also measure (b) with noise_shared 0.9")
    args = ap.parse_args()
    worker_init_fn(0)  # as in a DataLoader worker: one thread, freed memory kept for reuse
    frames = list(RGBDFolder(SHARED_RGBD)) if SHARED_RGBD.is_dir() else [EmbeddedScenes(5)[i] for i in range(1, 5)]
    frames = [f for f in frames if f.rgb.shape[:2] == (480, 640)]
    counter = iter(range(10**9))

    def train_path(backend="auto"):
        ds = UnderwaterDataset(frames, augment=Augment(286, 256, True), stages=Stages(), backend=backend)
        return lambda: ds[next(counter) % 10**6]

    clean = [torch.from_numpy(f.rgb).permute(2, 0, 1)[None] for f in frames]  # 8-bit frames, as read
    as_float = [c[0].float() / 255 for c in clean]
    intr = torch.tensor([NYU_INTRINSICS])
    ranges = [depth_to_range(torch.from_numpy(f.depth_m)[None], intr) for f in frames]
    sampler = UnderwaterDataset(frames).sampler
    params = [sampler.sample(0, 0, i, median_range(r)) for i, r in enumerate(ranges)]

    def full(backend="auto", floats=False, lamp=False, shared=False):
        stages = Stages(artificial_light=lamp)
        def run():
            i = next(counter) % len(frames)
            p = {**params[i], "lamp_share": 0.6} if lamp else params[i]
            p = {**p, "noise_shared": 0.9} if shared else p
            image = as_float[i][None] if floats else clean[i]
            render(image, ranges[i] * p["range_scale"], RenderParams.collate([p]), stages, backend=backend)
        return run

    def one(backend="auto"):
        def run():
            i = next(counter) % len(frames)
            if backend == "auto":
                return render_one(as_float[i], ranges[i], water="III", depth_m=5.0)
            return render(as_float[i][None], ranges[i], RenderParams.plain(["III"], [5.0]), Stages.physics_only(),
                          backend="torch")
        return run

    rgb_u8 = [f.rgb for f in frames]
    r_np = [r[0].numpy() for r in ranges]
    n_per_channel = np.array([0.85, 0.93, 0.96], np.float32)  # constant per-type coefficients
    a_light = np.array([0.1, 0.4, 0.5], np.float32)

    def crude():
        i = next(counter) % len(frames)
        j = rgb_u8[i].astype(np.float32) / 255.0
        t = np.power(n_per_channel, r_np[i][..., None])
        return j * t + a_light * (1.0 - t)

    def floor():
        i = next(counter) % len(frames)
        return rgb_u8[i].astype(np.float32) * np.float32(1 / 255) + np.float32(0.1)

    fns = {"train": train_path(), "full": full(), "render_one": one(), "full_float": full(floats=True),
           "crude": crude, "floor": floor}
    if args.torch:
        fns.update(train_torch=train_path("torch"), full_torch=full("torch"), render_one_torch=one("torch"))
    if args.lamp:  # lamp-lit samples render with the torch stages (the kernel renders daylight)
        fns.update(full_lamp=full(lamp=True))
    if args.noise_shared:
        fns.update(full_shared=full(shared=True))
    portable = None
    if args.builds:
        lib = native.compile_library(native.source_path("ruig.render", kernel.NAME),
                                     Path(tempfile.mkdtemp(prefix="ruig-bench-")) / "baseline.so")
        portable = kernel.load_kernel(lib) if lib is not None else None
        if portable is not None:
            run_full = full()

            def full_portable():
                saved = kernel.kernel
                kernel.kernel = lambda: portable
                try:
                    run_full()
                finally:
                    kernel.kernel = saved

            fns["full_portable"] = full_portable
    rates = interleaved_rates(fns, 4 * args.seconds)
    crude_rate, floor_rate, full_rate = rates["crude"], rates["floor"], rates["full"]
    built = kernel.kernel()
    out = {
        "cpu": native.cpu_name(), "threads": torch.get_num_threads(), "frames": len(frames), "resolution": "640x480",
        "kernel_level": built.level if built is not None else None,  # the x86-64 level of the build loaded
        "a_train_path_img_s": round(rates["train"], 2), "b_full_frame_img_s": round(full_rate, 2),
        "e_render_one_float_img_s": round(rates["render_one"], 2), "f_full_frame_float_img_s": round(rates["full_float"], 2),
        "c_constant_coeff_numpy_img_s": round(crude_rate, 2), "d_memory_floor_img_s": round(floor_rate, 2),
        "a_over_c": round(rates["train"] / crude_rate, 3), "b_over_c": round(full_rate / crude_rate, 3),
        "b_over_d": round(full_rate / floor_rate, 3), "e_over_c": round(rates["render_one"] / crude_rate, 3),
        "e_over_b": round(rates["render_one"] / full_rate, 3), "f_over_b": round(rates["full_float"] / full_rate, 3),
        "targets": {"a_over_c": 1.0, "b_over_c": 2.0, "e_over_c": 1.0, "e_over_b": 1 / 1.5, "f_over_b": 1 / 1.5},
    }
    if args.torch:
        out["torch"] = {k: round(rates[f"{k}_torch"], 2) for k in ("train", "full", "render_one")}
        out["torch"]["kernel_over_torch"] = {k: round(rates[k] / rates[f"{k}_torch"], 2)
                                             for k in ("train", "full", "render_one")}
    if args.lamp:
        out["lamp"] = {"b_full_frame_img_s": round(rates["full_lamp"], 2),
                       "over_daylight": round(rates["full_lamp"] / full_rate, 3)}
    if args.noise_shared:
        out["noise_shared"] = {"b_full_frame_img_s": round(rates["full_shared"], 2),
                               "over_independent": round(rates["full_shared"] / full_rate, 3)}
    if "full_portable" in rates:
        out["baseline_build"] = {"b_full_frame_img_s": round(rates["full_portable"], 2),
                                 "b_over_c": round(rates["full_portable"] / crude_rate, 3)}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
