"""``ruig-restore [ckpt_path=CKPT] input=FILE_OR_DIR output=DIR``: restore real photographs
and videos, with the shipped restorer unless ``ckpt_path`` names a checkpoint or
``.safetensors`` weights.

Output names mirror the inputs under ``output``. Existing outputs are kept unless
``overwrite=true`` (so a re-run completes only what is missing); inputs are never
overwritten; unreadable files are reported and skipped, with exit status 1 at the end.
Videos (:mod:`ruig.video`) keep their frame rate, frame count, size, rotation and audio, and
are encoded as H.264 at quality ``crf``; the restorer's transforms are smoothed over
``smooth_s`` seconds so that the colours do not flicker. Every output is written under a
temporary name and renamed when complete.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Optional
from pathlib import Path

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from ruig.cli.app import CONFIG_PATH, exit_if_failed, report_user_errors
from ruig.errors import InputFileError, InvalidParameterError, OutputFileError, RUIGError


@dataclass
class RestoreConfig:
    """The settings of ``ruig-restore`` and their defaults (``conf/restore.yaml`` sets only
    Hydra's own)."""

    ckpt_path: Optional[str] = None  # null: the restorer shipped in the package (ruig/weights/)
    input: str = MISSING             # a photograph, a video or a folder of them
    output: str = MISSING            # folder for the restored files (names mirror the inputs)
    recursive: bool = False          # also the input folder's subfolders
    overwrite: bool = False          # replace existing outputs (inputs are never overwritten)
    tile: int = 512                  # tile size (pixels) for large images; memory is bounded by it
    overlap: int = 64                # blended overlap between tiles
    tiles_per_batch: int = 4
    device: str = "auto"             # auto | cpu | cuda
    train_mode: bool = False         # pix2pix's test-time behaviour (batch statistics, dropout); default eval
    # Videos (mp4, mov, mkv, avi, flv, m4v): H.264 out, same rate, frame count, size, rotation, audio.
    crf: float = 18.0                # x264 quality, 0-51, lower is better (18: visually lossless for most footage)
    preset: str = "veryfast"         # x264 speed preset (ultrafast ... veryslow): slower presets give smaller files
    smooth_s: float = 0.5            # the restorer's transforms averaged over this many seconds (Gaussian sigma; 0: off)
    network_every: int = 4           # the network on every n-th frame (the smoothing fills the rest; 1: every frame)
    cut_threshold: float = 0.15      # scene cut: mean thumbnail change (sRGB, 0-1) above this restarts the smoothing


ConfigStore.instance().store(name="restore_schema", node=RestoreConfig)


def plan(input_path: Path, output_dir: Path, recursive: bool) -> list[tuple[Path, Path]]:
    """(input file, output file) pairs; refuses an output folder that is the input folder."""
    from ruig.io import PHOTO_SUFFIXES
    from ruig.video import VIDEO_SUFFIXES

    if not input_path.exists():
        raise InputFileError(input_path, "no such file or folder")
    if input_path.is_file():
        out = output_dir / input_path.name
        if out.resolve() == input_path.resolve():
            raise InputFileError(output_dir, "output would overwrite the input; choose another output folder")
        return [(input_path, out)]
    if output_dir.resolve() == input_path.resolve():
        raise InputFileError(output_dir, "output folder equals the input folder; choose another one")
    files = input_path.rglob("*") if recursive else input_path.iterdir()
    out_root = output_dir.resolve()
    pairs = []
    for f in sorted(files):
        if not f.is_file() or f.name.startswith("."):
            continue
        if out_root in f.resolve().parents:  # an output folder inside the input folder
            continue
        if f.suffix.lower() in PHOTO_SUFFIXES + VIDEO_SUFFIXES:
            pairs.append((f, output_dir / f.relative_to(input_path)))
    if not pairs:
        raise InputFileError(input_path, "no images or videos found (png, jpg, tif, bmp, webp; mp4, mov, mkv, avi, "
                                         "flv, m4v)")
    return pairs


def check_video_settings(cfg: RestoreConfig) -> None:
    """One-line errors for video settings out of range, before any file is read."""
    if not 0 <= cfg.crf <= 51:
        raise InvalidParameterError(f"crf must be in [0, 51] (x264's quality scale; lower is better), got {cfg.crf}")
    presets = ("ultrafast", "superfast", "veryfast", "faster", "fast", "medium", "slow", "slower", "veryslow")
    if cfg.preset not in presets:
        raise InvalidParameterError(f"preset must be one of {', '.join(presets)}, got {cfg.preset!r}")
    if not cfg.smooth_s >= 0 or cfg.network_every < 1 or not cfg.cut_threshold > 0:
        raise InvalidParameterError("smooth_s must be >= 0, network_every >= 1 and cut_threshold > 0, got "
                                    f"{cfg.smooth_s}, {cfg.network_every}, {cfg.cut_threshold}")


def restore_photo(model, src: Path, dst: Path, cfg: RestoreConfig) -> None:
    """One photograph: the affine restorer's 8-bit kernel for 8-bit photographs on the CPU
    (within one level of the torch path), the torch path otherwise."""
    import numpy as np
    import torch

    from ruig.io import read_photo, write_image, write_photo
    from ruig.lit.inference import restore_tensor

    rgb, bits = read_photo(src)
    if bits == 8 and model.whole_image and not cfg.train_mode and next(model.parameters()).device.type == "cpu":
        write_image(dst, model.net.restore_u8((rgb * 255 + 0.5).astype(np.uint8)))  # 8-bit levels as they are
        return
    image = torch.from_numpy(rgb).permute(2, 0, 1)
    out = restore_tensor(model, image, tile=cfg.tile, overlap=cfg.overlap, tiles_per_batch=cfg.tiles_per_batch,
                         train_mode=cfg.train_mode)
    write_photo(dst, out.permute(1, 2, 0).numpy(), bits=bits)


def restore_video(model, src: Path, dst: Path, cfg: RestoreConfig, progress) -> None:
    """One video, through a temporary file renamed when complete."""
    import numpy as np
    import torch

    from ruig.io import atomic_output
    from ruig.lit.inference import restore_tensor
    from ruig.video import probe, restored_frames, transcode

    info = probe(src)
    if model.whole_image and not cfg.train_mode:
        def transform(frames):
            return restored_frames(model.net, frames, rate=float(info.rate), smooth_s=cfg.smooth_s,
                                   network_every=cfg.network_every, cut_threshold=cfg.cut_threshold)
    else:  # a pixel-predicting network: frame by frame, no smoothing
        def transform(frames):
            for i, rgb in frames:
                x = torch.from_numpy(rgb).permute(2, 0, 1).float() / 255
                y = restore_tensor(model, x, tile=cfg.tile, overlap=cfg.overlap, tiles_per_batch=cfg.tiles_per_batch,
                                   train_mode=cfg.train_mode)
                yield i, (y.permute(1, 2, 0).numpy() * 255 + 0.5).astype(np.uint8)
    task = progress.add_task(src.name, total=info.frames or None, fps="")
    start = time.perf_counter()

    def advance(n: int) -> None:
        if n % 5 == 0 or n == info.frames:
            fps = n / max(1e-9, time.perf_counter() - start)
            progress.update(task, completed=n, fps=f"{fps:.1f} frames/s")

    try:
        with atomic_output(dst, keep_suffix=True) as tmp:  # FFmpeg picks the container from the suffix
            transcode(src, tmp, transform, crf=cfg.crf, preset=cfg.preset, progress=advance, info=info)
    finally:
        progress.remove_task(task)


@report_user_errors("ruig-restore", required=("input", "output"))
def run(cfg: RestoreConfig) -> int:
    import torch
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from ruig.lit.checkpoint import load_restorer
    from ruig.lit.inference import check_tiling
    from ruig.video import VIDEO_SUFFIXES

    if cfg.device not in ("auto", "cpu", "cuda"):
        raise InvalidParameterError(f"device must be auto, cpu or cuda, got {cfg.device!r}")
    if cfg.device == "cuda" and not torch.cuda.is_available():
        raise InvalidParameterError("device=cuda but this PyTorch sees no CUDA device; use device=auto or device=cpu")
    check_video_settings(cfg)
    device = ("cuda" if torch.cuda.is_available() else "cpu") if cfg.device == "auto" else cfg.device
    pairs = plan(Path(cfg.input), Path(cfg.output), cfg.recursive)
    model = load_restorer(cfg.ckpt_path, map_location="cpu").to(device)
    check_tiling(model.downsample_factor, cfg.tile, cfg.overlap, cfg.tiles_per_batch)  # before any image
    failed, done, kept = [], 0, 0
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[fps]}"),
               TimeRemainingColumn())
    with Progress(*columns) as progress:
        task = progress.add_task("restoring", total=len(pairs), fps="")
        for src, dst in pairs:
            progress.advance(task)
            if dst.exists() and not cfg.overwrite:
                kept += 1
                continue
            try:
                if src.suffix.lower() in VIDEO_SUFFIXES:
                    restore_video(model, src, dst, cfg, progress)
                else:
                    restore_photo(model, src, dst, cfg)
            except OutputFileError:
                raise  # a full or read-only disk stops the run (one line, exit status 2)
            except RUIGError as err:
                failed.append(str(err))
                progress.console.print(f"[red]skipped[/red] {err}")
                continue
            done += 1
    print(f"restored {done}, kept {kept} existing, failed {len(failed)} of {len(pairs)} -> {cfg.output}")
    exit_if_failed("ruig-restore", failed, "file(s)")
    return done


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="restore")
def main(cfg: RestoreConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
