"""Property-based fuzzing (Hypothesis) of every place that takes a user's bytes or values.

    python scripts/fuzz.py --minutes 10              # the long run: JSON of examples and failures per target
    python scripts/fuzz.py --minutes 2 --targets photo,http

The property, for every target: success, or a :class:`ruig.errors.RUIGError` whose message
is one line naming the file (or the setting) and the problem; never another exception, never
a file written outside the output folder, never a partial file under a final name, never an
existing output changed, and the input left as it was. Targets:

- ``photo``: photographs of every format read (PNG 8/16-bit, JPEG with EXIF orientation,
  TIFF 8/16-bit, BMP, WebP, grey, RGBA, palette), mutated, or random bytes, under any photo
  suffix, restored as ``ruig-restore`` restores one (:func:`ruig.cli.restore.restore_photo`).
- ``checkpoint``: training checkpoints (``.ckpt``) and exported weights (``.safetensors``),
  mutated, or random bytes, loaded by :func:`ruig.lit.checkpoint.load_restorer` (the loader
  of ``ruig-restore``, ``ruig-evaluate``, ``ruig-export``, ``ruig-app`` and resumed training).
- ``video``: short H.264 MP4, MKV, AVI (MPEG-4) and FLV clips, mutated, or random bytes,
  under any video suffix, restored as ``ruig-restore`` restores one.
- ``rgbd``: an RGB-D folder (8-bit RGB, 16-bit depth PNG, ``intrinsics.csv``) with one file
  mutated, and NYU-layout ``.mat`` (HDF5) files, mutated; read by the training sources.
- ``config``: random values for the settings of ``ruig-optics``, ``ruig-restore``,
  ``ruig-generate``, ``ruig-export``, ``ruig-evaluate`` and ``ruig-app``, and for the physics
  and loss settings of ``ruig-train``, run as the programs run them (Hydra's composition,
  then the program's ``run``): exit status 0, or 2 with one line on stderr.
- ``http``: requests to a running ``ruig-app``: random methods, paths, Host, Origin,
  Content-Length, file-name and model headers, bodies of mutated photographs, and raw
  malformed request bytes. Every request gets an answer that is not a 500, the app keeps
  serving, and nothing is written outside its folder.

Seeds are real files: photographs that scikit-image ships (and, when ``../shared/data`` is
there, photographs of ``real_underwater/`` and a clip of ``real_video/``), a real checkpoint
and weights of a small restorer, clips encoded here. ``make test`` runs each target for a
bounded, seeded number of examples (``tests/test_fuzz.py``); this script runs them for as
long as it is given, with fresh seeds.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import shutil
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("RUIG_SHARED", REPO.parent / "shared"))

PHOTO_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".webp")
VIDEO_SUFFIXES = (".mp4", ".mov", ".mkv", ".avi", ".flv", ".m4v")


class Finding(AssertionError):
    """A broken property: what was wrong, in one line."""


def one_line(err: BaseException, *names: str) -> None:
    """``err`` must be one line and name one of ``names`` (a file or a setting)."""
    msg = str(err).strip()
    if not msg or "\n" in msg:
        raise Finding(f"error is not one line: {msg[:300]!r}")
    if names and not any(n and n in msg for n in names):
        raise Finding(f"error does not name {names[0]!r}: {msg[:300]!r}")


def tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


# ----------------------------------------------------------------------------- seeds
def _seed_picture(size=(48, 32)):
    import numpy as np
    from PIL import Image
    from skimage import data

    return np.asarray(Image.fromarray(data.chelsea()).resize(size, Image.BILINEAR))


def photo_seeds(shared: bool = False) -> list[bytes]:
    """Encoded photographs of every format and layout :func:`ruig.io.read_photo` reads."""
    import numpy as np
    import tifffile
    from PIL import Image

    from ruig.io import png16_bytes

    rgb = _seed_picture()
    im = Image.fromarray(rgb)
    out = []
    for fmt, kw in (("PNG", {}), ("JPEG", {"quality": 90}), ("TIFF", {}), ("BMP", {}), ("WEBP", {"quality": 80})):
        buf = io.BytesIO()
        im.save(buf, fmt, **kw)
        out.append(buf.getvalue())
    exif = Image.Exif()
    exif[0x0112] = 6  # rotated: the EXIF orientation path
    buf = io.BytesIO()
    im.save(buf, "JPEG", exif=exif.tobytes())
    out.append(buf.getvalue())
    for mode in ("L", "RGBA", "P"):
        buf = io.BytesIO()
        im.convert(mode).save(buf, "PNG")
        out.append(buf.getvalue())
    levels = rgb.astype(np.uint16) * 257
    out.append(png16_bytes(levels))
    buf = io.BytesIO()
    tifffile.imwrite(buf, levels, photometric="rgb")
    out.append(buf.getvalue())
    buf = io.BytesIO()
    Image.fromarray(levels[..., 0]).save(buf, "PNG")  # 16-bit grey
    out.append(buf.getvalue())
    if shared and (SHARED / "data" / "real_underwater").is_dir():
        for p in sorted((SHARED / "data" / "real_underwater").glob("*.jpg"))[:6]:
            out.append(p.read_bytes())
    return out


def tiny_restorer_files(folder: Path) -> list[bytes]:
    """A real training checkpoint (the layout RestorerModule's checkpoints have) and exported
    weights of a small restorer."""
    import torch

    from ruig.lit.checkpoint import CHECKPOINT_KIND, save_weights
    from ruig.nn.registry import Restorer, build_network

    spec = {"_target_": "ruig.nn.AffineRestorer", "width": 4, "work_size": 32}
    net = build_network(spec, "net")
    ckpt = {"ruig_kind": CHECKPOINT_KIND, "epoch": 0, "global_step": 1,
            "state_dict": {f"net.{k}": v for k, v in net.state_dict().items()},
            "hyper_parameters": {"net": spec, "losses": {"l1": 1.0}}}
    torch.save(ckpt, folder / "tiny.ckpt")
    save_weights(Restorer(net, spec), folder / "tiny.safetensors")
    save_weights(Restorer(net, spec), folder / "tiny16.safetensors", dtype=torch.float16)
    return [(folder / n).read_bytes() for n in ("tiny.ckpt", "tiny.safetensors", "tiny16.safetensors")]


def video_seeds(folder: Path, shared: bool = False) -> list[bytes]:
    """Short clips in the containers and codecs that cameras and the web write."""
    import av
    import numpy as np

    rgb = _seed_picture((32, 24))
    out = []
    for suffix, codec, fmt in ((".mp4", "libx264", "yuv420p"), (".mkv", "libx264", "yuv420p"),
                               (".avi", "mpeg4", "yuv420p"), (".flv", "flv", "yuv420p")):
        path = folder / f"seed{suffix}"
        with av.open(str(path), "w") as f:
            s = f.add_stream(codec, rate=10)
            s.width, s.height, s.pix_fmt = 32, 24, fmt
            if codec == "libx264":
                s.options = {"preset": "ultrafast"}
            for i in range(4):
                frame = np.roll(rgb, i, axis=1)
                for p in s.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
                    f.mux(p)
            for p in s.encode(None):
                f.mux(p)
        out.append(path.read_bytes())
    clip = SHARED / "data" / "real_video" / "fishclef_reef_green_320x240.flv"
    if shared and clip.is_file():
        out.append(clip.read_bytes()[:200_000])  # its first seconds (a truncated file is a case of its own)
    return out


def rgbd_seeds() -> dict[str, bytes]:
    import numpy as np
    from PIL import Image

    rgb = _seed_picture((40, 30))
    depth = (np.linspace(500, 6000, 40 * 30).reshape(30, 40)).astype(np.uint16)
    buf_rgb, buf_depth = io.BytesIO(), io.BytesIO()
    Image.fromarray(rgb).save(buf_rgb, "PNG")
    Image.fromarray(depth).save(buf_depth, "PNG")
    return {"frame_rgb.png": buf_rgb.getvalue(), "frame_depth_mm.png": buf_depth.getvalue(),
            "intrinsics.csv": b"# prefix,fx,fy,cx,cy\nframe,50.0,50.0,20.0,15.0\n"}


def mat_seed(folder: Path) -> bytes:
    """A NYU Depth v2 layout .mat (MATLAB v7.3 is HDF5): images (N, 3, W, H), depths (N, W, H)."""
    import h5py
    import numpy as np

    rgb = _seed_picture((640, 480))
    path = folder / "nyu.mat"
    with h5py.File(path, "w") as f:  # the labeled set's size, compressed: a seed of a few hundred kB
        f.create_dataset("images", data=rgb.transpose(2, 1, 0)[None].astype(np.uint8), compression="gzip",
                         chunks=(1, 3, 640, 480))
        f.create_dataset("depths", data=np.linspace(0.5, 6, 640 * 480).reshape(1, 640, 480).astype(np.float32),
                         compression="gzip", chunks=(1, 640, 480))
    return path.read_bytes()


# ----------------------------------------------------------------------------- strategies
def mutated(st, seeds: list[bytes], max_random: int = 2048):
    """Bytes: a seed as it is, a seed with a few edits (bit flips, overwritten, inserted or
    deleted runs, truncation; half of them in the first 64 bytes, where the headers are),
    two seeds spliced, or random bytes."""

    @st.composite
    def build(draw):
        kind = draw(st.sampled_from(("seed", "edits", "edits", "edits", "splice", "truncate", "random")))
        if kind == "random":
            return draw(st.binary(max_size=max_random))
        data = bytearray(draw(st.sampled_from(seeds)))
        if kind == "truncate":
            return bytes(data[: draw(st.integers(0, max(0, len(data) - 1)))])
        if kind == "splice":
            other = draw(st.sampled_from(seeds))
            cut = draw(st.integers(0, len(data)))
            return bytes(data[:cut] + other[draw(st.integers(0, len(other))):])
        if kind == "edits":
            for _ in range(draw(st.integers(1, 6))):
                head = draw(st.booleans())
                pos = draw(st.integers(0, max(0, min(len(data), 64 if head else len(data)) - 1)))
                op = draw(st.sampled_from(("flip", "overwrite", "insert", "delete", "int")))
                if op == "flip" and data:
                    data[pos] ^= 1 << draw(st.integers(0, 7))
                elif op == "overwrite":
                    run = draw(st.binary(min_size=1, max_size=8))
                    data[pos:pos + len(run)] = run
                elif op == "insert":
                    data[pos:pos] = draw(st.binary(min_size=1, max_size=16))
                elif op == "delete":
                    del data[pos:pos + draw(st.integers(1, 16))]
                elif op == "int":  # a size or an offset field set to an extreme
                    data[pos:pos + 4] = draw(st.sampled_from((b"\xff\xff\xff\xff", b"\x00\x00\x00\x00",
                                                              b"\x7f\xff\xff\xff", b"\x00\x00\x10\x00")))
        return bytes(data)

    return build()


# ----------------------------------------------------------------------------- targets
@dataclass
class Target:
    name: str
    strategy: Callable  # (st, ctx) -> a Hypothesis strategy
    check: Callable     # (ctx, example) -> None, raising Finding
    bounded_examples: int = 30


class Context:
    """What the targets share in one run: a scratch folder, the shipped restorer, seeds,
    and for ``http`` a running app (started on first use)."""

    def __init__(self, root: Path, shared: bool):
        self.root, self.shared = root, shared
        self._model = self._seeds = self._app = None
        self.n = 0

    def scratch(self) -> Path:
        """A fresh folder for one example; the previous example's is removed (disk use stays flat)."""
        shutil.rmtree(self.root / f"ex{self.n}", ignore_errors=True)
        self.n += 1
        d = self.root / f"ex{self.n}"
        d.mkdir()
        return d

    @property
    def model(self):
        if self._model is None:
            from ruig.lit.checkpoint import load_restorer

            self._model = load_restorer(None)
        return self._model

    @property
    def seeds(self) -> dict:
        if self._seeds is None:
            d = self.root / "seeds"
            d.mkdir(exist_ok=True)
            self._seeds = {"photo": photo_seeds(self.shared), "checkpoint": tiny_restorer_files(d),
                           "video": video_seeds(d, self.shared), "rgbd": rgbd_seeds(), "mat": mat_seed(d)}
        return self._seeds

    def app(self):
        if self._app is None:
            from ruig.cli.webapp import AppConfig, serve

            tempfile.tempdir = str(self.root / "app_tmp")
            Path(tempfile.tempdir).mkdir(exist_ok=True)
            try:
                server, session = serve(AppConfig(port=0, open_browser=False, queue_size=4, disk_quota_mb=64,
                                                  max_upload_mb=4))
            finally:
                tempfile.tempdir = None
            threading.Thread(target=server.serve_forever, daemon=True).start()
            self._app = (server, session)
        return self._app

    def close(self):
        if self._app is not None:
            server, session = self._app
            server.shutdown()
            server.server_close()
            session.close()
            self._app = None


def _restore_config(dst_dir: Path):
    from ruig.cli.restore import RestoreConfig

    return RestoreConfig(input="unused", output=str(dst_dir), preset="ultrafast")


def _check_restore(ctx: Context, example, video: bool) -> None:
    """Restore one input file into a folder that already holds another output; see the module's property."""
    from rich.progress import Progress

    from ruig.cli.restore import restore_photo, restore_video
    from ruig.errors import RUIGError

    data, suffix = example
    work = ctx.scratch()
    (work / "in").mkdir()
    (work / "out").mkdir()
    src, dst = work / "in" / f"upload{suffix}", work / "out" / f"upload{suffix}"
    src.write_bytes(data)
    (work / "out" / "kept.png").write_bytes(b"an earlier output")
    before = tree(work)
    try:
        if video:
            with Progress(transient=True, disable=True) as progress:
                restore_video(ctx.model, src, dst, _restore_config(dst.parent), progress)
        else:
            restore_photo(ctx.model, src, dst, _restore_config(dst.parent))
        ok = True
    except RUIGError as err:
        one_line(err, src.name)
        ok = False
    after = tree(work)
    for name, content in before.items():
        if after.get(name) != content:
            raise Finding(f"{name} changed or went missing")
    extra = set(after) - set(before)
    want = {f"out/{dst.name}"} if ok else set()
    if extra != want:
        raise Finding(f"files left: {sorted(extra)} (expected {sorted(want)})")
    if ok:  # the output under its final name is complete: it reads back
        if video:
            from ruig.video import probe

            probe(dst)
        else:
            from ruig.io import read_photo

            read_photo(dst)


def _photo_strategy(st, ctx):
    return st.tuples(mutated(st, ctx.seeds["photo"]), st.sampled_from(PHOTO_SUFFIXES))


def _video_strategy(st, ctx):
    return st.tuples(mutated(st, ctx.seeds["video"]), st.sampled_from(VIDEO_SUFFIXES))


def _checkpoint_strategy(st, ctx):
    return st.tuples(mutated(st, ctx.seeds["checkpoint"]), st.sampled_from((".ckpt", ".safetensors", ".pt", "")))


def _check_checkpoint(ctx: Context, example) -> None:
    from ruig.errors import RUIGError
    from ruig.lit.checkpoint import load_restorer
    from ruig.nn.registry import Restorer

    data, suffix = example
    work = ctx.scratch()
    path = work / f"model{suffix}"
    path.write_bytes(data)
    try:
        model = load_restorer(path)
    except RUIGError as err:
        one_line(err, path.name)
        return
    if not isinstance(model, Restorer):
        raise Finding(f"load_restorer returned a {type(model).__name__}")
    import torch

    with torch.no_grad():
        out = model(torch.rand(1, 3, 24, 32))
    if out.shape != (1, 3, 24, 32) or not bool(torch.isfinite(out).all()):
        raise Finding(f"a loaded restorer gives {tuple(out.shape)}, finite {bool(torch.isfinite(out).all())}")


def _rgbd_strategy(st, ctx):
    seeds = ctx.seeds["rgbd"]
    folder = st.tuples(st.just("folder"), st.sampled_from(sorted(seeds)), mutated(st, list(seeds.values())))
    mat = st.tuples(st.just("mat"), st.just("nyu.mat"), mutated(st, [ctx.seeds["mat"]]))
    return st.one_of(folder, mat)


def _check_rgbd(ctx: Context, example) -> None:
    import numpy as np

    from ruig.data.sources import NYUDepthV2, RGBDFolder
    from ruig.errors import RUIGError

    kind, name, data = example
    work = ctx.scratch()
    if kind == "folder":
        for n, content in ctx.seeds["rgbd"].items():
            (work / n).write_bytes(data if n == name else content)
        names = (name, str(work))
        reader = lambda: RGBDFolder(work)  # noqa: E731
    else:
        (work / name).write_bytes(data)
        names = (name,)
        reader = lambda: NYUDepthV2(work / name)  # noqa: E731
    before = tree(work)
    try:
        src = reader()
        for i in range(len(src)):
            frame = src[i]
            if frame.rgb.shape[:2] != frame.depth_m.shape[:2] or frame.rgb.ndim != 3 or frame.rgb.shape[2] != 3:
                raise Finding(f"frame {i}: RGB {frame.rgb.shape} and depth {frame.depth_m.shape}")
            if not np.isfinite(frame.depth_m).all() or not (frame.depth_m > 0).all():
                raise Finding(f"frame {i}: depth not finite and positive (min {float(np.min(frame.depth_m))})")
    except RUIGError as err:
        one_line(err, *names)
    if tree(work) != before:
        raise Finding("a reader changed its input files")


#: Settings fuzzed per program: (program, [keys]). Other settings keep a fast, valid value.
CONFIG_KEYS = {
    "optics": ["water_types", "depth_m", "range_m", "camera", "kd_source", "csv_name"],
    "restore": ["tile", "overlap", "tiles_per_batch", "crf", "preset", "smooth_s", "network_every", "cut_threshold",
                "device", "ckpt_path", "recursive", "overwrite", "input"],
    "generate": ["water_types", "depths_m", "camera", "k_veil", "optical_depth", "lamp_share", "noise_shot",
                 "noise_read", "render_backend", "format", "seed", "shard", "source", "source_path"],
    "export": ["opset", "precision", "ckpt_path", "output"],
    "evaluate": ["synthetic.water_types", "real.eval_size", "baselines", "seed",
                 "real.grid_tile", "real.canny"],
    "app": ["port", "host", "max_upload_mb", "queue_size", "workers", "keep_minutes", "disk_quota_mb", "ckpt_path"],
    "train": ["physics", "losses"],
}


def _config_values(st):
    scalar = st.one_of(
        st.integers(-10**12, 10**12), st.sampled_from((0, 1, -1, 2**31, 65536)),
        st.floats(allow_nan=True, allow_infinity=True), st.booleans(), st.none(),
        st.text(alphabet=st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=12),
        st.sampled_from(("all", "ocean", "I", "9C", "X", "", "notes.txt", "in.png", "missing.ckpt", "nikon_d90", "png", "torch", "cpu",
                         "cuda", "ultrafast", "[1,2]", "[]", "null", "${oops}", "a,b", "1e400", "-0.0")))
    return st.one_of(scalar, st.lists(scalar, max_size=3))


def _hydra_value(v) -> str:
    """A value as a command-line override would spell it (strings quoted as Hydra reads them)."""
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return {float("inf"): "inf", float("-inf"): "-inf"}.get(v, "nan" if v != v else repr(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, list):
        return "[" + ",".join(_hydra_value(x) for x in v) + "]"
    return "'" + str(v).replace("\\", "\\\\").replace("'", "\\'") + "'"


def _config_strategy(st, ctx):
    program = st.sampled_from(sorted(CONFIG_KEYS))
    return program.flatmap(lambda p: st.tuples(st.just(p), st.lists(
        st.tuples(st.sampled_from(CONFIG_KEYS[p]), _config_values(st)), min_size=1, max_size=3)))


def _run_program(name: str, overrides: list[str], cwd: Path) -> tuple[int, str]:
    """``ruig-NAME overrides`` as its Hydra app runs it, in this process: (exit status, stderr)."""
    import importlib

    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    module = importlib.import_module(f"ruig.cli.{'webapp' if name == 'app' else name}")
    GlobalHydra.instance().clear()
    with initialize_config_module(config_module="ruig.conf", version_base="1.3"):
        try:
            cfg = compose(name, overrides=overrides)
        except Exception as err:  # noqa: BLE001 - Hydra's own refusal of the override: its one message
            return 1, f"hydra: {str(err).strip().splitlines()[0] if str(err).strip() else err.__class__.__name__}"
    out, errs, code = io.StringIO(), io.StringIO(), 0
    with contextlib.chdir(cwd), contextlib.redirect_stdout(out), contextlib.redirect_stderr(errs):
        try:
            if name == "app":
                _app_once(module, cfg)
            else:
                module.run(cfg)
        except SystemExit as stop:
            code = stop.code if isinstance(stop.code, int) else 1
    return code, errs.getvalue()


def _app_once(module, cfg) -> None:
    """``ruig-app``'s start (every setting checked, the server bound), then its stop."""
    from ruig.cli.app import report_user_errors

    @report_user_errors("ruig-app")
    def start(cfg):
        server, session = module.serve(cfg)
        server.server_close()
        session.close()

    start(cfg)


def _check_config(ctx: Context, example) -> None:
    import numpy as np
    from PIL import Image

    program, pairs = example
    work = ctx.scratch()
    if program == "train":
        return _check_train_config(pairs)
    photo = work / "in.png"
    Image.fromarray(_seed_picture()).save(photo)
    base = {"optics": [f"output_dir={work / 'o'}"],
            "restore": [f"input={photo}", f"output={work / 'o'}"],
            "generate": [f"output_dir={work / 'o'}", "limit=1", "depths_m=[5]", "water_types=[II]", "num_workers=0"],
            "export": [f"ckpt_path={ctx.root / 'seeds' / 'tiny.ckpt'}", f"output={work / 'o' / 'w.safetensors'}"],
            "evaluate": [f"output_dir={work / 'o'}", "synthetic.limit=1", "synthetic.water_types=[II]",
                         "synthetic.depths_m=[5]", "baselines=[]", "ckpt_path=none"],
            "app": ["port=0", "open_browser=false"]}[program]
    (work / "notes.txt").write_text("name:x:0:0:account:/home:/bin/sh\n")
    keys = {k for k, _ in pairs}
    pairs = [(k, _confined(v) if k in PATH_KEYS else v) for k, v in pairs]
    overrides = [o for o in base if o.split("=", 1)[0] not in keys] + [f"{k}={_hydra_value(v)}" for k, v in pairs]
    before = tree(work)
    code, err = _run_program(program, overrides, work)
    after = tree(work)
    changed = [n for n in before if after.get(n) != before[n]]
    outside = [n for n in set(after) - set(before) if not n.startswith("o/") and not n.startswith(_output_names(pairs))]
    if changed or outside:
        raise Finding(f"ruig-{program} {' '.join(overrides)}: changed {changed}, wrote outside its output {outside}")
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    if "Traceback" in err:
        raise Finding(f"ruig-{program} {' '.join(overrides)}: traceback: {err.strip().splitlines()[-1][:200]}")
    if code == 0:
        return
    if code == 1 and len(lines) == 1 and lines[0].startswith("hydra:"):
        return
    if code not in (1, 2) or len(lines) != 1 or not lines[0].startswith(f"ruig-{program}: error: "):
        raise Finding(f"ruig-{program} {' '.join(overrides)}: exit {code}, stderr {err.strip()[:300]!r}")
    del np


#: Settings that name files: fuzzed values stay inside the example's folder (a program
#: writes where its user tells it to; the fuzzer must not tell it to write elsewhere).
PATH_KEYS = ("csv_name", "output", "output_dir", "input", "source_path", "ckpt_path")


def _confined(v):
    if isinstance(v, str) and (v.startswith(("/", "~", "$")) or ".." in v or "\\" in v or ":" in v):
        return "p_" + "".join(c if c.isalnum() or c in "._-" else "_" for c in v)
    return v


def _output_names(pairs) -> tuple[str, ...]:
    """The paths (relative to the example's folder) that the fuzzed settings named as outputs."""
    return tuple(str(v) for k, v in pairs if k in ("output", "output_dir", "csv_name") and isinstance(v, str) and v) or ("\0",)


def _check_train_config(pairs) -> None:
    """ruig-train's physics and loss settings, through the checks that its start runs."""
    from ruig.data.sampling import SamplerConfig
    from ruig.errors import RUIGError
    from ruig.lit.losses import check_losses

    physics = {"depth_m": (1.0, 15.0)}
    losses = {"l1": 1.0}
    keys = ["depth_m", "optical_depth", "exposure_target", "wb_log_sigma", "noise_shot", "lamp_share", "lamp_prob",
            "water_types", "cameras", "k_veil", "min_t_vertical", "medium_sigma"]
    for i, (k, v) in enumerate(pairs):
        if k == "physics":
            physics[keys[i % len(keys)]] = v
        else:
            losses[("l1", "ssim", "colours", "real_colour", "nope")[i % 5]] = v
    for fn, arg, what in ((SamplerConfig.from_mapping, physics, "physics."), (check_losses, losses, "model.losses")):
        try:
            fn(arg)
        except RUIGError as err:
            one_line(err)
            if what not in str(err) and not str(err).startswith(tuple(physics)):
                raise Finding(f"error does not name the setting: {err}")


# ----------------------------------------------------------------------------- http
def _http_strategy(st, ctx):
    methods = st.sampled_from(("GET", "POST", "POST", "POST", "PUT", "DELETE", "HEAD", "OPTIONS", "PATCH"))
    paths = st.one_of(st.sampled_from(("/", "/index.html", "/api/restore", "/api/jobs/x", "/files/a/b", "/files/../..",
                                       "/api/jobs/", "/%2e%2e/etc/passwd", "//", "/files/" + "0" * 32 + "/a.png")),
                      st.text(alphabet=st.characters(min_codepoint=33, max_codepoint=126), max_size=30).map(lambda s: "/" + s))
    hosts = st.sampled_from(("ok", "ok", "ok", "evil.example", "", "localhost", "127.0.0.1:1", "[::1]", None))
    origins = st.sampled_from((None, None, "ok", "http://evil.example", "null", ""))
    lengths = st.sampled_from((None, "ok", "ok", "0", "-1", "abc", "99999999999", "10"))
    names = st.one_of(st.sampled_from(("a.png", "b.jpg", "c.mp4", "../../x.png", ".hidden.png", "a", "", "%00.png",
                                       "x" * 300 + ".png", "a%2Fb.png", "\u00e9.webp")),
                      st.text(max_size=20))
    models = st.sampled_from(("", "", "shipped restorer", "/etc/passwd", "nope", "%ff"))
    body = mutated(st, ctx.seeds["photo"][:4], max_random=512)
    structured = st.tuples(st.just("request"), methods, paths, hosts, origins, lengths, names, models, body)
    raw = st.tuples(st.just("raw"), st.one_of(st.binary(max_size=300), st.sampled_from((
        b"GET / HTTP/1.1\r\n\r\n", b"GET /\r\n\r\n", b"\r\n\r\n", b"POST /api/restore HTTP/1.1\r\nContent-Length: 5\r\n\r\n",
        b"GET / HTTP/9.9\r\nHost: x\r\n\r\n", b"G" * 70000))))
    return st.one_of(structured, structured, raw)


def _check_http(ctx: Context, example) -> None:
    import http.client
    import socket
    from urllib.parse import quote

    server, session = ctx.app()
    port = server.server_address[1]
    own = f"127.0.0.1:{port}"
    jobs_before = set(session.jobs)
    if example[0] == "raw":
        with socket.create_connection(("127.0.0.1", port), timeout=30) as s:
            try:
                s.sendall(example[1])
                s.shutdown(socket.SHUT_WR)
                answer = s.recv(65536)
            except OSError:
                answer = b""
        if answer and not answer.startswith(b"HTTP/"):
            raise Finding(f"raw request answered with {answer[:40]!r}")
        if answer.split(b"\r\n", 1)[0].split(b" ")[1:2] == [b"500"]:
            raise Finding(f"raw request {example[1][:60]!r}: 500")
    else:
        _, method, path, host, origin, length, name, model, body = example
        headers = {}
        if host is not None:
            headers["Host"] = own if host == "ok" else host
        if origin is not None:
            headers["Origin"] = f"http://{own}" if origin == "ok" else origin
        if length is not None:
            headers["Content-Length"] = str(len(body)) if length == "ok" else length
        headers["X-Filename"] = quote(name, safe="")
        headers["X-Model"] = quote(model, safe="%") if model != "%ff" else "%ff"
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
        try:
            conn.putrequest(method, path, skip_host=True, skip_accept_encoding=True)
            for k, v in headers.items():
                conn.putheader(k, v)
            conn.endheaders()
            sent = body[: int(headers["Content-Length"])] if headers.get("Content-Length", "").isdigit() else body
            try:
                conn.send(sent[:1 << 20])
            except OSError:
                pass
            try:
                res = conn.getresponse()
                status, data = res.status, res.read()
            except (http.client.HTTPException, OSError) as err:
                raise Finding(f"{method} {path} {headers}: no answer ({err.__class__.__name__})") from None
        finally:
            conn.close()
        if status >= 500 and status != 501 and status != 503 and status != 507:
            raise Finding(f"{method} {path} {headers}: {status} {data[:200]!r}")
        if status == 202:  # a queued restore: it ends done, or failed with one line naming the file
            job = json.loads(data)["job"]
            end = time.monotonic() + 120
            while time.monotonic() < end:
                state = session.status(job)
                if state is None or state["state"] in ("done", "failed"):
                    break
                time.sleep(0.02)
            if state is None or state["state"] not in ("done", "failed"):
                raise Finding(f"job of {name!r} did not finish")
            if state["state"] == "failed":
                if state["error"].startswith("internal error"):
                    raise Finding(f"upload {name!r}: {state['error'][:200]}")
                one_line(RuntimeError(state["error"]))
    # the app still serves, and holds nothing but its jobs' folders
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
    try:
        conn.request("GET", "/", headers={"Host": own})
        if conn.getresponse().status != 200:
            raise Finding("the app stopped serving its page")
    finally:
        conn.close()
    known = {j.folder.name for j in session.jobs.values()}
    stray = [p.name for p in session.folder.iterdir() if p.name not in known]
    if stray:
        raise Finding(f"the app's folder holds {stray} that no job owns")
    outside = [p.name for p in (ctx.root / "app_tmp").iterdir() if p != session.folder]
    if outside:
        raise Finding(f"written outside the app's folder: {outside}")
    for j in set(session.jobs) - jobs_before:  # keep the run's disk use flat
        with session.lock:
            session._remove(session.jobs[j])


TARGETS = {t.name: t for t in (
    Target("photo", _photo_strategy, lambda c, e: _check_restore(c, e, video=False), 60),
    Target("checkpoint", _checkpoint_strategy, _check_checkpoint, 60),
    Target("video", _video_strategy, lambda c, e: _check_restore(c, e, video=True), 12),
    Target("rgbd", _rgbd_strategy, _check_rgbd, 60),
    Target("config", _config_strategy, _check_config, 30),
    Target("http", _http_strategy, _check_http, 40),
)}


@dataclass
class Outcome:
    examples: int = 0
    failures: list = field(default_factory=list)
    seconds: float = 0.0


def run_target(ctx: Context, target: Target, max_examples: int, seed: int | None, deadline_s: float | None = None,
               outcome: Outcome | None = None) -> Outcome:
    """Run ``target`` for ``max_examples`` examples (or until ``deadline_s`` of the clock);
    a failure found is shrunk by Hypothesis and recorded as one line with its example."""
    from hypothesis import HealthCheck, Phase, given, settings
    from hypothesis import strategies as st

    outcome = outcome or Outcome()
    start = time.monotonic()
    last = [None]  # the example run last: after shrinking, the minimal failing one
    phases = [Phase.explicit, Phase.generate, Phase.shrink] if deadline_s is None else [Phase.generate, Phase.shrink]

    @settings(max_examples=max_examples, deadline=None, database=None, derandomize=seed is None, phases=phases,
              suppress_health_check=list(HealthCheck), report_multiple_bugs=False)
    @given(target.strategy(st, ctx))
    def prop(example):
        if deadline_s is not None and time.monotonic() - start > deadline_s:
            return
        outcome.examples += 1
        last[0] = example
        target.check(ctx, example)

    if seed is not None:
        prop = __import__("hypothesis").seed(seed)(prop)
    try:
        prop()
    except Finding as err:
        outcome.failures.append(f"{target.name}: {err} (example {_short(last[0])})")
    except Exception as err:  # noqa: BLE001 - an exception other than RUIGError escaped: the finding itself
        text = str(err).strip().splitlines()[0][:300] if str(err).strip() else ""
        outcome.failures.append(f"{target.name}: {err.__class__.__name__}: {text} (example {_short(last[0])})")
    outcome.seconds += time.monotonic() - start
    return outcome


def _short(example) -> str:
    """An example for a report line: bytes as their length and first bytes."""
    def one(v):
        return f"<{len(v)} bytes {v[:16]!r}...>" if isinstance(v, (bytes, bytearray)) and len(v) > 24 else repr(v)

    if isinstance(example, tuple):
        return "(" + ", ".join(one(v) for v in example) + ")"
    return one(example)[:300]


def bounded(names=None, root: Path | None = None) -> dict[str, Outcome]:
    """The seeded run of ``make test``: each target for its bounded number of examples."""
    with tempfile.TemporaryDirectory(prefix="ruig-fuzz-", dir=root) as tmp:
        ctx = Context(Path(tmp), shared=False)
        try:
            return {n: run_target(ctx, TARGETS[n], TARGETS[n].bounded_examples, seed=None) for n in (names or TARGETS)}
        finally:
            ctx.close()


#: Examples per round of the long run: the clock is looked at between rounds (and before
#: each example), so a run ends within a round of its time.
ROUND = 40


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=5.0, help="time for all targets together")
    ap.add_argument("--targets", default=",".join(TARGETS), help="comma-separated: " + ", ".join(TARGETS))
    ap.add_argument("--seed", type=int, default=None, help="Hypothesis seed (default: a fresh one each round)")
    args = ap.parse_args(argv)
    names = [n.strip() for n in args.targets.split(",") if n.strip()]
    unknown = [n for n in names if n not in TARGETS]
    if unknown or not names or not args.minutes > 0:
        sys.exit(f"fuzz: error: unknown target {unknown[0]!r} (known: {', '.join(TARGETS)})" if unknown
                 else "fuzz: error: --minutes must be > 0 and --targets name at least one")
    shared = (SHARED / "data").is_dir()
    per_target = args.minutes * 60 / len(names)
    report_to, sys.stdout = sys.stdout, open(os.devnull, "w")  # the programs' own lines (ruig-app's among them) go nowhere
    outcomes = {n: Outcome() for n in names}
    with tempfile.TemporaryDirectory(prefix="ruig-fuzz-") as tmp:
        ctx = Context(Path(tmp), shared=shared)
        try:
            for n in names:
                end = time.monotonic() + per_target
                rnd = 0
                while time.monotonic() < end:  # rounds of a few examples, each with a fresh seed
                    seed = args.seed + rnd if args.seed is not None else int.from_bytes(os.urandom(4), "little")
                    run_target(ctx, TARGETS[n], ROUND, seed=seed, deadline_s=end - time.monotonic(),
                               outcome=outcomes[n])
                    rnd += 1
        finally:
            ctx.close()
    from ruig.native import cpu_name

    report = {"minutes": args.minutes, "seeds_from_shared_data": shared, "cpu": f"{cpu_name()} ({os.cpu_count()} cores)",
              "targets": {n: {"examples": o.examples, "seconds": round(o.seconds, 1),
                              "failures": sorted(set(o.failures))} for n, o in outcomes.items()}}
    report["failures"] = sum(len(v["failures"]) for v in report["targets"].values())
    sys.stdout.close()
    sys.stdout = report_to
    print(json.dumps(report, indent=2))
    return 1 if report["failures"] else 0


if __name__ == "__main__":
    sys.exit(main())
