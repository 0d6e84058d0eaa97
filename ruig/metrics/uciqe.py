"""UCIQE (Yang & Sowmya, IEEE TIP 2015) in the named conventions of ``docs/metrics.md``
section 2: ``matlab`` (default; the scale of published tables, about 0.5) and ``paper``
(raw CIELab units, 10-38).

UCIQE = 0.4680 sigma_c + 0.2745 con_l + 0.2576 mu_s. The Lab conversion is written here
rather than taken from kornia because each convention fixes its own matrix and white:
``matlab`` emulates MATLAB's sRGB -> Lab (Bradford-adapted to the ICC D50 white, 8-bit lab8
encoding); ``paper`` uses the sRGB matrix with a D65 white and no rounding.
"""

from __future__ import annotations

from functools import lru_cache

import kornia
import torch

from ruig.metrics.common import (check_convention, kernel_levels, level_quantile_pair, quantile_pair_of_counts,
                                 sorted_quantile_pair, to_8bit_levels)
from ruig.threads import per_image, torch_single_threaded

UCIQE_CONVENTIONS = ("matlab", "paper")
SRGB_TO_XYZ = ((0.4124, 0.3576, 0.1805), (0.2126, 0.7152, 0.0722), (0.0193, 0.1192, 0.9505))
BRADFORD = ((0.8951, 0.2664, -0.1614), (-0.7502, 1.7135, 0.0367), (0.0389, -0.0685, 1.0296))
WHITE_SRGB = (0.9505, 1.0, 1.0890)
WHITE_D50 = (0.9642, 1.0, 0.8249)
WHITE_D65 = (0.95047, 1.0, 1.08883)
EPS = 2.0**-52


def _linear(q: torch.Tensor) -> torch.Tensor:
    """sRGB decode (kornia's, the sRGB standard's formula) of 8-bit levels, through a table of the 256
    values instead of a pow per pixel."""
    levels = (torch.arange(256, dtype=torch.float64, device=q.device) / 255.0).reshape(1, 1, 1, -1).expand(1, 3, 1, -1)
    table = kornia.color.rgb_to_linear_rgb(levels)[0, 0, 0].to(q.dtype)
    return table.index_select(0, q.flatten().long()).reshape(q.shape)


def srgb_to_xyz_d50_matrix(dtype=torch.float64) -> torch.Tensor:
    """A M: sRGB-linear -> XYZ, Bradford-adapted from the sRGB white to ICC D50 (§2.1 step 4)."""
    m, b = torch.tensor(SRGB_TO_XYZ, dtype=dtype), torch.tensor(BRADFORD, dtype=dtype)
    ws, wd = torch.tensor(WHITE_SRGB, dtype=dtype), torch.tensor(WHITE_D50, dtype=dtype)
    adapt = torch.linalg.inv(b) @ torch.diag((b @ wd) / (b @ ws)) @ b
    return adapt @ m


def _lab(xyz: torch.Tensor, white) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    t = xyz / torch.tensor(white, dtype=xyz.dtype, device=xyz.device).reshape(1, 3, 1, 1)
    f = torch.where(t > 216 / 24389, t.clamp_min(0) ** (1 / 3), (24389 / 27 * t + 16) / 116)
    return 116 * f[:, 1] - 16, 500 * (f[:, 0] - f[:, 1]), 200 * (f[:, 1] - f[:, 2])


