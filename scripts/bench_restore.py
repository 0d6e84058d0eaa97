"""How long a user waits for a restored photograph or video: the shipped restorer (or a given
checkpoint) against baselines measured in the same run, as JSON.

    python scripts/bench_restore.py [--ckpt PATH] [--sizes 1280x720,1920x1080] [--repeat 5]
                                    [--video-sizes 1280x720,1920x1080] [--frames 90]
                                    [--every 1,2,3,4]

Photographs: the torch path (``restore_tensor``: the network at its working size, the
upsampled colour transforms applied at full resolution in torch) and the 8-bit path that
ruig-restore takes for 8-bit photographs (``AffineRestorer.restore_u8``: the same network, the
transforms applied by the C kernel), each against gray world; median of ``--repeat`` runs
after a warm-up.

Videos: an H.264 clip of ``--frames`` frames at 30 frames/s (a pan over the embedded
Motorcycle photograph, upscaled), made first and not timed. Then, each timed once, end to
end: ``transcode`` with no restoring (decoding and encoding only, the baseline), and
ruig-restore's video path (decode, network, smoothing, kernel, encode) with the network on
every frame and on every n-th frame (``--every``). ``restore_over_codec``: the time that restoring adds,
over the baseline's time.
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
from ruig.nn.affine_kernel import kernel  # noqa: E402


def median_time(fn, repeat: int) -> float:
    fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def make_clip(path: Path, w: int, h: int, frames: int, rate: int = 30) -> Path:
    """A pan over the embedded Motorcycle photograph, upscaled to 1.25x the frame, H.264."""
    import av
    import torch.nn.functional as F

    from ruig.data.embedded import motorcycle

    rgb = torch.from_numpy(motorcycle().rgb).permute(2, 0, 1)[None].float()
    big = F.interpolate(rgb, size=(int(h * 1.25), int(w * 1.25)), mode="bilinear", align_corners=False)
    big = big.clamp(0, 255).to(torch.uint8)[0].permute(1, 2, 0).numpy()
    with av.open(str(path), "w") as out:
        stream = out.add_stream("libx264", rate=rate)
        stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
        stream.options = {"crf": "18", "preset": "veryfast"}
        for i in range(frames):
            t = i / max(1, frames - 1)
            x0, y0 = int(t * (big.shape[1] - w)), int(t * (big.shape[0] - h) / 2)
            frame = av.VideoFrame.from_ndarray(big[y0 : y0 + h, x0 : x0 + w].copy(), format="rgb24")
            for p in stream.encode(frame):
                out.mux(p)
        for p in stream.encode(None):
            out.mux(p)
    return path


def bench_video(model, sizes: str, frames: int, everies: list[int]) -> dict:
    import tempfile

    from ruig.video import restored_frames, transcode

    net = model.net
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for size in sizes.split(","):
            w, h = (int(v) for v in size.split("x"))
            clip = make_clip(Path(tmp) / f"clip_{size}.mp4", w, h, frames)
            copy = transcode(clip, Path(tmp) / "copy.mp4")
            row = {"frames": frames, "decode_encode_fps": round(copy.fps, 1)}
            for every in everies:
                res = transcode(clip, Path(tmp) / "out.mp4",
                                lambda f, e=every: restored_frames(net, f, rate=30.0, network_every=e))
                row[f"restore_fps_network_every_{every}"] = round(res.fps, 1)
                row[f"restore_over_codec_network_every_{every}"] = round((res.seconds - copy.seconds) / copy.seconds, 2)
            out[size] = row
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ckpt", default=None, help="checkpoint or .safetensors (default: the shipped restorer)")
    ap.add_argument("--sizes", default="1280x720,640x480,1920x1080")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--video-sizes", default="1280x720,1920x1080", help="empty: no video timing")
    ap.add_argument("--frames", type=int, default=90)
    ap.add_argument("--every", type=lambda v: [int(x) for x in v.split(",")], default=[1, 2, 3, 4],
                    help="network_every values timed on video")
    args = ap.parse_args()
    model = load_restorer(args.ckpt)
    out = {"cpu": cpu_name(), "threads": torch.get_num_threads(), "model": args.ckpt or "shipped",
           "kernel": kernel().path.name if kernel() is not None else None, "sizes": {}}
    for size in args.sizes.split(","):
        w, h = (int(v) for v in size.split("x"))
        x = torch.rand(3, h, w, generator=torch.Generator().manual_seed(0))
        t_model = median_time(lambda: restore_tensor(model, x), args.repeat)
        t_gray = median_time(lambda: gray_world(x[None]), args.repeat)
        row = {"model_s": round(t_model, 4), "gray_world_s": round(t_gray, 4),
               "model_over_gray_world": round(t_model / t_gray, 2)}
        if model.whole_image:
            u8 = (x.permute(1, 2, 0).numpy() * 255 + 0.5).astype("uint8")
            t_fast = median_time(lambda: model.net.restore_u8(u8), args.repeat)
            row.update({"fast_8bit_s": round(t_fast, 4), "fast_over_torch": round(t_fast / t_model, 3)})
        out["sizes"][size] = row
    if args.video_sizes and model.whole_image:
        out["video"] = bench_video(model, args.video_sizes, args.frames, args.every)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
