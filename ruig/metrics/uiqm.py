"""UIQM (Panetta, Gao & Agaian, IEEE J. Oceanic Eng. 2016) in the named conventions of
``docs/metrics.md`` §1: ``paper`` (default), ``funiegan`` and ``xueleichen``
(the uint8 wrap-around port whose scale, about 0.6-0.9, is that of the RUIG paper's Table 1).

UIQM = 0.0282 UICM + 0.2953 UISM + 3.5753 UIConM. Sobel derivatives come from kornia
(``spatial_gradient``, unnormalised, replicate border: for a 3x3 kernel this equals the
half-sample "reflect" border the funiegan reference uses). The trimmed means, block
tilings and PLIP arithmetic exist in no library and are written here.
"""

from __future__ import annotations

import math

import kornia
import torch
import torch.nn.functional as F

from ruig.metrics.common import apply_nan_policy, blocks_crop, check_convention, kernel_levels, to_8bit_levels
from ruig.threads import per_image, torch_single_threaded

UIQM_CONVENTIONS = ("paper", "funiegan", "xueleichen")
CROP_BLOCK_PX = {"paper": 8, "funiegan": 10}  # block side (pixels) of the crop-tiled EME and AMEE
C1, C2, C3 = 0.0282, 0.2953, 3.5753
PLIP_GAMMA = 1026.0


def _sum_of_smallest(counts: torch.Tensor, levels: torch.Tensor, n: int) -> torch.Tensor:
    """Sum of the ``n`` smallest values, from a histogram ``counts`` (B, L) over ``levels`` (L,)."""
    before = torch.cumsum(counts, -1) - counts
    return (levels * (n - before).clamp(0).minimum(counts)).sum(-1)


