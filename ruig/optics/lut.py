"""Lookup tables of T_c(r; d) and B_c(r; d) for the renderer.

The spectral integrals of :mod:`ruig.optics.wideband` are tabulated once per (water type,
camera) on a grid over vertical depth d in [0, 30] m and range r in [0, r_max]; the renderer
then only interpolates. Factorised so every table is smooth and bounded::

    T_c(r; d) = exp(log_t_vertical_c(d)) * t_ratio_c(r; d)      t_ratio in (0, 1]
    B_c(r; d) = exp(log_b_inf_c(d)) * r * b_per_m_c(r; d)      b_per_m -> beta_b(0) at r = 0
    M_ck(r; d) = exp(log_t_vertical_c(d)) * m_ratio_ck(r; d)    (reflectance-aware mode)

Depth: per sample, four rows are blended with a Catmull-Rom cubic (``log_*`` and ratios),
which costs nothing per pixel. Range: per pixel, linear interpolation. The range step of
each water type is chosen from its attenuation so that the relative error of linear
interpolation of a sum of exponentials, at most ``h**2 E[c**2] / 8``, stays below 0.06 %;
``r_max`` is where the slowest channel has decayed to 1e-4 of its value (at least 20 m).
Beyond ``r_max`` the tables hold their last value (the limit: T -> 0, B -> b_inf).

Measured against the direct integral (``python scripts/lut_error.py``: 2000 random off-grid
points per type, d in [0, 30] m, r in [0, 40] m, Nikon D90, float32 tables): largest
relative error over the 10 types of T 0.029 %, of B 0.021 %, of the Mallett matrices M
0.088 % (where the exact value is above 1e-6 of white); ``tests/test_lut.py`` asserts 0.1 %.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch

from ruig.errors import InvalidParameterError
from ruig.optics.spectra import check_camera, check_water_type, mallett_basis
from ruig.optics.wideband import SpectralModel, spectral_model

DEPTH_MAX_M = 30.0
DEPTH_STEP_M = 0.5
RANGE_MIN_MAX_M = 20.0
#: h * sqrt(E[c^2]) per range step: linear interpolation error <= 0.05**2/8 = 0.03 %.
RANGE_STEP_SCALE = 0.05
RANGE_NODES_CAP = 4097


@dataclass(frozen=True)
class OpticsLUT:
    """Tabulated optics of one (water type, camera); CPU tensors (logs float64, ratios float32).

    Shapes: ``log_t_vertical`` and ``log_b_inf`` (n_depth, 3); ``t_ratio`` = T / t_vertical
    and ``b_per_m`` = B / (b_inf r) (n_depth, 3, n_range); ``m_ratio`` = M / t_vertical
    (n_depth, 3, 3, n_range) or None. Row i is depth (i - 1) * depth_step_m, column j
    range j * range_step_m.
    """

    water: str
    camera: str
    depth_step_m: float
    range_step_m: float
    log_t_vertical: torch.Tensor
    log_b_inf: torch.Tensor
    t_ratio: torch.Tensor
    b_per_m: torch.Tensor
    m_ratio: torch.Tensor | None

    @property
    def n_range(self) -> int:
        return self.t_ratio.shape[-1]

    @property
    def range_max_m(self) -> float:
        return self.range_step_m * (self.n_range - 1)

    @property
    def depth_max_m(self) -> float:
        return self.depth_step_m * (self.log_t_vertical.shape[0] - 3)


def _range_grid(model: SpectralModel, depths: np.ndarray) -> tuple[float, int]:
    """Range step and node count for a water type (see module docstring)."""
    # Weights of the grey channels and of every Mallett matrix entry, at every depth.
    per_entry = np.concatenate([model.weights, (model.weights[:, None] * mallett_basis()).reshape(9, -1)])
    w = per_entry[None] * np.exp(-model.kd * depths[:, None, None])  # (D, 12, L)
    w = w / w.sum(-1, keepdims=True)
    second_moment = (w * model.c**2).sum(-1).max()
    step = RANGE_STEP_SCALE / math.sqrt(second_moment)
    # Slowest decay: the smallest c that carries at least 1e-3 of any channel's weight.
    c_slow = model.c[(w > 1e-3).any(axis=(0, 1))].min()
    r_max = max(RANGE_MIN_MAX_M, math.log(1e8) / c_slow)
    n = min(RANGE_NODES_CAP, math.ceil(r_max / step) + 1)
    return r_max / (n - 1), n


def build_lut(water: str, camera: str = "nikon_d90", *, with_mallett: bool = False,
              depth_step_m: float = DEPTH_STEP_M, kd_source: str = "jerlov1976") -> OpticsLUT:
    """Tabulate T, B (and M) of ``water`` seen by ``camera``; see :func:`get_lut` for the cache."""
    check_water_type(water)
    check_camera(camera)
    model = spectral_model(water, camera, kd_source)
    # One extra node beyond each end, so the cubic blend is exact-order up to 0 and 30 m.
    depths = np.arange(-depth_step_m, DEPTH_MAX_M + 1.5 * depth_step_m, depth_step_m)
    range_step, n_range = _range_grid(model, depths)
    ranges = np.arange(n_range) * range_step

    e_depth = np.exp(-model.kd * depths[:, None])  # (D, L)
    e_range = np.exp(-model.c * ranges[:, None])  # (R, L)
    w_t = model.weights[None] * e_depth[:, None, :]  # (D, 3, L)
    w_b = w_t * model.albedo
    t_vertical = w_t.sum(-1)
    b_inf = w_b.sum(-1)
    t_ratio = (w_t @ e_range.T) / t_vertical[..., None]
    b_ratio = -np.expm1(np.log((w_b @ e_range.T) / b_inf[..., None]))
    # B / (b_inf r) is smooth down to r = 0 (limit: beta_b(0)), where B itself is linear
    # in r and a linear table would be off by ~beta h / 4 in relative terms.
    b_per_m = np.empty_like(b_ratio)
    b_per_m[..., 1:] = b_ratio[..., 1:] / ranges[1:]
    b_per_m[..., 0] = (w_b * model.c).sum(-1) / b_inf
    m_ratio = None
    if with_mallett:
        w_m = w_t[:, :, None, :] * mallett_basis()[None, None]  # (D, 3, 3, L)
        m_ratio = torch.from_numpy((w_m @ e_range.T) / t_vertical[..., None, None]).float()
    return OpticsLUT(
        water=water, camera=camera, depth_step_m=depth_step_m, range_step_m=range_step,
        log_t_vertical=torch.from_numpy(np.log(t_vertical)),
        log_b_inf=torch.from_numpy(np.log(b_inf)),
        # Ratios are in [0, beta] and smooth: float32 storage adds ~1e-7 relative error.
        t_ratio=torch.from_numpy(t_ratio).float(), b_per_m=torch.from_numpy(b_per_m).float(),
        m_ratio=m_ratio,
    )


@lru_cache(maxsize=None)
def get_lut(water: str, camera: str = "nikon_d90", with_mallett: bool = False) -> OpticsLUT:
    """The cached :class:`OpticsLUT` of (water, camera); built on first use (tens of ms)."""
    return build_lut(water, camera, with_mallett=with_mallett)


def catmull_rom_weights(position: float, n_nodes: int) -> tuple[int, tuple[float, float, float, float]]:
    """First row index and the four Catmull-Rom weights at a fractional node ``position``.

    The position is clamped to [1, n_nodes - 2]: the outer nodes only serve as neighbours.
    Plain floats: it runs once per sample, where tensor ops would cost more than the work.
    """
    pos = min(max(position, 1.0), n_nodes - 2.0)
    i1 = min(math.floor(pos), n_nodes - 3)
    t = pos - i1
    t2, t3 = t * t, t * t * t
    return i1 - 1, (-0.5 * t3 + t2 - 0.5 * t, 1.5 * t3 - 2.5 * t2 + 1.0, -1.5 * t3 + 2.0 * t2 + 0.5 * t, 0.5 * t3 - 0.5 * t2)


def _blend_rows(table: np.ndarray, first: int, w: tuple[float, ...]) -> np.ndarray:
    """Rows ``first .. first + 3`` of a depth table (n_depth, ...) weighted by ``w`` and summed
    in order, float64; row ``i`` of every table holds depth ``(i - 1) * depth_step_m``."""
    rows = table[first:first + 4].astype(np.float64)
    out = rows[0] * w[0]
    for k in range(1, 4):
        out += rows[k] * w[k]
    return out


def _pad_range(table: np.ndarray, n: int) -> np.ndarray:
    """``table`` extended to ``n`` range nodes along its last axis with its last value."""
    extra = n - table.shape[-1]
    return table if extra == 0 else np.concatenate([table, np.repeat(table[..., -1:], extra, axis=-1)], -1)


def range_slopes(table: torch.Tensor) -> torch.Tensor:
    """Differences to the next range node along the last axis (0 at the last node): with
    them, linear interpolation is one multiply-add, ``table[i] + frac * slope[i]``."""
    return torch.diff(table, dim=-1, append=table[..., -1:])


def interp_range(table: torch.Tensor, range_m: torch.Tensor, range_step_m) -> torch.Tensor:
    """Linear interpolation along the last axis of ``table`` (B, C, n) at ``range_m`` (B, H, W).

    ``range_step_m`` is a float or a (B,) tensor. Returns (B, C, H, W); ranges past the
    last node take the last value. One index computation serves every channel, and the
    table is turned into (value, slope) pairs so each pixel needs two gathers and one
    multiply-add (measured 3x faster than indexing both neighbours per channel).
    """
    b, c, n = table.shape
    step = torch.as_tensor(range_step_m, dtype=range_m.dtype, device=range_m.device)
    step = step.reshape(-1, 1, 1) if step.dim() else step
    pos = (range_m / step).clamp(0, n - 1)
    i0 = pos.floor().clamp(max=n - 2)
    frac = (pos - i0).reshape(b, 1, -1).to(table.dtype)
    idx = i0.long().reshape(b, 1, -1).expand(b, c, -1)
    out = torch.addcmul(table.gather(2, idx), range_slopes(table).gather(2, idx), frac)
    return out.reshape(b, c, *range_m.shape[1:])


@dataclass(frozen=True)
class RangeTables:
    """The range tables of a batch at given vertical depths, ready for per-pixel lookup.

    ``transmission`` (B, 3, n_range) is T_c(r; d); ``backscatter_per_m`` is B_c(r; d) / r
    (1/m), so that per pixel ``B = r * interp(backscatter_per_m)``; ``reflectance``
    (B, 3, 3, n_range) or None, with ``reflectance_in_air`` = M(0; 0) (B, 3, 3);
    ``range_step_m`` (B,). Past the last node the range tables
    hold their last value; :func:`backscatter_at` takes the limit b_inf there.
    """

    transmission: torch.Tensor
    backscatter_per_m: torch.Tensor
    b_inf: torch.Tensor
    reflectance: torch.Tensor | None
    reflectance_in_air: torch.Tensor | None
    range_step_m: torch.Tensor


def batch_optics(water: list[str], camera: list[str], depth_m: torch.Tensor, *,
                 with_mallett: bool = False, dtype: torch.dtype = torch.float32,
                 device: torch.device | str | None = None) -> RangeTables:
    """Per-sample range tables for water types, cameras and vertical depths (B,).

    Only small per-sample work happens here (4 depth rows blended per table); the
    per-pixel cost is :func:`interp_range`.
    """
    if not (len(water) == len(camera) == depth_m.shape[0]):
        raise ValueError("water, camera and depth_m must have one entry per sample")
    depths = depth_m.detach().to("cpu", torch.float64).tolist()
    if not all(math.isfinite(d) and d >= 0 for d in depths):
        raise InvalidParameterError(f"depth_m must be finite and >= 0 (metres), got {depths}")
    luts = [get_lut(w, c, with_mallett) for w, c in zip(water, camera)]
    n = max(lut.n_range for lut in luts)
    t_rows, b_rows, m_rows, binf_rows, m_air = [], [], [], [], []
    # per sample: 4 depth rows blended per table, in numpy (the tables are small; this runs
    # once per rendered image, where a dozen small tensor ops cost more than the work)
    for lut, d in zip(luts, depths):
        first, w = catmull_rom_weights(d / lut.depth_step_m + 1.0, lut.log_t_vertical.shape[0])
        t_vert = np.exp(_blend_rows(lut.log_t_vertical.numpy(), first, w))  # (3,)
        b_inf = np.exp(_blend_rows(lut.log_b_inf.numpy(), first, w))
        t_rows.append(_pad_range(_blend_rows(lut.t_ratio.numpy(), first, w) * t_vert[:, None], n))
        b_rows.append(_pad_range(_blend_rows(lut.b_per_m.numpy(), first, w) * b_inf[:, None], n))
        binf_rows.append(b_inf)
        if with_mallett:
            m_air.append(lut.m_ratio[1, :, :, 0].numpy())  # row 1 is d = 0, where t_vertical = 1
            m_rows.append(_pad_range(_blend_rows(lut.m_ratio.numpy(), first, w) * t_vert[:, None, None], n))
    kw = dict(dtype=dtype, device=device)

    def stacked(arrays):
        return torch.from_numpy(np.stack(arrays)).to(**kw)

    return RangeTables(
        transmission=stacked(t_rows),
        backscatter_per_m=stacked(b_rows),
        b_inf=stacked(binf_rows),
        reflectance=stacked(m_rows) if with_mallett else None,
        reflectance_in_air=stacked(m_air) if with_mallett else None,
        range_step_m=torch.tensor([lut.range_step_m for lut in luts], **kw),
    )


def optics_at(optics: RangeTables, range_m: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """T_c and B_c at per-pixel ranges (B, H, W), each (B, 3, H, W), in one lookup."""
    both = interp_range(torch.cat([optics.transmission, optics.backscatter_per_m], 1), range_m, optics.range_step_m)
    return both[:, :3], _backscatter_from_per_m(both[:, 3:], range_m, optics)


def _backscatter_from_per_m(b_per_m: torch.Tensor, range_m: torch.Tensor, optics: RangeTables) -> torch.Tensor:
    """B = r * (B / r), and the limit b_inf beyond the table."""
    return torch.minimum(b_per_m * range_m.unsqueeze(1), optics.b_inf[..., None, None])


def transmission_at(optics: RangeTables, range_m: torch.Tensor) -> torch.Tensor:
    """T_c at per-pixel ranges (B, H, W) -> (B, 3, H, W)."""
    return interp_range(optics.transmission, range_m, optics.range_step_m)


def backscatter_at(optics: RangeTables, range_m: torch.Tensor) -> torch.Tensor:
    """B_c at per-pixel ranges (B, H, W) -> (B, 3, H, W); b_inf beyond the table."""
    return _backscatter_from_per_m(interp_range(optics.backscatter_per_m, range_m, optics.range_step_m), range_m, optics)

