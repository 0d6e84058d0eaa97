"""``ruig-generate``: export rendered underwater images as files, with a manifest.

Layout under ``output_dir``: ``clean/<name>.png`` once per source frame,
``underwater/<water>/<name>_d<depth>m.<fmt>`` per grid cell, ``manifest.jsonl`` (one line per
rendered image with every parameter). Re-running skips complete outputs (written to a
temporary name, then renamed); bad sources are reported and skipped, and the exit status is
1 if any failed.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Optional

import hydra
from hydra.core.config_store import ConfigStore

from ruig.cli.app import CONFIG_PATH, exit_if_failed, report_user_errors
from ruig.errors import InputFileError, InvalidParameterError, OutputFileError, RUIGError, UnknownNameError


@dataclass
class GenerateConfig:
    """The settings of ``ruig-generate`` and their defaults (``conf/generate.yaml`` sets only
    Hydra's own)."""

    source: str = "embedded"           # embedded | nyu | folder
    source_path: Optional[str] = None  # .mat file (nyu) or folder of pairs (folder)
    splits_path: Optional[str] = None  # NYU splits.mat (official split)
    split: Optional[str] = None        # train | test (NYU with splits_path)
    limit: Optional[int] = 8           # number of source frames (embedded: procedural count; null = all)
    water_types: Any = "all"           # all | ocean | coastal | one type | list
    depths_m: list = field(default_factory=lambda: [1.0, 5.0, 10.0])
    camera: str = "nikon_d90"
    k_veil: float = 1.0
    optical_depth: Optional[float] = None  # e.g. 1.0 scales each scene's range to this median c(550) r; null = unscaled
    lamp_share: float = 0.0            # 0-1: a lamp at the camera gives this share of the light (0: daylight only)
    camera_stages: bool = False        # auto-exposure, white balance, noise and 8-bit output stages
    noise_shot: float = 0.001          # with camera_stages: shot-noise factor (linear units)
    noise_read: float = 0.002          # with camera_stages: read-noise std (linear units)
    render_backend: str = "auto"       # auto | kernel | torch (ruig.render.render)
    format: str = "png"                # png | jpg
    seed: int = 0
    num_workers: int = 2
    shard: Optional[list] = None       # [k, n]: only the frames whose index % n == k (job k of n; README, "On a cluster")
    output_dir: str = "outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}"

ConfigStore.instance().store(name="generate_schema", node=GenerateConfig)


def _open_source(cfg: dict):
    from ruig.data.splits import open_source

    return open_source(cfg["source"], cfg["source_path"], split=cfg["split"], splits_path=cfg["splits_path"],
                       limit=cfg["limit"])


_STATE: dict = {}
#: Manifest rows of the files already in output_dir (their settings), by file: a file is kept
#: only if this run would make it with the same settings, and rendered anew otherwise.
_PREVIOUS: dict = {}

MANIFEST, JOURNAL = "manifest.jsonl", ".manifest.partial.jsonl"


def shard_files(shard: tuple[int, int] | None) -> tuple[str, str]:
    """The manifest and journal names of one shard (``shard=[k, n]``), or of the whole set."""
    if shard is None:
        return MANIFEST, JOURNAL
    k, n = shard
    return f"manifest.shard{k}of{n}.jsonl", f".manifest.shard{k}of{n}.partial.jsonl"


def check_shard(shard) -> tuple[int, int] | None:
    """``shard`` as (k, n) with 0 <= k < n, or a one-line error."""
    if shard is None:
        return None
    pair = list(shard) if isinstance(shard, (list, tuple)) or hasattr(shard, "__len__") else []
    if (len(pair) != 2 or any(isinstance(v, bool) or not isinstance(v, int) for v in pair)
            or not 0 <= pair[0] < pair[1]):
        raise InvalidParameterError(f"shard must be [k, n] with 0 <= k < n (job k of n), got {shard!r}")
    return int(pair[0]), int(pair[1])


def _init_worker(cfg: dict, previous: dict) -> None:
    import signal

    import torch

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the main process's to handle
    torch.set_num_threads(1)
    _STATE["cfg"], _STATE["source"] = cfg, _open_source(cfg)
    _PREVIOUS.clear()
    _PREVIOUS.update(previous)


def _process(index: int) -> dict:
    """Render every grid cell of one source frame; returns manifest rows or an error."""
    cfg, source = _STATE["cfg"], _STATE["source"]
    out = Path(cfg["output_dir"])
    try:
        frame = source[index]
    except RUIGError as err:
        return {"index": index, "error": str(err)}
    try:
        return _render_frame(cfg, out, index, frame)
    except OutputFileError as err:  # a full or read-only disk: every later frame would fail too
        return {"index": index, "fatal": str(err)}


def _render_frame(cfg: dict, out: Path, index: int, frame) -> dict:
    import numpy as np
    import torch

    from ruig.data.sampling import c_at_550
    from ruig.io import write_image
    from ruig.render import RenderParams, Stages, depth_to_range, render

    name = frame.name
    clean_path = out / "clean" / f"{name}.png"
    if not clean_path.exists():
        write_image(clean_path, frame.rgb)
    clean = torch.from_numpy(frame.rgb).permute(2, 0, 1).float().div(255)  # full frame, no crop
    range_m = torch.from_numpy(frame.depth_m)
    if not frame.depth_is_range:
        range_m = depth_to_range(range_m[None], torch.tensor([frame.intrinsics]))[0]
    stages = Stages() if cfg["camera_stages"] else Stages.physics_only()
    lamp = cfg["lamp_share"] > 0.0
    if lamp:
        stages = replace(stages, artificial_light=True)
    rows, done = [], 0
    for water in cfg["water_types"]:
        scale = 1.0 if cfg["optical_depth"] is None else cfg["optical_depth"] / (c_at_550(water) * float(range_m.median()))
        for depth in cfg["depths_m"]:
            path = out / "underwater" / water / f"{name}_d{depth:g}m.{cfg['format']}"
            row = {"file": str(path.relative_to(out)), "clean": str(clean_path.relative_to(out)), "source_index": index,
                   "water": water, "depth_m": float(depth), "camera": cfg["camera"], "k_veil": cfg["k_veil"],
                   "range_scale": scale, "camera_stages": cfg["camera_stages"], "seed": cfg["seed"]}
            if cfg["camera_stages"]:
                row |= {"noise_shot": cfg["noise_shot"], "noise_read": cfg["noise_read"]}
            if lamp:  # daylight rows carry no key, as they did before the lamp existed
                row["lamp_share"] = cfg["lamp_share"]
            if path.exists() and _PREVIOUS.get(row["file"]) == row:  # made with these very settings
                rows.append(row)
                continue
            params = RenderParams.plain([water], [float(depth)], cfg["camera"])
            params.k_veil[:] = cfg["k_veil"]
            if cfg["camera_stages"]:
                params.noise_shot[:], params.noise_read[:] = cfg["noise_shot"], cfg["noise_read"]
            if lamp:
                params.lamp_share = torch.tensor([cfg["lamp_share"]])
            params.noise_seed[:] = int(np.random.SeedSequence([cfg["seed"], index]).generate_state(1)[0])
            img = render(clean[None], (range_m * scale)[None], params, stages, backend=cfg["render_backend"])[0]
            write_image(path, (img.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8))
            rows.append(row)
            done += 1
    return {"index": index, "rows": rows, "rendered": done}


def _share(value) -> float:
    """``lamp_share`` as a float in [0, 1], or a one-line error."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= float(value) <= 1.0:
        raise InvalidParameterError(f"lamp_share must be a number in [0, 1] (the lamp's share of the light), got {value!r}")
    return float(value)


@report_user_errors("ruig-generate", required=("output_dir",))
def run(cfg: GenerateConfig) -> int:
    from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeRemainingColumn

    from ruig.optics.report import parse_water_types
    from ruig.optics.spectra import check_camera
    from ruig.optics.wideband import check_nonnegative
    from ruig.render.pipeline import check_backend

    if cfg.source in ("nyu", "folder") and not cfg.source_path:
        raise InvalidParameterError(f"source={cfg.source} needs source_path (the .mat file or the folder of pairs)")
    if cfg.format not in ("png", "jpg"):
        raise UnknownNameError("format", cfg.format, ("png", "jpg"))
    plain = {
        "source": cfg.source, "source_path": cfg.source_path, "splits_path": cfg.splits_path, "split": cfg.split,
        "limit": cfg.limit, "water_types": list(parse_water_types(cfg.water_types)),
        "depths_m": [float(check_nonnegative("depths_m", d)) for d in cfg.depths_m], "camera": check_camera(cfg.camera),
        "k_veil": float(check_nonnegative("k_veil", cfg.k_veil, "a factor")),
        "optical_depth": None if cfg.optical_depth is None else float(cfg.optical_depth),
        "camera_stages": bool(cfg.camera_stages),
        "lamp_share": _share(cfg.lamp_share),
        "noise_shot": float(check_nonnegative("noise_shot", cfg.noise_shot, "a factor")),
        "noise_read": float(check_nonnegative("noise_read", cfg.noise_read, "linear units")),
        "render_backend": check_backend(cfg.render_backend), "format": cfg.format,
        "seed": int(cfg.seed),
        "output_dir": str(Path(cfg.output_dir).resolve()),
    }
    if not plain["depths_m"]:
        raise InvalidParameterError("depths_m must not be empty")
    if cfg.limit is not None and (isinstance(cfg.limit, bool) or not isinstance(cfg.limit, int) or cfg.limit < 1):
        raise InvalidParameterError(f"limit must be null (all) or an integer >= 1, got {cfg.limit!r}")
    shard = check_shard(cfg.shard)
    n = len(_open_source(plain))
    if cfg.limit is not None:
        n = min(n, int(cfg.limit))
    # A shard renders the frames whose index is k modulo n: shards never overlap, and each
    # writes and resumes its own manifest. A run without shard= over the same folder renders
    # what no shard did and merges the shards' manifests into manifest.jsonl.
    frames = [i for i in range(n) if shard is None or i % shard[1] == shard[0]]
    manifest_name, journal_name = shard_files(shard)
    out = Path(plain["output_dir"])
    out.mkdir(parents=True, exist_ok=True)
    merged = [] if shard is not None else sorted(
        p.name for p in out.glob("*manifest.shard*of*.jsonl") if p.is_file())
    _PREVIOUS.clear()
    _PREVIOUS.update(read_manifest(out, [*merged, manifest_name, journal_name]))
    failures, rendered, rows = [], 0, []
    journal = _Journal(out / journal_name)  # each finished frame's rows at once: a killed run loses none
    ctx = mp.get_context("spawn" if sys.platform == "darwin" else "fork")
    workers = max(1, int(cfg.num_workers))
    columns = (TextColumn("[progress.description]{task.description}"), BarColumn(), TaskProgressColumn(),
               TextColumn("{task.completed}/{task.total} frames"), TextColumn("{task.fields[rate]}"), TimeRemainingColumn())
    with Progress(*columns, transient=False) as progress, ctx.Pool(workers, _init_worker, (plain, dict(_PREVIOUS))) as pool:
        task = progress.add_task("rendering", total=len(frames), rate="")
        start = time.perf_counter()
        try:
            for res in pool.imap_unordered(_process, frames):
                if "fatal" in res:
                    raise RUIGError(res["fatal"])  # the pool stops with the block
                if "error" in res:
                    failures.append(res["error"])
                    progress.console.print(f"[red]skipped[/red] {res['error']}")
                else:
                    rows.extend(res["rows"])
                    rendered += res["rendered"]
                    journal.add(res["rows"])
                elapsed = time.perf_counter() - start
                progress.update(task, advance=1, rate=f"{rendered / max(elapsed, 1e-9):.1f} img/s")
        except KeyboardInterrupt:
            pool.terminate()
            journal.close()
            listed = _write_manifest(out, rows, manifest_name, journal_name)
            print(f"ruig-generate: interrupted: {listed} images listed in {out / manifest_name} "
                  f"({rendered} rendered now); run the same command again to go on", file=sys.stderr)
            sys.exit(130)
    journal.close()
    listed = _write_manifest(out, rows, manifest_name, journal_name)
    for name in merged:  # now listed in manifest.jsonl
        (out / name).unlink(missing_ok=True)
    print(f"{listed} images listed in {out / manifest_name} ({rendered} rendered now, "
          f"{len(rows) - rendered} already there); {len(failures)} source(s) failed")
    exit_if_failed("ruig-generate", failures, "source(s)")
    return rendered


class _Journal:
    """Appends finished frames' rows to the journal; a write error (full disk) is one line."""

    def __init__(self, path: Path):
        self.path = path
        try:
            self.fh = open(path, "a")
        except OSError as err:
            from ruig.io import output_error

            raise output_error(path, err) from None

    def add(self, rows: list[dict]) -> None:
        try:
            self.fh.write("".join(json.dumps(r) + "\n" for r in rows))
            self.fh.flush()
        except OSError as err:
            from ruig.io import output_error

            raise output_error(self.path, err) from None

    def close(self) -> None:
        try:
            self.fh.close()
        except OSError:
            pass


def read_manifest(out: Path, names: list[str] | None = None) -> dict:
    """The rows of ``out``'s manifest and of an interrupted run's journal (or of the files
    ``names``), by file, for the files still on disk (a later row wins). A line that is not a
    JSON row is refused in one line naming the file, except a journal's last line, which a
    kill may have cut short."""
    rows = {}
    for name in names or (MANIFEST, JOURNAL):
        path = out / name
        if not path.is_file():
            continue
        lines = path.read_text().splitlines()
        for n, line in enumerate(lines, 1):
            try:
                row = json.loads(line)
                if not isinstance(row, dict) or not isinstance(row.get("file"), str):
                    raise ValueError("not a manifest row")
            except ValueError:
                if name.endswith(".partial.jsonl") and n == len(lines):
                    continue
                raise InputFileError(path, f"line {n} is not a manifest row; move the file away to start afresh")
            if (out / row["file"]).is_file():
                rows[row["file"]] = row
    return rows


def _write_manifest(out: Path, rows: list[dict], manifest_name: str = MANIFEST, journal_name: str = JOURNAL) -> int:
    """The manifest of every file on disk: this run's rows, and the earlier rows of files this
    run did not plan (another grid's water types or depths), which stay on disk; then the
    journal goes. Returns the number of rows."""
    from ruig.io import write_text_atomic

    mine = {r["file"] for r in rows}
    kept = [r for f, r in _PREVIOUS.items() if f not in mine and (out / f).is_file()]
    every = sorted(rows + kept, key=lambda r: (r["source_index"], r["water"], r["depth_m"], r["file"]))
    write_text_atomic(out / manifest_name, "".join(json.dumps(r) + "\n" for r in every))
    (out / journal_name).unlink(missing_ok=True)
    return len(every)


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="generate")
def main(cfg: GenerateConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
