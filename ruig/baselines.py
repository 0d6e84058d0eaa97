"""Non-learned restoration baselines as tensor functions on (B, 3, H, W) sRGB in [0, 1].

- :func:`gray_world`: channel gains that make the linear mean grey;
- :func:`clahe`: kornia's CLAHE on the CIELab lightness;
- :func:`udcp`: underwater dark channel prior (Drews et al., ICCV workshops 2013);
- :func:`invert_revised_model` / :func:`invert_wideband`: the physics inversion of the revised
  model given ranges and the true optics, the oracle upper bound on synthetic data.
"""

from __future__ import annotations

import kornia
import torch
import torch.nn.functional as F

from ruig.optics.lut import RangeTables, optics_at
from ruig.render.functional import linear_to_srgb, srgb_to_linear

BASELINES = ("gray_world", "clahe", "udcp")


def gray_world(x: torch.Tensor, strength: float | torch.Tensor = 1.0) -> torch.Tensor:
    """Gray-world white balance in linear RGB: each channel scaled to the mean of the three.

    ``strength`` in [0, 1] (a float, or one per image as (B,)) raises the gains to that
    power: 0 leaves the image as it is, 1 is the full balance.
    """
    lin = srgb_to_linear(x)
    gains = gray_world_gains(lin)
    return linear_to_srgb(lin * gains.pow(torch.as_tensor(strength, dtype=gains.dtype).reshape(-1, 1, 1, 1)))


def gray_world_gains(linear: torch.Tensor, norm: float = 1.0) -> torch.Tensor:
    """Per-image channel gains (B, 3, 1, 1) that bring each channel's mean of a linear RGB
    image (B, 3, H, W) to the mean of the three.

    ``norm`` p: the channel means are Minkowski means ``mean(x^p)^(1/p)``: 1 is gray world,
    6 is shades of grey (Finlayson & Trezzi 2004: the illuminant estimate leans on the
    brighter pixels, so a large coloured region moves it less), and large p approaches
    white patch (each channel's maximum)."""
    if not norm >= 1.0:
        raise ValueError(f"the balance's norm must be >= 1, got {norm}")
    x = linear.clamp_min(0)
    if norm == 1.0:
        means = x.mean(dim=(-2, -1), keepdim=True)
    else:
        means = x.pow(norm).mean(dim=(-2, -1), keepdim=True).pow(1.0 / norm)
    means = means.clamp_min(1e-6)
    return means.mean(dim=1, keepdim=True) / means


def clahe(x: torch.Tensor, clip_limit: float = 2.0, grid: tuple[int, int] = (8, 8)) -> torch.Tensor:
    """Contrast-limited adaptive histogram equalisation of the Lab lightness (kornia)."""
    lab = kornia.color.rgb_to_lab(x.clamp(0, 1))
    light = kornia.enhance.equalize_clahe(lab[:, :1] / 100.0, clip_limit=clip_limit, grid_size=grid)
    return kornia.color.lab_to_rgb(torch.cat([light * 100.0, lab[:, 1:]], 1)).clamp(0, 1)


def _patch_min(x: torch.Tensor, size: int) -> torch.Tensor:
    return -F.max_pool2d(-x, size, stride=1, padding=size // 2)


def udcp(x: torch.Tensor, patch: int = 15, omega: float = 0.95, t_min: float = 0.1) -> torch.Tensor:
    """Underwater dark channel prior (Drews et al. 2013): the prior on green and blue only.

    Background light: mean colour of the 0.1 % pixels with the brightest dark channel;
    transmission ``1 - omega * dark(I / A)`` smoothed by a box filter of the patch size (in
    place of the guided filter), clamped at ``t_min``; ``J = (I - A) / t + A``.
    """
    dark = _patch_min(x[:, 1:].amin(1, keepdim=True), patch)
    b, _, h, w = x.shape
    k = max(1, int(0.001 * h * w))
    idx = dark.flatten(1).topk(k, dim=1).indices  # (B, k)
    light = torch.stack([x.flatten(2)[i][:, idx[i]].mean(-1) for i in range(b)]).reshape(b, 3, 1, 1).clamp_min(1e-3)
    t = 1 - omega * _patch_min((x[:, 1:] / light[:, 1:]).amin(1, keepdim=True), patch)
    t = kornia.filters.box_blur(t, (patch, patch), border_type="replicate").clamp(t_min, 1)
    return ((x - light) / t + light).clamp(0, 1)


def invert_revised_model(degraded: torch.Tensor, range_m: torch.Tensor, optics: RangeTables,
                         k_veil: torch.Tensor | float = 1.0) -> torch.Tensor:
    """Exact inverse of :func:`ruig.render.functional.underwater_linear` (grey path):
    ``J = (I - k_veil B(r; d)) / T(r; d)`` in linear units, sRGB in and out."""
    lin = srgb_to_linear(degraded)
    r = range_m.squeeze(1) if range_m.dim() == 4 else range_m
    t, bs = optics_at(optics, r.to(lin.dtype))
    k = torch.as_tensor(k_veil, dtype=lin.dtype, device=lin.device).reshape(-1, 1, 1, 1)
    return linear_to_srgb((lin - k * bs.to(lin.dtype)) / t.to(lin.dtype).clamp_min(1e-12))


def invert_wideband(degraded: torch.Tensor, range_m: torch.Tensor, t_vertical, beta_d, beta_b, b_inf) -> torch.Tensor:
    """Paper Eq. 7 inverted with given per-channel coefficients (each (B, 3) or three floats):
    ``J = (I - b_inf (1 - exp(-beta_b r))) exp(beta_d r) / t_vertical``."""
    lin = srgb_to_linear(degraded)
    r = (range_m.squeeze(1) if range_m.dim() == 4 else range_m).unsqueeze(1).to(lin.dtype)

    def per_channel(v):
        return torch.as_tensor(v, dtype=lin.dtype, device=lin.device).reshape(-1, 3, 1, 1)

    tv, bd, bb, bi = (per_channel(v) for v in (t_vertical, beta_d, beta_b, b_inf))
    return linear_to_srgb((lin - bi * (1 - torch.exp(-bb * r))) * torch.exp(bd * r) / tv)


def apply_baseline(name: str, x: torch.Tensor) -> torch.Tensor:
    """Run a baseline by name (a closed set, checked)."""
    from ruig.errors import UnknownNameError

    functions = {"gray_world": gray_world, "clahe": clahe, "udcp": udcp}
    if name not in functions:
        raise UnknownNameError("baseline", name, BASELINES)
    return functions[name](x)
