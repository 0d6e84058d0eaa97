"""Temporal stability of video restoration, as JSON: does the restored colour flicker?

    python scripts/video_stability.py [--ckpt PATH] [--frames 90] [--max-frames 150] [--out DIR]
                                    [--every 2,3,4]

1. A synthetic clip with ground truth, rendered by RUIG: a camera panning across the embedded
   Motorcycle RGB-D scene in Jerlov type II water, its vertical depth drifting from 4 to 6 m,
   with auto-exposure, sensor noise (a new draw every frame) and 8-bit quantisation. Per
   frame, PSNR against the clean frame; and the flicker: the mean frame-to-frame change of
   the frame's mean colour (8-bit levels, averaged over R, G, B), over the clean clip's.
2. The real clips of ``RUIG_SHARED/data/real_video`` (when present; no reference): the
   output's flicker over the input's; and the same for the relative flicker (each change over
   the frames' mean colour), which a constant gain does not change: a restorer that brightens
   a dark clip multiplies the scene's own changes in levels, not its relative ones.

Each for the restorer with each frame's own transforms (``smooth_s=0``), with the default
smoothing (``smooth_s=0.5``), and with one transform for the whole clip (the mean of all
frames': no flicker of its own, so its flicker is what the restored clip's brighter, more
contrasted colours make of the scene's own changes, the floor for any smoothing). ``--out``: the middle frame of each real clip, input
beside restored, as PNG, to look at.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ruig.lit import load_restorer  # noqa: E402
from ruig.native import cpu_name  # noqa: E402
from ruig.video import decoded_frames, probe, restored_frames  # noqa: E402

#: smooth_s values; 1e4 s: one transform for the whole clip (the mean of every frame's).
SMOOTHING = (0.0, 0.5, 1e4)
NAMES = {0.0: "per_frame", 0.5: "smooth_0.5s", 1e4: "one_transform"}


def flicker(frames: list[np.ndarray]) -> float:
    """Mean over consecutive frames of |change of the frame's mean colour| (levels, mean of R, G, B)."""
    means = np.array([f.reshape(-1, 3).mean(0) for f in frames])
    return float(np.abs(np.diff(means, axis=0)).mean())


def relative_flicker(frames: list[np.ndarray]) -> float:
    """:func:`flicker` with each change over the mean colour of its two frames (mean of R, G,
    B): a constant gain on the whole clip (a brighter restored clip) leaves it unchanged,
    where :func:`flicker` grows with the gain."""
    means = np.array([f.reshape(-1, 3).mean(0) for f in frames])
    return float((np.abs(np.diff(means, axis=0)) / np.maximum(0.5 * (means[1:] + means[:-1]), 1.0)).mean())


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float(10 * np.log10(255.0**2 / max(mse, 1e-12)))


