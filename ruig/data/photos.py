"""In-air photographs without depth, given range maps from a geometric depth prior.

Real underwater photographs are mostly a surface (seabed, reef, hull, wall) seen at a
slant, with open water beyond it. A photograph with such a prior keeps natural image
statistics (colours, textures, edges) that a few RGB-D rooms or procedural swatches cannot
give, and the renderer still sees true per-pixel ranges for the prior's geometry. The
priors, drawn per (photograph, variant) and deterministic in both:

- ``seabed``: a camera ``h`` metres above a flat bottom, pitched down; rows above the
  horizon, or beyond a far limit, see open water at ``far`` metres;
- ``wall``: a tilted plane in front of the camera (rock face, hull);
- either one multiplied by a smooth log-normal relief field.

Ranges are along the rays (``depth_is_range=True``), for a pinhole of 50-70 degrees of
horizontal field of view.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ruig.data.sources import IMAGE_SUFFIXES, RGBD, read_rgb
from ruig.errors import InputFileError

PRIORS = ("seabed", "wall")


def _smooth_field(rng: np.random.Generator, shape: tuple[int, int], cells: int = 5) -> np.ndarray:
    """A zero-mean smooth random field of about unit amplitude: a coarse Gaussian grid
    upsampled bilinearly (torch)."""
    coarse = torch.from_numpy(rng.normal(size=(1, 1, cells, cells)))
    return F.interpolate(coarse, shape, mode="bilinear", align_corners=True)[0, 0].numpy()


def prior_range(rng: np.random.Generator, shape: tuple[int, int], kind: str, step: int = 4) -> tuple[np.ndarray, tuple]:
    """A range map (H, W) in metres and the intrinsics (fx, fy, cx, cy) of one prior draw.

    The map is smooth, so it is computed on every ``step``-th pixel and upsampled
    bilinearly (torch), 10x faster than at full resolution."""
    H, W = shape
    fov = np.deg2rad(rng.uniform(50, 70))
    focal_px = W / (2 * np.tan(fov / 2))
    h, w = -(-H // step) + 1, -(-W // step) + 1  # the coarse grid covers the image
    v, u = np.mgrid[0:h, 0:w].astype(np.float64) * step  # full-resolution pixel coordinates
    x, y = (u - (W - 1) / 2) / focal_px, (v - (H - 1) / 2) / focal_px  # ray (x, y, 1), y down
    norm = np.sqrt(1 + x * x + y * y)
    if kind == "seabed":
        pitch = np.deg2rad(rng.uniform(5, 60))
        height = rng.uniform(0.5, 3.0)
        # Downward component of the unit ray after pitching the camera down by `pitch`.
        down = (y * np.cos(pitch) + np.sin(pitch)) / norm
        base = height / max(np.sin(pitch), 1e-3)  # range at the image centre
        far = base * rng.uniform(3.0, 10.0)
        with np.errstate(divide="ignore"):
            r = np.where(down > 1e-6, height / np.maximum(down, 1e-6), np.inf)
        r = np.minimum(r, far)
    elif kind == "wall":
        z0 = rng.uniform(0.8, 6.0)
        tilt = rng.normal(scale=0.5, size=2)  # plane normal (tx, ty, 1): up to ~45 degrees
        denom = 1 + tilt[0] * x + tilt[1] * y
        r = np.minimum(z0 * norm / np.maximum(denom, 0.2), z0 * 8)  # grazing rays capped
    else:
        raise InputFileError("depth prior", f"unknown kind {kind!r}; choose from {PRIORS}")
    relief = np.exp(rng.uniform(0.0, 0.25) * _smooth_field(rng, (h, w), int(rng.integers(3, 8))))
    small = torch.from_numpy((r * relief).astype(np.float32))[None, None]
    # Pixel centres: full-resolution pixel y sits at y / step on the coarse grid.
    ys = torch.arange(H, dtype=torch.float32) / step / (h - 1) * 2 - 1
    xs = torch.arange(W, dtype=torch.float32) / step / (w - 1) * 2 - 1
    grid = torch.stack(torch.meshgrid(xs, ys, indexing="xy"), -1)[None]
    full = F.grid_sample(small, grid, mode="bilinear", align_corners=True)[0, 0]
    return full.numpy(), (focal_px, focal_px, (W - 1) / 2, (H - 1) / 2)


def open_water_mask(rgb: np.ndarray, width: int = 64) -> np.ndarray:
    """Where an underwater photograph (H, W, 3) uint8 shows open water: smooth (little
    lightness texture) and blue or cyan (blue above red), as a soft mask (H, W) in [0, 1].

    Open water has no surface behind it; a depth prior that put a surface there would make
    the render tint it as a near object, so :class:`PhotoScenes` with ``open_water`` sends
    these pixels to the prior's far range, where the render shows veiling light and the
    target keeps the photograph's water colour. Written by hand (a heuristic): texture is
    kornia's box-filtered lightness variance at a working width of ``width`` pixels."""
    import kornia

    H, W = rgb.shape[:2]
    x = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1)[None].float() / 255.0
    h = max(4, round(H * width / W))
    small = F.interpolate(x, (h, width), mode="area")
    lum = kornia.color.rgb_to_grayscale(small)
    mean = kornia.filters.box_blur(lum, (5, 5), border_type="replicate")
    texture = (kornia.filters.box_blur(lum * lum, (5, 5), border_type="replicate") - mean * mean).clamp_min(0).sqrt()
    blue = small[:, 2:3] - small[:, 0:1]
    soft = torch.sigmoid((0.03 - texture) / 0.008) * torch.sigmoid((blue - 0.12) / 0.03)
    soft = kornia.filters.gaussian_blur2d(soft, (7, 7), (1.5, 1.5), border_type="replicate")
    soft = ((soft - 0.2) / 0.6).clamp(0, 1)  # 1 inside clear open water, 0 on any surface
    return F.interpolate(soft, (H, W), mode="bilinear", align_corners=False)[0, 0].clamp(0, 1).numpy()