def _stretch_contrast(lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """``matlab`` con_l from the 1 % and 99 % levels of L8 (``stretchlim``: 1 when they meet)."""
    return torch.where(lo == hi, torch.ones_like(lo), (hi - lo) / 255)


@lru_cache(maxsize=None)
def _matlab_tables() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The decode table, the adapted matrix (row-major), the D50 white and the chroma of
    every (a8, b8) pair (256, 256), for the C kernel."""
    lin = _linear(torch.arange(256, dtype=torch.float64).reshape(1, 1, 1, -1).expand(1, 3, 1, -1))[0, 0, 0]
    ab = torch.arange(256, dtype=torch.float64) / 255
    chroma = torch.sqrt(ab[:, None] ** 2 + ab[None, :] ** 2)
    return (lin.contiguous(), srgb_to_xyz_d50_matrix().contiguous(), torch.tensor(WHITE_D50, dtype=torch.float64),
            chroma)


def _uciqe_matlab_native(kern, q8: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``matlab`` (sigma_c, con_l, mu_s) (B,) each from the C kernel's lab8 histograms
    (:mod:`ruig.metrics.kernel`): the same sums as the torch code, taken over the 65536
    (a8, b8) pairs instead of the pixels."""
    with torch_single_threaded():
        lin, matrix, white, chroma = _matlab_tables()
        n = q8.shape[-2] * q8.shape[-1]
        parts = per_image(lambda img, n_parts: kern.uciqe_matlab(img, lin, matrix, white, EPS, n_parts), q8)
        hist_l = torch.stack([p[0] for p in parts])
        counts = torch.stack([p[1] for p in parts]).double()  # (B, 256, 256)
        mu_s = torch.tensor([p[2] for p in parts], dtype=torch.float64) / n
        mu_c = (counts * chroma).sum(dim=(-2, -1)) / n
        spread = (1 - (mu_c[:, None, None] / chroma) ** 2).abs()
        sigma_c = torch.sqrt(torch.where(counts > 0, counts * spread, torch.zeros_like(counts)).sum(dim=(-2, -1)) / n)
        return sigma_c, _stretch_contrast(*quantile_pair_of_counts(hist_l, n)), mu_s


def uciqe(x: torch.Tensor, convention: str = "matlab", components: bool = False, backend: str = "auto"):
    """UCIQE of (B, 3, H, W) sRGB in [0, 1] (or uint8) -> (B,) float64; always finite.
    ``backend``: :data:`ruig.metrics.common.BACKENDS` (the C kernel computes ``matlab``).

    >>> import torch
    >>> grey = torch.full((1, 3, 8, 8), 0.5)
    >>> round(float(uciqe(grey)), 4)  # flat: con_l = 1 (stretchlim), no chroma spread
    0.4799
    """
    check_convention("uciqe", convention, UCIQE_CONVENTIONS)
    fast = kernel_levels(x, backend, None if convention == "matlab" else convention)
    if fast is not None:
        sigma_c, con_l, mu_s = _uciqe_matlab_native(*fast)
        value = 0.4680 * sigma_c + 0.2745 * con_l + 0.2576 * mu_s
        return (value, (sigma_c, con_l, mu_s)) if components else value
    q = to_8bit_levels(x)
    lin = _linear(q)
    if convention == "matlab":
        xyz = torch.einsum("ck,bkhw->bchw", srgb_to_xyz_d50_matrix().to(q.device), lin)
        L, a, b = _lab(xyz, WHITE_D50)
        # lab8 encoding, MATLAB rounding (half away from zero; values are >= 0 after clipping)
        L8 = torch.floor((L * 255 / 100).clamp(0, 255) + 0.5).flatten(1)
        a8 = torch.floor((a + 128).clamp(0, 255) + 0.5).flatten(1)
        b8 = torch.floor((b + 128).clamp(0, 255) + 0.5).flatten(1)
        lp, ap, bp = L8 / 255 + EPS, a8 / 255, b8 / 255  # the +128 offset stays (UCIQE.m)
        chroma = torch.sqrt(ap**2 + bp**2)
        mu_s = (chroma / torch.sqrt(chroma**2 + lp**2)).mean(-1)
        mu_c = chroma.mean(-1, keepdim=True)
        sigma_c = torch.sqrt((1 - (mu_c / chroma) ** 2).abs().mean(-1))  # as UCIQE.m computes it
        con_l = _stretch_contrast(*level_quantile_pair(L8))
    else:
        xyz = torch.einsum("ck,bkhw->bchw", torch.tensor(SRGB_TO_XYZ, dtype=q.dtype, device=q.device), lin)
        L, a, b = (v.flatten(1) for v in _lab(xyz, WHITE_D65))
        chroma = torch.sqrt(a**2 + b**2)
        sigma_c = chroma.std(-1, correction=0)
        lo, hi = sorted_quantile_pair(L)
        con_l = hi - lo
        denom = torch.sqrt(chroma**2 + L**2)
        mu_s = torch.where(denom > 0, chroma / torch.where(denom > 0, denom, torch.ones_like(denom)),
                           torch.zeros_like(denom)).mean(-1)
    value = 0.4680 * sigma_c + 0.2745 * con_l + 0.2576 * mu_s
    return (value, (sigma_c, con_l, mu_s)) if components else value