def synthetic_clip(n: int, rate: float) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(underwater frames, clean frames): a pan across the rendered Motorcycle scene."""
    from ruig.data.dataset import Augment, prepare_clean
    from ruig.data.embedded import motorcycle
    from ruig.data.sampling import c_at_550
    from ruig.render import RenderParams, Stages, render

    levels, range_m = prepare_clean(motorcycle(), Augment(None, 480, False), None)
    scale = 0.5 / (c_at_550("II") * float(range_m.median()))  # median optical depth 0.5 at 550 nm
    h, w = levels.shape[-2:]
    ch, cw = int(h * 0.75) // 2 * 2, int(w * 0.6) // 2 * 2
    clean = levels.permute(1, 2, 0).numpy()
    under, ref = [], []
    for i in range(n):
        t = i / max(1, n - 1)
        params = RenderParams.plain(["II"], [4.0 + 2.0 * t])
        params.noise_shot, params.noise_read = torch.tensor([2e-3]), torch.tensor([2e-3])
        params.noise_seed = torch.tensor([1000 + i])
        img = render(levels[None], (range_m * scale)[None], params, Stages(white_balance=False))[0]
        img8 = (img.permute(1, 2, 0).numpy() * 255 + 0.5).astype(np.uint8)
        y0, x0 = int(t * (h - ch) / 3), int(t * (w - cw))
        under.append(np.ascontiguousarray(img8[y0 : y0 + ch, x0 : x0 + cw]))
        ref.append(np.ascontiguousarray(clean[y0 : y0 + ch, x0 : x0 + cw]))
    return under, ref


def restore(net, frames: list[np.ndarray], rate: float, smooth_s: float, every: int = 1) -> list[np.ndarray]:
    return [f for _, f in restored_frames(net, iter(enumerate(frames)), rate=rate, smooth_s=smooth_s,
                                          network_every=every)]


def read_clip(path: Path, max_frames: int) -> tuple[list[np.ndarray], float]:
    rate = float(probe(path).rate)
    frames = []
    for rgb in decoded_frames(path):
        frames.append(rgb)
        if len(frames) >= max_frames:
            break
    return frames, rate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ckpt", default=None)
    ap.add_argument("--frames", type=int, default=90, help="frames of the synthetic clip (30 frames/s)")
    ap.add_argument("--max-frames", type=int, default=150, help="frames read from each real clip")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--every", type=lambda v: [int(x) for x in v.split(",")], default=[2, 3, 4],
                    help="network_every values to compare with the network on every frame (smooth_s=0.5)")
    args = ap.parse_args()
    net = load_restorer(args.ckpt).net
    report = {"cpu": cpu_name(), "model": args.ckpt or "shipped", "synthetic": {}, "real": {}}

    under, ref = synthetic_clip(args.frames, 30.0)
    clean_flicker = flicker(ref)
    syn = {"frames": len(ref), "size": f"{ref[0].shape[1]}x{ref[0].shape[0]}",
           "input": {"psnr_mean": round(float(np.mean([psnr(u, r) for u, r in zip(under, ref)])), 2),
                     "flicker_over_clean": round(flicker(under) / clean_flicker, 2)},
           "clean_flicker_levels": round(clean_flicker, 3)}
    outputs = {s: restore(net, under, 30.0, s) for s in SMOOTHING}
    for s, out in outputs.items():
        scores = [psnr(o, r) for o, r in zip(out, ref)]
        syn[NAMES[s]] = {"psnr_mean": round(float(np.mean(scores)), 2), "psnr_min": round(min(scores), 2),
                                  "flicker_over_clean": round(flicker(out) / clean_flicker, 2)}
    smoothed = outputs[0.5]
    for every in args.every:  # the network on every n-th frame only, the smoothing filling the rest
        sparse = restore(net, under, 30.0, 0.5, every=every)
        syn[f"smooth_0.5s_network_every_{every}"] = {
            "psnr_mean": round(float(np.mean([psnr(o, r) for o, r in zip(sparse, ref)])), 2),
            "flicker_over_clean": round(flicker(sparse) / clean_flicker, 2),
            "psnr_against_every_frame": round(float(np.mean([psnr(a, b) for a, b in zip(sparse, smoothed)])), 2)}
    report["synthetic"] = syn

    folder = Path(os.environ.get("RUIG_SHARED", Path(__file__).resolve().parents[2] / "shared")) / "data" / "real_video"
    for path in sorted(folder.glob("*")) if folder.is_dir() else []:
        if path.suffix.lower() not in (".mp4", ".flv", ".mov", ".mkv", ".avi"):
            continue
        frames, rate = read_clip(path, args.max_frames)
        row = {"frames": len(frames), "input_flicker_levels": round(flicker(frames), 3)}
        for s in SMOOTHING:
            out = restore(net, frames, rate, s)
            row[f"{NAMES[s]}_over_input"] = round(flicker(out) / flicker(frames), 2)
            row[f"{NAMES[s]}_relative_over_input"] = round(relative_flicker(out) / relative_flicker(frames), 2)
            for every in args.every if s == 0.5 else ():
                sparse = restore(net, frames, rate, s, every=every)
                row[f"smooth_0.5s_network_every_{every}_over_input"] = round(flicker(sparse) / flicker(frames), 2)
                row[f"smooth_0.5s_network_every_{every}_relative_over_input"] = round(
                    relative_flicker(sparse) / relative_flicker(frames), 2)
                row[f"network_every_{every}_psnr_against_every_frame"] = round(
                    float(np.mean([psnr(a, b) for a, b in zip(sparse, out)])), 2)
            if args.out is not None and s == 0.5:
                from ruig.io import write_image

                mid = len(frames) // 2
                write_image(args.out / f"{path.stem}.png", np.concatenate([frames[mid], out[mid]], 1))
        report["real"][path.name] = row
    print(json.dumps(report))


if __name__ == "__main__":
    main()
