"""``ruig-restore [ckpt_path=CKPT] input=FILE_OR_DIR output=DIR``: restore real photographs,
with the shipped restorer unless ``ckpt_path`` names a checkpoint or ``.safetensors`` weights.

Output names mirror the inputs under ``output``. Existing outputs are kept unless
``overwrite=true`` (so a re-run completes only what is missing); inputs are never
overwritten; unreadable files are reported and skipped, with exit status 1 at the end.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional
from pathlib import Path

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from ruig.cli.app import CONFIG_PATH, exit_if_failed, report_user_errors
from ruig.errors import InputFileError, InvalidParameterError, RUIGError


@dataclass
class RestoreConfig:
    ckpt_path: Optional[str] = None
    input: str = MISSING
    output: str = MISSING
    recursive: bool = False
    overwrite: bool = False
    tile: int = 512
    overlap: int = 64
    tiles_per_batch: int = 4
    device: str = "auto"
    train_mode: bool = False


ConfigStore.instance().store(name="restore_schema", node=RestoreConfig)


def plan(input_path: Path, output_dir: Path, recursive: bool) -> list[tuple[Path, Path]]:
    """(input file, output file) pairs; refuses an output folder that is the input folder."""
    from ruig.io import PHOTO_SUFFIXES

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
        if f.suffix.lower() in PHOTO_SUFFIXES:
            pairs.append((f, output_dir / f.relative_to(input_path)))
    if not pairs:
        raise InputFileError(input_path, "no images found (png, jpg, tif, bmp, webp)")
    return pairs


@report_user_errors("ruig-restore", required=("input", "output"))
def run(cfg: RestoreConfig) -> int:
    import torch
    from rich.progress import Progress

    from ruig.io import read_photo, write_photo
    from ruig.lit.checkpoint import load_restorer
    from ruig.lit.inference import check_tiling, restore_tensor

    if cfg.device not in ("auto", "cpu", "cuda"):
        raise InvalidParameterError(f"device must be auto, cpu or cuda, got {cfg.device!r}")
    if cfg.device == "cuda" and not torch.cuda.is_available():
        raise InvalidParameterError("device=cuda but this PyTorch sees no CUDA device; use device=auto or device=cpu")
    device = ("cuda" if torch.cuda.is_available() else "cpu") if cfg.device == "auto" else cfg.device
    pairs = plan(Path(cfg.input), Path(cfg.output), cfg.recursive)
    model = load_restorer(cfg.ckpt_path, map_location="cpu").to(device)
    check_tiling(model.downsample_factor, cfg.tile, cfg.overlap, cfg.tiles_per_batch)  # before any image
    failed, done, kept = [], 0, 0
    with Progress() as progress:
        task = progress.add_task("restoring", total=len(pairs))
        for src, dst in pairs:
            progress.advance(task)
            if dst.exists() and not cfg.overwrite:
                kept += 1
                continue
            try:
                rgb, bits = read_photo(src)
            except RUIGError as err:
                failed.append(str(err))
                progress.console.print(f"[red]skipped[/red] {err}")
                continue
            image = torch.from_numpy(rgb).permute(2, 0, 1)
            out = restore_tensor(model, image, tile=cfg.tile, overlap=cfg.overlap, tiles_per_batch=cfg.tiles_per_batch,
                                 train_mode=cfg.train_mode)
            write_photo(dst, out.permute(1, 2, 0).numpy(), bits=bits)
            done += 1
    print(f"restored {done}, kept {kept} existing, failed {len(failed)} of {len(pairs)} -> {cfg.output}")
    exit_if_failed("ruig-restore", failed, "file(s)")
    return done


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="restore")
def main(cfg: RestoreConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
