"""The embedded default RGB-D source: needs no download.

Frame 0 is a real scene, the Middlebury 2014 "Motorcycle" pair shipped with scikit-image
(quarter resolution) with metric depth from its ground-truth disparity. Every other index is
a procedural scene with exact depth, ray-cast analytically: a (pitched) floor, a back wall,
spheres and boxes, textured with the natural photographs and textures scikit-image ships
and shaded by one directional light. Deterministic per index; unlimited in count.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import numpy as np

from ruig.data.depth import clean_depth
from ruig.data.sources import RGBD
from ruig.render.functional import NYU_INTRINSICS

# skimage.data.stereo_motorcycle docstring: calibration valid for the down-sampled images.
MOTORCYCLE_FOCAL_PX = 994.978
MOTORCYCLE_CX, MOTORCYCLE_CY = 311.193, 254.877
MOTORCYCLE_DOFFS_PX = 31.086
MOTORCYCLE_BASELINE_M = 0.193001

_COLOUR_TEXTURES = ("astronaut", "coffee", "chelsea", "rocket", "immunohistochemistry", "retina")
_GREY_TEXTURES = ("brick", "grass", "gravel", "camera", "moon", "page")


@lru_cache(maxsize=1)
def motorcycle() -> RGBD:
    """The Middlebury Motorcycle scene: depth = baseline * f / (disparity + doffs)."""
    from skimage import data

    left, _, disp = data.stereo_motorcycle()
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = MOTORCYCLE_BASELINE_M * MOTORCYCLE_FOCAL_PX / (disp + MOTORCYCLE_DOFFS_PX)
    depth[~np.isfinite(disp)] = np.nan  # no ground truth: a hole
    intr = (MOTORCYCLE_FOCAL_PX, MOTORCYCLE_FOCAL_PX, MOTORCYCLE_CX, MOTORCYCLE_CY)
    return RGBD(np.ascontiguousarray(left), clean_depth(depth, "skimage.data.stereo_motorcycle"), intr, "motorcycle")


@lru_cache(maxsize=None)
def _texture(name: str) -> np.ndarray:
    from skimage import data

    img = np.asarray(getattr(data, name)())
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    img = img[..., :3]
    if img.dtype != np.uint8:
        img = (255 * (img - img.min()) / max(float(np.ptp(img)), 1e-9)).astype(np.uint8)
    return img.astype(np.float32) / 255.0


def _pick_texture(rng: np.random.Generator) -> tuple[np.ndarray, float]:
    if rng.random() < 0.5:
        tex = _texture(str(rng.choice(_COLOUR_TEXTURES)))
    else:
        tint = rng.uniform(0.4, 1.0, 3).astype(np.float32)
        tex = _texture(str(rng.choice(_GREY_TEXTURES))) * tint
    return tex, float(rng.uniform(150, 600))  # texels per metre


def _sample(tex: np.ndarray, density: float, s: np.ndarray, t: np.ndarray) -> np.ndarray:
    h, w = tex.shape[:2]
    iy = np.floor(t * density).astype(np.int64) % h
    ix = np.floor(s * density).astype(np.int64) % w
    return tex[iy, ix]


@lru_cache(maxsize=128)  # a scene costs ~0.3 s at 640x480; datasets revisit them every epoch
def procedural(index: int, height: int = 480, width: int = 640) -> RGBD:
    """A ray-cast RGB-D scene with exact z-depth, deterministic in ``index``.

    Treat the returned arrays as read-only (the result is cached)."""
    rng = np.random.default_rng([0x5EED, index])
    intr = NYU_INTRINSICS if (height, width) == (480, 640) else (
        NYU_INTRINSICS[0] * width / 640, NYU_INTRINSICS[1] * height / 480, (width - 1) / 2, (height - 1) / 2)
    fx, fy, cx, cy = intr
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    rays = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], -1)  # z component 1: t is z-depth
    pitch = np.deg2rad(rng.uniform(0, 30))  # camera looks down by `pitch`
    rot = np.array([[1, 0, 0], [0, np.cos(pitch), np.sin(pitch)], [0, -np.sin(pitch), np.cos(pitch)]])
    world = rays @ rot.T  # world frame: y down, z forward (horizontal)
    cam_height = rng.uniform(0.6, 2.5)
    wall = rng.uniform(2.5, 12.0)

    best_t = np.full((height, width), np.inf)
    colour = np.zeros((height, width, 3), np.float32)
    normal = np.zeros((height, width, 3))

    def hit(t, rgb_fn, n_fn):
        nonlocal best_t
        closer = (t > 1e-3) & (t < best_t)
        if closer.any():
            p = world[closer] * t[closer, None]
            colour[closer] = rgb_fn(p)
            normal[closer] = n_fn(p)
            best_t = np.where(closer, t, best_t)

    with np.errstate(divide="ignore", invalid="ignore"):
        tex, dens = _pick_texture(rng)
        hit(np.where(world[..., 1] > 0, cam_height / world[..., 1], np.inf),
            lambda p, tex=tex, dens=dens: _sample(tex, dens, p[:, 0] + 50, p[:, 2]), lambda p: np.array([0, -1, 0]))
        tex, dens = _pick_texture(rng)
        hit(np.where(world[..., 2] > 0, wall / world[..., 2], np.inf),
            lambda p, tex=tex, dens=dens: _sample(tex, dens, p[:, 0] + 50, p[:, 1] + 50), lambda p: np.array([0, 0, -1]))
        for _ in range(rng.integers(0, 4)):  # spheres resting on the floor
            radius = rng.uniform(0.15, 0.9)
            centre = np.array([rng.uniform(-2, 2), cam_height - radius, rng.uniform(1.2, wall - radius)])
            b = world @ centre
            a = (world * world).sum(-1)
            disc = b * b - a * (centre @ centre - radius**2)
            t = np.where(disc > 0, (b - np.sqrt(np.maximum(disc, 0))) / a, np.inf)
            tex, dens = _pick_texture(rng)
            hit(t, lambda p, c=centre, tex=tex, dens=dens: _sample(tex, dens, np.arctan2(p[:, 0] - c[0], p[:, 2] - c[2]) + 4,
                                                                     p[:, 1] - c[1] + 4),
                lambda p, c=centre, r=radius: (p - c) / r)
        for _ in range(rng.integers(0, 4)):  # boxes on the floor (slab intersection)
            size = rng.uniform(0.3, 1.5, 3)
            lo = np.array([rng.uniform(-2.5, 2.5), cam_height - size[1], rng.uniform(1.0, wall - size[2])])
            hi = lo + size
            t0, t1 = (lo - 0) / world, (hi - 0) / world
            t_near = np.minimum(t0, t1).max(-1)
            t_far = np.maximum(t0, t1).min(-1)
            t = np.where((t_near < t_far) & (t_far > 0), t_near, np.inf)
            tex, dens = _pick_texture(rng)

            def box_normal(p, lo=lo, hi=hi):
                d = np.stack([np.abs(p - lo), np.abs(p - hi)], 1)  # (N, 2, 3)
                k = d.reshape(len(p), 6).argmin(1)
                n = np.zeros((len(p), 3))
                n[np.arange(len(p)), k % 3] = np.where(k < 3, -1.0, 1.0)
                return n
            hit(t, lambda p, tex=tex, dens=dens: _sample(tex, dens, p[:, 0] + p[:, 2] + 50, p[:, 1] + 50), box_normal)

    light = rng.normal(size=3)
    light[1] = -abs(light[1]) - 0.5  # from above
    light /= np.linalg.norm(light)
    shade = 0.35 + 0.65 * np.abs((normal * light).sum(-1))
    rgb = np.clip(colour * shade[..., None], 0, 1)
    # Rays that hit nothing (none here: the floor and wall close the scene) stay as holes.
    depth = np.where(np.isfinite(best_t), best_t, np.nan).astype(np.float32)
    return RGBD((rgb * 255 + 0.5).astype(np.uint8), clean_depth(depth, f"procedural[{index}]"), intr, f"scene_{index:06d}")


class EmbeddedScenes(Sequence):
    """``length`` frames: the Motorcycle scene first (if ``include_real``), then procedural."""

    def __init__(self, length: int = 64, include_real: bool = True, offset: int = 0,
                 height: int = 480, width: int = 640):
        self.length, self.include_real, self.offset = int(length), include_real, int(offset)
        self.height, self.width = height, width

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, i: int) -> RGBD:
        if not 0 <= i < self.length:
            raise IndexError(i)
        if self.include_real and i == 0:
            return motorcycle()
        return procedural(self.offset + i, self.height, self.width)