@lru_cache(maxsize=4096)  # every photograph of a few thousand, at most 512 px: under 2.5 GB
def _photo(path: str, max_side: int) -> np.ndarray:
    rgb = read_rgb(Path(path))
    h, w = rgb.shape[:2]
    scale = max_side / max(h, w)
    if scale < 1:
        from PIL import Image

        size = (max(1, round(w * scale)), max(1, round(h * scale)))
        rgb = np.array(Image.fromarray(rgb).resize(size, Image.BILINEAR, reducing_gap=2.0))
    return rgb


def suim_water_mask(path: Path, shape: tuple[int, int]) -> np.ndarray | None:
    """The open water (SUIM's background waterbody, black in its colour code) of the mask
    ``masks/STEM.png`` beside a photograph, at ``shape`` (nearest), as float32 0 / 1; None
    without a mask, or for one that is not an image."""
    from ruig.real_colour import class_codes, mask_of

    mask_path = mask_of(Path(path))
    if mask_path is None:
        return None
    try:
        mask = read_rgb(mask_path)
    except InputFileError:
        return None
    water = torch.from_numpy((class_codes(mask) == 0).astype(np.float32))[None, None]  # BW: black
    return F.interpolate(water, shape, mode="nearest")[0, 0].numpy()


@lru_cache(maxsize=4096)
def _water_mask(path: str, max_side: int) -> np.ndarray:
    rgb = _photo(path, max_side)
    water = suim_water_mask(Path(path), rgb.shape[:2])
    return open_water_mask(rgb) if water is None else water


def list_photos(roots: Sequence[str | Path]) -> list[Path]:
    """Every png/jpg in the given folders (not recursive), sorted per folder."""
    files = []
    for root in roots:
        root = Path(root)
        if not root.is_dir():
            raise InputFileError(root, "photo folder not found")
        found = sorted(p for p in root.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
        if not found:
            raise InputFileError(root, "no photographs (png, jpg) in this folder")
        files += found
    return files


class PhotoScenes(Sequence):
    """RGB photographs with prior range maps: ``len(files) * variants`` frames.

    Frame ``i`` is photograph ``i // variants`` with prior draw ``(seed, i)``; photographs
    are downscaled to ``max_side`` (long side) when larger. ``files`` may be given instead
    of ``roots`` (e.g. a split of them). ``underwater``: photographs taken underwater, whose
    frames carry their open water (``RGBD.water``: SUIM's mask in ``masks/`` where there is
    one, else :func:`open_water_mask`); ``open_water`` (implies ``underwater``): that water is
    also sent to the prior's far range.
    """

    def __init__(self, roots: Sequence[str | Path] = (), *, files: Sequence[Path] | None = None, variants: int = 4,
                 max_side: int = 512, priors: Sequence[str] = PRIORS, seed: int = 0, open_water: bool = False,
                 underwater: bool = False):
        self.open_water = bool(open_water)
        self.underwater = bool(underwater) or self.open_water
        self.files = list(files) if files is not None else list_photos(roots)
        if not self.files:
            raise InputFileError(", ".join(map(str, roots)) or "photo source", "no photographs given")
        for p in priors:
            if p not in PRIORS:
                raise InputFileError("depth prior", f"unknown kind {p!r}; choose from {PRIORS}")
        self.variants, self.max_side, self.priors, self.seed = int(variants), int(max_side), tuple(priors), int(seed)

    def __len__(self) -> int:
        return len(self.files) * self.variants

    def __getitem__(self, i: int) -> RGBD:
        if not 0 <= i < len(self):
            raise IndexError(i)
        path = self.files[i // self.variants]
        rgb = _photo(str(path), self.max_side)
        rng = np.random.default_rng([0x9407, self.seed, i])
        kind = self.priors[int(rng.integers(len(self.priors)))]
        rng_m, intr = prior_range(rng, rgb.shape[:2], kind)
        water = _water_mask(str(path), self.max_side) if self.underwater else None
        if self.open_water:  # underwater photographs: open water at the prior's far range
            far = max(float(rng_m.max()), 3.0 * float(np.median(rng_m)))
            rng_m = np.exp((1 - water) * np.log(rng_m) + water * np.log(far)).astype(np.float32)
        return RGBD(rgb, rng_m, intr, f"{path.stem}_v{i % self.variants}", depth_is_range=True, water=water)