def _histogram(values: torch.Tensor, step: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Counts (B, L) and levels (L,) of (B, K) values that lie on a grid of spacing ``step``."""
    codes = torch.round(values / step).long()
    low = int(codes.min())
    codes = codes - low
    n_levels = int(codes.max()) + 1
    counts = torch.zeros(values.shape[0], n_levels, dtype=values.dtype, device=values.device)
    counts.scatter_add_(1, codes, torch.ones_like(values))
    levels = (torch.arange(n_levels, device=values.device, dtype=values.dtype) + low) * step
    return counts, levels


def _trimmed_mean(values: torch.Tensor, off_by_one: bool, step: float) -> torch.Tensor:
    """Alpha-trimmed mean, T_L = ceil(0.1 K) low and T_R = floor(0.1 K) high values removed.

    ``values`` (B, K) lie on a grid of spacing ``step`` (8-bit input), so the order
    statistics come exactly from a histogram instead of a sort (O(K)).
    ``off_by_one`` (funiegan): the sum starts one past T_L but the divisor counts it.
    """
    counts, levels = _histogram(values, step)
    return _trimmed_mean_of_counts(counts, levels, values.shape[-1], off_by_one)


def _trimmed_mean_of_counts(counts: torch.Tensor, levels: torch.Tensor, k: int, off_by_one: bool) -> torch.Tensor:
    t_l, t_r = math.ceil(0.1 * k), math.floor(0.1 * k)
    start = t_l + 1 if off_by_one else t_l
    total = _sum_of_smallest(counts, levels, k - t_r) - _sum_of_smallest(counts, levels, start)
    return total / (k - t_l - t_r)


def _uicm_of(mu_rg, mu_yb, var_rg, var_yb) -> torch.Tensor:
    return -0.0268 * torch.sqrt(mu_rg**2 + mu_yb**2) + 0.1586 * torch.sqrt(var_rg + var_yb)


def uicm(q: torch.Tensor, off_by_one: bool) -> torch.Tensor:
    r, g, b = q[:, 0].flatten(1), q[:, 1].flatten(1), q[:, 2].flatten(1)
    rg, yb = r - g, (r + g) / 2 - b
    mu_rg, mu_yb = _trimmed_mean(rg, off_by_one, 1.0), _trimmed_mean(yb, off_by_one, 0.5)
    var_rg = ((rg - mu_rg[:, None]) ** 2).mean(-1)
    var_yb = ((yb - mu_yb[:, None]) ** 2).mean(-1)
    return _uicm_of(mu_rg, mu_yb, var_rg, var_yb)


def _uicm_of_histograms(hist_rg: torch.Tensor, hist_yb: torch.Tensor, k: int, off_by_one: bool) -> torch.Tensor:
    """UICM from the (B, 511) counts of R - G (levels -255..255) and the (B, 1021) counts of
    R + G - 2B (YB = half of it, levels -255..255 in steps of 0.5)."""
    stats = []
    for counts, levels in ((hist_rg.double(), torch.arange(-255, 256, dtype=torch.float64)),
                           (hist_yb.double(), torch.arange(-510, 511, dtype=torch.float64) / 2)):
        mu = _trimmed_mean_of_counts(counts, levels, k, off_by_one)
        stats.append((mu, (counts * (levels - mu[:, None]) ** 2).sum(-1) / k))
    (mu_rg, var_rg), (mu_yb, var_yb) = stats
    return _uicm_of(mu_rg, mu_yb, var_rg, var_yb)


def sobel_levels(q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """kornia's unnormalised Sobel (``spatial_gradient``, replicate border) of 8-bit levels,
    (B, C, H, W) -> (gx, gy), as separable differences of shifted views.

    On integer levels every sum is exact, so this equals kornia's output bit for bit (the
    tests check it); it is written out because kornia's 1-channel convolution runs at
    about 0.2 s per 1280x720 image here in float32 (oneDNN) or float64, the differences
    at 10 ms.
    """
    xp = F.pad(q, (1, 1, 1, 1), mode="replicate")
    d = xp[..., :, 2:] - xp[..., :, :-2]  # (H + 2, W): horizontal differences
    s = xp[..., :, :-2] + 2 * xp[..., :, 1:-1] + xp[..., :, 2:]  # horizontal [1, 2, 1]
    return d[..., :-2, :] + 2 * d[..., 1:-1, :] + d[..., 2:, :], s[..., 2:, :] - s[..., :-2, :]


def _sobel_magnitude(q: torch.Tensor) -> torch.Tensor:
    gx, gy = sobel_levels(q)
    return torch.sqrt(gx**2 + gy**2)


def _eme(edge: torch.Tensor, block: int) -> torch.Tensor:
    """(B, 3, H, W) -> (B, 3): (2 / n) sum ln(max / min) over crop-tiled blocks; 0 where max or min is 0."""
    blocks = blocks_crop(edge, block)
    return _eme_of_extrema(blocks.amax(-1), blocks.amin(-1))


def _eme_of_extrema(mx: torch.Tensor, mn: torch.Tensor) -> torch.Tensor:
    """EME from the block maxima and minima (..., k_r, k_c)."""
    ok = (mx != 0) & (mn != 0)
    term = torch.where(ok, torch.log(mx.clamp_min(1e-300) / mn.clamp_min(1e-300)), torch.zeros_like(mx))
    n = mx.shape[-2] * mx.shape[-1]
    return 2.0 / n * term.sum(dim=(-2, -1))


def uism(q: torch.Tensor, convention: str) -> tuple[torch.Tensor, torch.Tensor]:
    """UISM and a (B,) mask of undefined images (funiegan: a constant channel gives 0/0)."""
    mag = _sobel_magnitude(q)
    undefined = torch.zeros(q.shape[0], dtype=torch.bool, device=q.device)
    if convention == "funiegan":
        peak = mag.amax(dim=(-2, -1), keepdim=True)
        undefined = (peak == 0).flatten(1).any(-1)
        mag = mag * 255.0 / peak.clamp_min(1e-300)
        weights, block = (0.299, 0.587, 0.144), 10  # 0.144 is what ships (§1.1)
    else:
        weights, block = (0.299, 0.587, 0.114), 8
    eme = _eme(mag * q, block)
    return sum(w * eme[:, i] for i, w in enumerate(weights)), undefined


def uiconm(q: torch.Tensor, convention: str) -> torch.Tensor:
    if convention == "funiegan":
        blocks = blocks_crop(q, 10)  # (B, 3, kr, kc, 100): max/min jointly over the channels
        mx, mn = blocks.amax(dim=(1, -1)), blocks.amin(dim=(1, -1))
        top, bot = mx - mn, mx + mn
        ok = (top != 0) & (bot != 0)
        ratio = torch.where(ok, top / torch.where(ok, bot, torch.ones_like(bot)), torch.ones_like(top))
        term = torch.where(ok, ratio * torch.log(ratio), torch.zeros_like(top))
        n = term.shape[-2] * term.shape[-1]
        return -term.sum(dim=(-2, -1)) / n
    y = 0.299 * q[:, 0] + 0.587 * q[:, 1] + 0.114 * q[:, 2]
    blocks = blocks_crop(y, 8)
    return _uiconm_paper_of_extrema(blocks.amax(-1), blocks.amin(-1))


def _uiconm_paper_of_extrema(mx: torch.Tensor, mn: torch.Tensor) -> torch.Tensor:
    """UIConM ``paper`` from the luma's block maxima and minima (B, k_r, k_c)."""
    g = PLIP_GAMMA
    minus = g * (mx - mn) / (g - mn)  # PLIP subtraction (k = gamma)
    plus = mx + mn - mx * mn / g  # PLIP addition
    m = torch.where(plus > 0, minus / torch.where(plus > 0, plus, torch.ones_like(plus)), torch.zeros_like(plus))
    t = torch.where(m > 0, m * torch.log(m.clamp_min(1e-300)), torch.zeros_like(m))
    log_amee = -g * torch.expm1(torch.log1p(-t / g).mean(dim=(-2, -1)))  # PLIP mean of the terms
    return -log_amee


