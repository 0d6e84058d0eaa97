"""Rendering speed, single thread, on 640x480 RGB-D frames; prints JSON.

(a) the training path: resize-286 / random crop 256 / flip, z-depth -> range, sampling and
    rendering with every camera stage on, per sample (as a DataLoader worker does);
(b) full 640x480 frames with the same stages;
(c) baseline: the constant-coefficient model most public generators use, plain numpy,
    I = J t + A (1 - t), t = N^r with one N per channel, on the same inputs;
(d) baseline: uint8 -> float32 plus one fused multiply-add (the memory-traffic floor).
Ratios are of images/s measured in this run, interleaved (median of 10 rounds of short
bursts per method). ``--compiled`` adds (a) and (b) with the per-pixel render through
torch.compile (``compiled=True``) and reports the seconds its first calls spent compiling.
The default path uses the fused C kernel of ``ruig.render.native`` where it builds
(``"native_kernel"`` in the output says whether it did, ``"kernel_loops"`` which loops);
``RUIG_NATIVE=0`` measures the torch code. ``--builds`` adds (b) with the kernel's other
builds, as machines without AVX-512 get them: the portable loops, and the AVX2 loops on x86.
Usage: python scripts/bench_render.py [--seconds 3] [--compiled] [--builds]
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from ruig.data import Augment, EmbeddedScenes, RGBDFolder, UnderwaterDataset
from ruig.data.dataset import median_range, worker_init_fn
from ruig.render import NYU_INTRINSICS, RenderParams, Stages, depth_to_range, native, render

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
    ap.add_argument("--compiled", action="store_true", help="also measure compiled=True")
    ap.add_argument("--builds", action="store_true", help="also measure the kernel's portable and AVX2 builds")
    args = ap.parse_args()
    worker_init_fn(0)  # as in a DataLoader worker: one thread, freed memory kept for reuse
    frames = list(RGBDFolder(SHARED_RGBD)) if SHARED_RGBD.is_dir() else [EmbeddedScenes(5)[i] for i in range(1, 5)]
    frames = [f for f in frames if f.rgb.shape[:2] == (480, 640)]
    ds = UnderwaterDataset(frames, augment=Augment(286, 256, True), stages=Stages())
    counter = iter(range(10**9))

    def train_path():
        ds[next(counter) % 10**6]

    clean = [torch.from_numpy(f.rgb).permute(2, 0, 1)[None] for f in frames]  # 8-bit frames, as read
    intr = torch.tensor([NYU_INTRINSICS])
    ranges = [depth_to_range(torch.from_numpy(f.depth_m)[None], intr) for f in frames]
    params = [ds.sampler.sample(0, 0, i, median_range(r)) for i, r in enumerate(ranges)]

    def full():
        i = next(counter) % len(frames)
        p = params[i]
        render(clean[i], ranges[i] * p["range_scale"], RenderParams.collate([p]), Stages())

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

    fns = {"train": train_path, "full": full, "crude": crude, "floor": floor}
    compile_s = {}
    if args.compiled:
        ds_c = UnderwaterDataset(frames, augment=Augment(286, 256, True), stages=Stages(), compiled=True)

        def train_compiled():
            ds_c[next(counter) % 10**6]

        def full_compiled():
            i = next(counter) % len(frames)
            p = params[i]
            render(clean[i], ranges[i] * p["range_scale"], RenderParams.collate([p]), Stages(), compiled=True)

        for name, fn in (("train", train_compiled), ("full", full_compiled)):
            start = time.perf_counter()
            fn()
            compile_s[name] = round(time.perf_counter() - start, 1)
        fns.update(train_compiled=train_compiled, full_compiled=full_compiled)
    other_builds = {}
    if args.builds:
        base = native.flag_sets()[-1]
        flag_sets = {"portable": base}
        if platform.machine().lower() in ("x86_64", "amd64"):
            flag_sets["avx2"] = base + ("-mavx2", "-mfma")
        build_dir = Path(tempfile.mkdtemp(prefix="ruig-bench-"))
        for name, flags in flag_sets.items():
            kern = native.load_kernel(build_dir, flags=[flags])
            if kern is None:
                continue
            other_builds[name] = kern.loops

            def full_with(kern=kern):
                saved = native.kernel
                native.kernel = lambda: kern
                try:
                    full()
                finally:
                    native.kernel = saved

            fns[f"full_{name}"] = full_with
    rates = interleaved_rates(fns, 4 * args.seconds)
    train, full_rate, crude_rate, floor_rate = rates["train"], rates["full"], rates["crude"], rates["floor"]

    out = {
        "threads": torch.get_num_threads(), "frames": len(frames), "resolution": "640x480",
        "native_kernel": native.kernel() is not None,
        "kernel_loops": native.kernel().loops if native.kernel() is not None else None,
        "a_train_path_img_s": round(train, 2), "b_full_frame_img_s": round(full_rate, 2),
        "c_constant_coeff_numpy_img_s": round(crude_rate, 2), "d_memory_floor_img_s": round(floor_rate, 2),
        "a_over_c": round(train / crude_rate, 3), "b_over_c": round(full_rate / crude_rate, 3),
        "b_over_d": round(full_rate / floor_rate, 3),
        "targets": {"a_over_c": 1.0, "b_over_c": 1.0, "b_over_d": 0.2},
    }
    if args.compiled:
        tc, fc = rates["train_compiled"], rates["full_compiled"]
        out["compiled"] = {"a_train_path_img_s": round(tc, 2), "b_full_frame_img_s": round(fc, 2),
                           "a_over_c": round(tc / crude_rate, 3), "b_over_c": round(fc / crude_rate, 3),
                           "b_over_d": round(fc / floor_rate, 3), "first_call_s": compile_s}
    if other_builds:
        out["other_builds"] = {name: {"loops": loops, "b_full_frame_img_s": round(rates[f"full_{name}"], 2),
                                      "b_over_c": round(rates[f"full_{name}"] / crude_rate, 3),
                                      "b_over_d": round(rates[f"full_{name}"] / floor_rate, 3)}
                               for name, loops in other_builds.items()}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
