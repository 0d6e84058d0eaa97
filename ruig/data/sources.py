"""Sources of clean in-air RGB-D: NYU Depth v2 (.mat), a folder of pairs, embedded scenes.

Every source is a sequence of :class:`RGBD` records: an sRGB uint8 image (H, W, 3), a
hole-filled metric depth map (H, W) float32, and the pinhole intrinsics of that image.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from ruig.data.depth import clean_depth
from ruig.errors import InputFileError, InvalidParameterError
from ruig.io import read_photo
from ruig.render.functional import NYU_INTRINSICS

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


@dataclass
class RGBD:
    """One clean RGB-D frame. ``depth_is_range``: depth already measured along the rays."""

    rgb: np.ndarray  # (H, W, 3) uint8 sRGB
    depth_m: np.ndarray  # (H, W) float32 metres, no holes
    intrinsics: tuple[float, float, float, float]  # fx, fy, cx, cy (pixels)
    name: str
    depth_is_range: bool = False
    #: Where the frame shows open water, (H, W) float32 in [0, 1] (underwater photographs:
    #: SUIM's mask where one is given, else :func:`ruig.data.photos.open_water_mask`); None
    #: for frames without open water (in-air photographs, RGB-D rooms).
    water: np.ndarray | None = None


def read_rgb(path: Path) -> np.ndarray:
    """Read any image as (H, W, 3) uint8 sRGB (:func:`ruig.io.read_photo` rounded to 8 bits:
    EXIF orientation applied; grey, RGBA, palette and 16-bit converted). Unreadable files
    raise :class:`InputFileError`."""
    rgb, _ = read_photo(path)
    return (rgb * 255.0 + 0.5).astype(np.uint8)


def read_depth(path: Path) -> np.ndarray:
    """Depth in metres from a 16-bit PNG in millimetres (0 = invalid) or a .npy in metres."""
    path = Path(path)
    if path.suffix.lower() == ".npy":
        try:
            arr = np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError) as err:
            raise InputFileError(path, f"not a readable .npy depth map ({err})") from None
        if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
            raise InputFileError(path, f"depth .npy must hold real numbers (metres), got dtype {arr.dtype}")
        if arr.ndim == 3 and 1 in (arr.shape[0], arr.shape[-1]):  # (1, H, W) or (H, W, 1): one channel
            arr = arr.reshape(arr.shape[1:] if arr.shape[0] == 1 else arr.shape[:-1])
        return clean_depth(arr.astype(np.float32), path)
    try:
        with Image.open(path) as im:
            if im.mode not in ("I;16", "I;16B", "I;16L", "I"):
                raise InputFileError(path, f"depth PNG must be 16-bit millimetres, got mode {im.mode}")
            mm = np.asarray(im, dtype=np.float32)
    except (UnidentifiedImageError, OSError, SyntaxError) as err:
        raise InputFileError(path, f"not a readable depth image ({err})") from None
    return clean_depth(mm / 1000.0, path)


def _check_sizes(rgb: np.ndarray, depth: np.ndarray, rgb_name: object, depth_name: object) -> None:
    if rgb.shape[:2] != depth.shape:
        raise InputFileError(
            rgb_name, f"size {rgb.shape[1]}x{rgb.shape[0]} differs from depth {depth_name} "
                      f"({depth.shape[1]}x{depth.shape[0]})")


def scale_intrinsics(intrinsics: Sequence[float], from_hw: tuple[int, int], to_hw: tuple[int, int]):
    """Intrinsics (fx, fy, cx, cy) of an image resized from ``from_hw`` to ``to_hw``."""
    sy, sx = to_hw[0] / from_hw[0], to_hw[1] / from_hw[1]
    fx, fy, cx, cy = intrinsics
    # Pixel centres: x' + 0.5 = (x + 0.5) * s
    return (fx * sx, fy * sy, (cx + 0.5) * sx - 0.5, (cy + 0.5) * sy - 0.5)


class RGBDFolder(Sequence):
    """RGB (png/jpg) + depth pairs in a folder, matched by file stem.

    ``X.jpg`` / ``X_rgb.png`` pairs with ``X_depth.png`` / ``X_depth_mm.png`` (16-bit mm) or
    ``X_depth.npy`` / ``X.npy`` (metres). An unpaired file is an error naming it; so is a
    size mismatch (naming both files).

    Frames from other cameras get their own intrinsics by file-name prefix (the longest
    prefix of the RGB file's stem wins): from ``by_prefix`` (``{prefix: (fx, fy, cx, cy)}``)
    and from an ``intrinsics.csv`` in the folder, lines ``prefix,fx,fy,cx,cy`` (``#``
    comments), which takes precedence. Other frames use ``intrinsics``. A negative focal
    length (a y-up camera such as ICL-NUIM's) is taken as its magnitude: the range along a
    ray does not depend on its sign.
    """

    RGB_TAGS = ("_rgb", "_color", "_image")
    DEPTH_TAGS = ("_depth_mm", "_depth")
    SIDECAR = "intrinsics.csv"

    def __init__(self, root: str | Path, intrinsics: Sequence[float] = NYU_INTRINSICS, recursive: bool = False,
                 by_prefix: dict | None = None):
        self.root = Path(root)
        if not self.root.is_dir():
            raise InputFileError(self.root, "not a folder")
        self.intrinsics = tuple(float(v) for v in intrinsics)
        self.by_prefix = {str(k): _intrinsics(v, f"intrinsics of prefix {k!r}") for k, v in (by_prefix or {}).items()}
        if (self.root / self.SIDECAR).is_file():
            self.by_prefix |= read_intrinsics(self.root / self.SIDECAR)
        files = sorted(p for p in (self.root.rglob("*") if recursive else self.root.iterdir()) if p.is_file())
        rgb, depth = {}, {}
        for p in files:
            stem, suffix = p.stem, p.suffix.lower()
            tag = next((t for t in self.DEPTH_TAGS if stem.endswith(t)), None)
            if tag or suffix == ".npy":
                kind, table, key = "depth map", depth, stem[: -len(tag)] if tag else stem
            elif suffix in IMAGE_SUFFIXES:
                tag = next((t for t in self.RGB_TAGS if stem.endswith(t)), "")
                kind, table, key = "RGB image", rgb, stem[: -len(tag)] if tag else stem
            else:
                continue
            key = str(p.parent / key)
            if key in table:  # a.png and a_rgb.png, a.npy and a_depth.npy: which one is meant?
                raise InputFileError(p, f"{kind} of the same frame as {table[key].name}: keep one of the two")
            table[key] = p
        for key in sorted(set(rgb) ^ set(depth)):
            lone = rgb.get(key) or depth.get(key)
            kind = "depth map" if key in rgb else "RGB image"
            raise InputFileError(lone, f"unpaired: no {kind} with the same stem in {self.root}")
        if not rgb:
            raise InputFileError(self.root, "no RGB-D pairs found (expected X_rgb.png + X_depth_mm.png)")
        self.pairs = [(rgb[k], depth[k]) for k in sorted(rgb)]

    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, i: int) -> RGBD:
        rgb_path, depth_path = self.pairs[i]
        rgb, depth = read_rgb(rgb_path), read_depth(depth_path)
        _check_sizes(rgb, depth, rgb_path, depth_path)
        own = max((k for k in self.by_prefix if rgb_path.stem.startswith(k)), key=len, default=None)
        if own is not None:
            intr = self.by_prefix[own]
        else:
            intr = scale_intrinsics(self.intrinsics, (480, 640), rgb.shape[:2]) if rgb.shape[:2] != (480, 640) \
                and self.intrinsics == NYU_INTRINSICS else self.intrinsics
        return RGBD(rgb, depth, intr, rgb_path.stem)


def _intrinsics(values, what: str) -> tuple[float, float, float, float]:
    vals = tuple(float(v) for v in values)
    if len(vals) != 4 or not all(np.isfinite(vals)) or vals[0] == 0 or vals[1] == 0:
        raise InvalidParameterError(f"{what}: expected fx, fy, cx, cy with non-zero focal lengths, got {values!r}")
    return abs(vals[0]), abs(vals[1]), vals[2], vals[3]


def read_intrinsics(path: Path) -> dict[str, tuple[float, float, float, float]]:
    """``prefix,fx,fy,cx,cy`` lines (``#`` comments) -> {prefix: (fx, fy, cx, cy)}."""
    out = {}
    try:
        text = Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise InputFileError(path, f"not a text file of prefix,fx,fy,cx,cy lines (byte {err.start} is not UTF-8)") from None
    except OSError as err:
        raise InputFileError(path, f"cannot be read ({err.strerror or err})") from None
    for n, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = [v.strip() for v in line.split(",")]
        try:
            if len(parts) != 5 or not parts[0]:
                raise ValueError("expected prefix,fx,fy,cx,cy")
            out[parts[0]] = _intrinsics(parts[1:], "values")
        except (ValueError, InvalidParameterError) as err:
            raise InputFileError(path, f"line {n}: {err}") from None
    return out


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0][:160] if text else err.__class__.__name__


class NYUDepthV2(Sequence):
    """NYU Depth v2 labeled set (``nyu_depth_v2_labeled.mat``, MATLAB v7.3 = HDF5).

    Opened lazily with h5py in each process (the handle is never pickled). ``split``:
    ``None`` (all frames), ``"train"`` or ``"test"`` from ``splits.mat`` (1-based indices).
    ``depth_field``: ``"depths"`` (hole-filled) or ``"rawDepths"`` (0 = missing, filled here).
    The h5py axes are (N, C, W, H): frame i as (H, W, 3) is ``images[i].T``.
    """

    def __init__(self, path: str | Path, split: str | None = None, splits_path: str | Path | None = None,
                 depth_field: str = "depths", intrinsics: Sequence[float] = NYU_INTRINSICS):
        import h5py

        self.path = Path(path)
        if depth_field not in ("depths", "rawDepths"):
            raise InputFileError(self.path, f"depth_field must be 'depths' or 'rawDepths', got {depth_field!r}")
        if not self.path.is_file():
            raise InputFileError(self.path, "no such file")
        if not h5py.is_hdf5(self.path):
            raise InputFileError(self.path, "not a MATLAB v7.3 (HDF5) NYU .mat file")
        try:
            with h5py.File(self.path, "r") as f:
                for key in ("images", depth_field):
                    if key not in f or not isinstance(f[key], h5py.Dataset):
                        raise InputFileError(self.path, f"has no '{key}' dataset; not the NYU labeled set")
                n = f["images"].shape[0] if f["images"].ndim else 0
                if f["images"].shape[1:] != (3, 640, 480) or f[depth_field].shape != (n, 640, 480):
                    raise InputFileError(self.path, f"unexpected layout {f['images'].shape} / {f[depth_field].shape}")
        except (OSError, KeyError, ValueError, TypeError, RuntimeError) as err:  # h5py's errors on a corrupt file
            raise InputFileError(self.path, f"corrupt HDF5 file ({_first_line(err)})") from None
        self.depth_field, self.intrinsics = depth_field, tuple(intrinsics)
        if split is None:
            self.indices = list(range(n))
        else:
            if split not in ("train", "test") or splits_path is None:
                raise InputFileError(self.path, "split must be 'train' or 'test' and needs splits_path")
            from scipy.io import loadmat

            try:
                splits = loadmat(str(splits_path))
            except Exception as err:  # scipy raises several types for bad files
                raise InputFileError(splits_path, f"not a readable splits.mat ({err})") from None
            key = {"train": "trainNdxs", "test": "testNdxs"}[split]
            if key not in splits:
                raise InputFileError(splits_path, f"has no '{key}'")
            self.indices = [int(i) - 1 for i in np.asarray(splits[key]).ravel()]  # 1-based
            if max(self.indices) >= n:
                raise InputFileError(splits_path, f"index {max(self.indices) + 1} beyond the {n} frames of {self.path}")
        self._file = None

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_file"] = None
        return state

    def _h5(self):
        if self._file is None:
            import h5py

            self._file = h5py.File(self.path, "r")
        return self._file

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, i: int) -> RGBD:
        k = self.indices[i]
        try:
            f = self._h5()
            rgb = np.ascontiguousarray(f["images"][k].T)  # (H, W, 3)
            raw = np.ascontiguousarray(f[self.depth_field][k].T)
        except (OSError, KeyError, ValueError, TypeError, RuntimeError) as err:  # a corrupt chunk of frame k
            raise InputFileError(self.path, f"frame {k} cannot be read ({_first_line(err)})") from None
        if rgb.dtype != np.uint8:
            raise InputFileError(self.path, f"images must be uint8, got {rgb.dtype}")
        depth = clean_depth(raw, f"{self.path}[{self.depth_field}][{k}]")
        return RGBD(rgb, depth, self.intrinsics, f"nyu_{k:05d}")