def _blocks_ceil(plane: torch.Tensor, size: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Ceil tiling: per-block (max, min) of (..., H, W) -> (..., k_r, k_c) each; no pixel dropped."""
    h, w = plane.shape[-2:]
    ph, pw = (-h) % size, (-w) % size
    hi = F.pad(plane, (0, pw, 0, ph), value=-math.inf)
    lo = F.pad(plane, (0, pw, 0, ph), value=math.inf)
    return blocks_crop(hi, size).amax(-1), blocks_crop(lo, size).amin(-1)


def _trimmed_stats_xueleichen(values: torch.Tensor, step: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and population variance of s[T .. K-T-1], T = int(0.1 K), via a histogram."""
    k = values.shape[-1]
    t = int(0.1 * k)
    counts, levels = _histogram(values, step)
    n = k - 2 * t
    mean = (_sum_of_smallest(counts, levels, k - t) - _sum_of_smallest(counts, levels, t)) / n
    sq = (_sum_of_smallest(counts, levels**2, k - t) - _sum_of_smallest(counts, levels**2, t)) / n
    return mean, (sq - mean**2).clamp_min(0)


def _uiqm_xueleichen(q: torch.Tensor):
    """§1.3: uint8 wrap-around UICM, uint8-rounded Sobel UISM, negative PLIP UIConM."""
    qi = q.long()
    r, g, b = qi[:, 0].flatten(1), qi[:, 1].flatten(1), qi[:, 2].flatten(1)
    rg = ((r - g) % 256).double()
    yb = ((r + g) % 256).double() / 2 - b.double()
    mu_rg, var_rg = _trimmed_stats_xueleichen(rg, 1.0)
    mu_yb, var_yb = _trimmed_stats_xueleichen(yb, 0.5)
    c1 = -0.0268 * torch.sqrt(mu_rg**2 + mu_yb**2) + 0.1586 * torch.sqrt(var_rg + var_yb)

    grad = kornia.filters.spatial_gradient(q / 255.0, mode="sobel", order=1, normalized=False) / 4  # skimage sobel_h/v
    s = torch.sqrt((grad[:, :, 0] ** 2 + grad[:, :, 1] ** 2) / 2)
    edge = torch.round(q * s)  # half to even, as numpy; ties depend on float order (§A.2)
    mx, mn = _blocks_ceil(edge, 8)
    mx, mn = torch.where(mx == 0, torch.ones_like(mx), mx), torch.where(mn == 0, torch.ones_like(mn), mn)
    eme = 2.0 / (mx.shape[-2] * mx.shape[-1]) * torch.log(mx / mn).sum(dim=(-2, -1))
    c2 = 0.299 * eme[:, 0] + 0.587 * eme[:, 1] + 0.114 * eme[:, 2]

    grey = 0.2125 * q[:, 0] / 255 + 0.7154 * q[:, 1] / 255 + 0.0721 * q[:, 2] / 255
    mx, mn = _blocks_ceil(grey, 8)
    gam = PLIP_GAMMA
    top = gam * (mx - mn) / (gam - mn)
    bot = mx + mn - mx * mn / gam
    black = (top == 0) & (bot == 0)
    m = torch.where(black, torch.zeros_like(top), top / torch.where(bot == 0, torch.ones_like(bot), bot))
    term = torch.where(m != 0, m * torch.log(m.abs().clamp_min(1e-300)), torch.zeros_like(m))
    total = term.sum(dim=(-2, -1))
    c3 = gam - gam * (1 - total / gam) ** (1.0 / (mx.shape[-2] * mx.shape[-1]))
    return c1, c2, c3, black.flatten(1).any(-1)


def _uiqm_paper_native(kern, q8: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``paper`` UICM, UISM and UIConM (B,) each from the C kernel's histograms and block
    extrema (:mod:`ruig.metrics.kernel`), finished by the same functions as the torch code."""
    with torch_single_threaded():
        parts = per_image(lambda img, n_parts: kern.uiqm_paper(img, 8, n_parts), q8)
        hist_rg, hist_yb, emax, emin, ymax, ymin = (torch.stack(p) for p in zip(*parts))
        c1 = _uicm_of_histograms(hist_rg, hist_yb, q8.shape[-2] * q8.shape[-1], off_by_one=False)
        eme = _eme_of_extrema(emax, emin)
        c2 = sum(w * eme[:, i] for i, w in enumerate((0.299, 0.587, 0.114)))
        return c1, c2, _uiconm_paper_of_extrema(ymax, ymin)


def uiqm(x: torch.Tensor, convention: str = "paper", nan_policy: str = "raise", components: bool = False,
         backend: str = "auto"):
    """UIQM of (B, 3, H, W) sRGB in [0, 1] (or uint8) -> (B,) float64.

    Images are quantised to 8 bits first (§0). ``funiegan`` is undefined when a channel
    is constant, ``xueleichen`` when an 8x8 block is entirely black, ``paper`` and
    ``funiegan`` when a side is under their block size (8, 10) (``nan_policy``: ``"raise"`` a
    ValueError, or ``"nan"``); ``paper`` is otherwise always finite. ``components=True`` also
    returns (uicm, uism, uiconm). ``backend``: :data:`ruig.metrics.common.BACKENDS` (the C
    kernel computes ``paper``; both give the same values within 1e-9).

    >>> import torch
    >>> x = torch.rand(2, 3, 40, 48, generator=torch.Generator().manual_seed(0))
    >>> uiqm(x).shape
    torch.Size([2])
    """
    check_convention("uiqm", convention, UIQM_CONVENTIONS)
    block = CROP_BLOCK_PX.get(convention)
    if block and x.dim() == 4 and x.shape[1] == 3 and min(x.shape[-2:]) < block:  # no block: EME is 0/0
        nan = torch.full((x.shape[0],), float("nan"), dtype=torch.float64, device=x.device)
        value = apply_nan_policy(nan, torch.ones_like(nan, dtype=torch.bool), nan_policy,
                                 f"uiqm[{convention}]: undefined, image under {block} px (no {block}x{block} block)")
        return (value, (value, value, value)) if components else value
    fast = kernel_levels(x, backend, None if convention == "paper" else convention)
    if fast is not None:
        c1, c2, c3 = _uiqm_paper_native(*fast)
        value = C1 * c1 + C2 * c2 + C3 * c3
        return (value, (c1, c2, c3)) if components else value
    q = to_8bit_levels(x)
    if convention == "xueleichen":
        c1, c2, c3, undefined = _uiqm_xueleichen(q)
        value = C1 * c1 + C2 * c2 + C3 * c3
        value = apply_nan_policy(value, undefined, nan_policy,
                                 "uiqm[xueleichen]: undefined, an 8x8 block is entirely black (max = min = 0)")
        return (value, (c1, c2, c3)) if components else value
    c1 = uicm(q, off_by_one=convention == "funiegan")
    c2, undefined = uism(q, convention)
    c3 = uiconm(q, convention)
    value = C1 * c1 + C2 * c2 + C3 * c3
    value = apply_nan_policy(value, undefined, nan_policy, f"uiqm[{convention}]: undefined, a colour channel is constant")
    return (value, (c1, c2, c3)) if components else value
