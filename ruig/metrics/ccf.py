"""CCF (Wang et al., Comput. Electr. Eng. 2018) with FADE (Choi, You & Bovik 2015), convention
``matlab`` of ``docs/metrics.md`` §3 (zhenglab/CCF as run under Octave):

    CCF = 0.17593 CI + 0.61759 CONI + 0.33988 (10 - FADE)

The Canny detector inside CONI is Octave's by default (``canny="octave"``, validated against
the reference values) or MATLAB's ``edge(A, 'canny')`` as §3.3.a describes it
(``canny="matlab"``, what the CCF authors ran; MATLAB was not available to validate it, but
on every block of the reference images both variants qualify alike, so CCF is the same).
kornia's Canny differs from both (other smoothing, thresholds and hysteresis), so they are
written here, as are FADE's features, which no library provides. Everything is float64 on
8-bit levels.
"""

from __future__ import annotations

import json
import math
from functools import lru_cache
from importlib import resources

import numpy as np
import torch
import torch.nn.functional as F

from ruig.metrics.common import apply_nan_policy, blocks_crop, check_convention, kernel_levels, to_8bit_levels
from ruig.threads import in_parallel, per_image, torch_single_threaded

CCF_CONVENTIONS = ("matlab",)
CANNY_VARIANTS = ("octave", "matlab")
EDGE_FRACTION = 0.002  # a 64x64 block counts for CONI with more edge pixels than this share
CE_TAU = {"gray": 0.23525015836, "by": 0.22871578982, "rg": 0.05276674287}


def _round_half_away(x: torch.Tensor) -> torch.Tensor:
    return torch.sign(x) * torch.floor(x.abs() + 0.5)


def octave_gray(q: torch.Tensor) -> torch.Tensor:
    """Octave ``rgb2gray`` of 8-bit levels (B, 3, H, W) -> rounded levels (B, H, W) (§A.3)."""
    r, g, b = q[:, 0] / 255, q[:, 1] / 255, q[:, 2] / 255
    return _round_half_away((((0 + 0.298936 * r) + 0.587043 * g) + 0.114021 * b) * 255).clamp(0, 255)


# ------------------------------------------------------------------------------ CI
def colourfulness_index(q: torch.Tensor) -> torch.Tensor:
    """CI with the variance of column variances, as CCF.m computes it (§3.1); (B,)."""
    ell = torch.log(q + 1e-5)
    ell = ell - ell.mean(dim=(-2, -1), keepdim=True)
    rr, gg, bb = ell[:, 0], ell[:, 1], ell[:, 2]
    alpha, beta = rr - gg, 0.5 * (rr + gg) - bb
    mu_a, mu_b = alpha.mean(dim=(-2, -1)), beta.mean(dim=(-2, -1))
    var_a = alpha.var(dim=-2, correction=1).var(dim=-1, correction=1)
    var_b = beta.var(dim=-2, correction=1).var(dim=-1, correction=1)
    return _ci_of(mu_a, mu_b, var_a, var_b)


def _ci_of(mu_a, mu_b, var_a, var_b) -> torch.Tensor:
    return 1000 * (torch.sqrt(var_a + var_b) + 0.3 * torch.sqrt(mu_a**2 + mu_b**2)) / 85.59


# ------------------------------------------------------------------------ Canny
@lru_cache(maxsize=None)
def _octave_gauss16() -> tuple[float, ...]:
    sigma = math.sqrt(2.0)
    taps = [math.exp(-(x * x) / (2 * sigma * sigma)) for x in (k - 7.5 for k in range(16))]
    total = sum(taps)
    return tuple(t / total for t in taps)


def _correlate_1d(x: torch.Tensor, taps, anchor: int, dim: int) -> torch.Tensor:
    """``y[i] = sum_k taps[k] x[i + k - anchor]`` along ``dim`` (-1 or -2), replicate borders."""
    n = len(taps)
    pad = (anchor, n - 1 - anchor)
    xp = F.pad(x.unsqueeze(1), (*pad, 0, 0) if dim == -1 else (0, 0, *pad), mode="replicate").squeeze(1)
    size = x.shape[dim]
    return _ordered_sum((t, xp.narrow(dim, k, size)) for k, t in enumerate(taps))


def _ordered_sum(terms) -> torch.Tensor:
    """``((0 + t0 x0) + t1 x1) + ...`` in the given order, each product rounded before it is
    added (what ``out = out + t * x`` computes), in place: half the allocations and passes.
    The order is part of the convention (docs/metrics.md §A) where ties are compared (Canny) or signs taken (MSCN)."""
    terms = iter(terms)
    t, x = next(terms)
    out = torch.mul(x, t)  # 0 + t0 x0 is t0 x0 exactly
    tmp = torch.empty_like(out)
    for t, x in terms:
        out.add_(torch.mul(x, t, out=tmp))
    return out


def _fused_sum(terms) -> torch.Tensor:
    """``sum t_k x_k`` with fused multiply-adds in place, where the order carries no meaning."""
    terms = iter(terms)
    t, x = next(terms)
    out = torch.mul(x, t)
    for t, x in terms:
        out.add_(x, alpha=t)
    return out


def octave_canny_edges(block: torch.Tensor) -> torch.Tensor:
    """Octave image-package ``edge(A, "canny")`` on (N, h, w) planes -> boolean edges (§3.3.b)."""
    g = _octave_gauss16()
    j = _correlate_1d(_correlate_1d(block, g, 7, -1), g, 7, -2)
    jp = F.pad(j.unsqueeze(1), (1, 1, 1, 1), mode="replicate").squeeze(1)
    jx = (jp[:, 1:-1, :-2] - jp[:, 1:-1, 2:]) / 2
    jy = (jp[:, :-2, 1:-1] - jp[:, 2:, 1:-1]) / 2
    es = torch.sqrt(jx**2 + jy**2)
    peak = es.amax(dim=(-2, -1), keepdim=True)
    es = torch.where(peak > 0, es / torch.where(peak > 0, peak, torch.ones_like(peak)), es)
    phi = math.pi - torch.remainder(torch.atan2(jy, jx) - math.pi, math.pi)
    high = es.mean(dim=(-2, -1), keepdim=True)
    low = 0.4 * high
    # Quantise the orientation: first strict minimum over 0, pi/4, pi/2, 3pi/4 (a running
    # minimum: torch's argmin over a stacked leading axis measured 30x slower here).
    direction, best = torch.zeros_like(phi, dtype=torch.long), None
    for k, d in enumerate((0.0, math.pi / 4, math.pi / 2, 3 * math.pi / 4)):
        delta = phi - d
        dist = torch.where(delta > math.pi / 2, delta - math.pi, delta).abs_()
        if best is None:
            best = dist
        else:
            direction.masked_fill_(dist < best, k)
            best = torch.minimum(best, dist)

    esp = F.pad(es, (1, 1, 1, 1))  # neighbours outside the plane read 0
    h, w = es.shape[-2:]

    def at(di, dj):  # the neighbour at (i + di, j + dj)
        return esp[:, 1 + di : 1 + di + h, 1 + dj : 1 + dj + w]

    across = {0: ((0, 1), (0, -1)), 1: ((-1, 1), (1, -1)), 2: ((-1, 0), (1, 0)), 3: ((-1, -1), (1, 1))}
    kept = torch.zeros_like(es, dtype=torch.bool)
    for k, (a, b) in across.items():
        kept |= (direction == k) & (es > at(*a)) & (es > at(*b))
    kept[:, 0, :] = kept[:, -1, :] = kept[:, :, 0] = kept[:, :, -1] = False  # interior only
    return _hysteresis(kept & (es > low), kept & (es > high), direction)


#: Octave's hysteresis steps: a kept pixel of direction k marks its two neighbours along it.
_ALONG = {0: ((1, 0), (-1, 0)), 1: ((-1, -1), (1, 1)), 2: ((0, 1), (0, -1)), 3: ((-1, 1), (1, -1))}


def _hysteresis(candidate: torch.Tensor, strong: torch.Tensor, direction: torch.Tensor) -> torch.Tensor:
    """Pixels reachable from ``strong`` through ``candidate`` pixels, each step going from a
    reached pixel to one of its two neighbours along its direction, within each plane.

    A breadth-first search over the frontier only (gathers of the newly reached pixels),
    instead of dilating whole planes until nothing changes: the same closure, with work
    proportional to the edges instead of (path length x image size).
    """
    n, h, w = candidate.shape
    wp = w + 2

    def padded(t):  # a one-pixel False/0 frame around each plane keeps steps inside it
        out = torch.zeros((n, h + 2, wp), dtype=t.dtype, device=t.device)
        out[:, 1:-1, 1:-1] = t
        return out.flatten()

    cand, reached, dirs = padded(candidate), padded(strong), padded(direction)
    steps = torch.tensor([[di * wp + dj for di, dj in _ALONG[k]] for k in range(4)], device=dirs.device)
    frontier = reached.nonzero().squeeze(1)
    while frontier.numel():
        nxt = (frontier[:, None] + steps[dirs[frontier]]).flatten()
        nxt = nxt[cand[nxt] & ~reached[nxt]].unique()
        reached[nxt] = True
        frontier = nxt
    return reached.reshape(n, h + 2, wp)[:, 1:-1, 1:-1]


@lru_cache(maxsize=None)
def matlab_canny_taps() -> tuple[tuple[float, ...], tuple[float, ...]]:
    """MATLAB's Gaussian ``g`` and derivative ``d`` taps at x = -6..6 (§3.3.a step 1)."""
    sigma = math.sqrt(2.0)
    g = [math.exp(-(x * x) / (2 * sigma * sigma)) for x in range(-6, 7)]
    total = sum(g)
    g = [v / total for v in g]
    d = [g[1] - g[0]] + [(g[k + 1] - g[k - 1]) / 2 for k in range(1, 12)] + [g[12] - g[11]]
    pos, neg = sum(v for v in d if v > 0), -sum(v for v in d if v < 0)
    d = [v / pos if v > 0 else v / neg if v < 0 else 0.0 for v in d]
    return tuple(g), tuple(d)


def _convolve_1d(x: torch.Tensor, taps, dim: int) -> torch.Tensor:
    """True convolution ``y[j] = sum_x taps[x] x[j - x]`` (x = -6..6, anchor at the centre
    tap) along ``dim`` of (N, h, w) planes, replicate borders."""
    half = len(taps) // 2
    pad = (half, half, 0, 0) if dim == -1 else (0, 0, half, half)
    xp = F.pad(x.unsqueeze(1), pad, mode="replicate").squeeze(1)
    size = x.shape[dim]
    # tap at offset o reads x[j - o], i.e. position (half - o) of the padded axis
    return _ordered_sum((t, xp.narrow(dim, half - o, size)) for o, t in zip(range(-half, half + 1), taps))


def matlab_canny_edges(block: torch.Tensor) -> torch.Tensor:
    """MATLAB ``edge(A, 'canny')`` defaults on (N, h, w) planes -> boolean edges (§3.3.a)."""
    from scipy import ndimage

    g, d = matlab_canny_taps()
    gx = _convolve_1d(_convolve_1d(block, g, -2), d, -1)  # ~ +d/dj
    gy = _convolve_1d(_convolve_1d(block, g, -1), d, -2)  # ~ +d/di
    mag = torch.hypot(gx, gy)
    peak = mag.amax(dim=(-2, -1), keepdim=True)
    mag = torch.where(peak > 0, mag / torch.where(peak > 0, peak, torch.ones_like(peak)), mag)
    n, h, w = mag.shape
    bins = torch.floor(63 * mag + 0.5).long().clamp(0, 63).flatten(1)
    counts = torch.zeros(n, 64, dtype=torch.int64, device=mag.device).scatter_add_(1, bins, torch.ones_like(bins))
    kappa = (torch.cumsum(counts, 1) > 0.7 * h * w).to(torch.int64).argmax(1) + 1  # first bin past 70 %
    high = (kappa.to(mag.dtype) / 64).reshape(n, 1, 1)
    low = 0.4 * high

    mp = F.pad(mag, (1, 1, 1, 1))

    def at(di, dj):  # neighbour (i + di, j + dj); "up" is row - 1
        return mp[:, 1 + di : 1 + di + h, 1 + dj : 1 + dj + w]

    right, left, up, down = at(0, 1), at(0, -1), at(-1, 0), at(1, 0)
    up_right, down_left, up_left, down_right = at(-1, 1), at(1, -1), at(-1, -1), at(1, 1)
    # |gy / gx| and |gx / gy|; a zero denominator only occurs outside the sectors that use it
    tx = (gy / torch.where(gx == 0, torch.ones_like(gx), gx)).abs()
    ty = (gx / torch.where(gy == 0, torch.ones_like(gy), gy)).abs()
    sectors = [
        (((gy <= 0) & (gx > -gy)) | ((gy >= 0) & (gx < -gy)), tx, (right, up_right), (left, down_left)),
        (((gx > 0) & (-gy >= gx)) | ((gx < 0) & (-gy <= gx)), ty, (up, up_right), (down, down_left)),
        (((gx <= 0) & (gx > gy)) | ((gx >= 0) & (gx < gy)), ty, (up, up_left), (down, down_right)),
        (((gy < 0) & (gx <= gy)) | ((gy > 0) & (gx >= gy)), tx, (left, up_left), (right, down_right)),
    ]
    kept = torch.zeros_like(mag, dtype=torch.bool)
    for inside, t, (a1, a2), (b1, b2) in sectors:
        kept |= inside & (mag >= (1 - t) * a1 + t * a2) & (mag >= (1 - t) * b1 + t * b2)
    kept &= mag > low
    kept[:, 0, :] = kept[:, -1, :] = kept[:, :, 0] = kept[:, :, -1] = False  # interior only

    # Hysteresis: 8-connected components of the kept pixels (scipy's labelling, planes apart)
    # that contain a pixel above the high threshold.
    structure = np.zeros((3, 3, 3), dtype=bool)
    structure[1] = True
    labels = torch.from_numpy(ndimage.label(kept.cpu().numpy(), structure=structure)[0]).to(kept.device)
    strong = torch.unique(labels[kept & (mag > high)])
    return torch.isin(labels, strong[strong > 0])


def contrast_index(q: torch.Tensor, canny: str = "octave") -> tuple[torch.Tensor, torch.Tensor]:
    """CONI (§3.2) and a (B,) mask of undefined images (under 64 px or no qualifying block)."""
    gray = octave_gray(q)
    blocks = blocks_crop(gray, 64)  # (B, kr, kc, 4096)
    b, kr, kc, _ = blocks.shape
    if kr * kc == 0:
        return torch.zeros(b, dtype=q.dtype, device=q.device), torch.ones(b, dtype=torch.bool, device=q.device)
    planes = blocks.reshape(-1, 64, 64)
    detect = matlab_canny_edges if canny == "matlab" else octave_canny_edges
    edges = detect(planes).flatten(1).sum(-1).reshape(b, kr * kc)
    return _coni_of_blocks(edges, blocks.reshape(b, kr * kc, -1).std(dim=-1, correction=0))


def _coni_of_blocks(edges: torch.Tensor, rms: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """CONI and its undefined mask from the blocks' edge counts and grey-level spreads (B, n)."""
    qualifies = edges > EDGE_FRACTION * 4096
    coni = (rms * qualifies).sum(-1) / edges.shape[-1]
    return coni, ~qualifies.any(-1)


# ------------------------------------------------------------------------------ FADE
@lru_cache(maxsize=None)
def fade_models() -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
    """FADE's fog-free and foggy MVG models (mu (12,), cov (12, 12)), package data."""
    text = resources.files("ruig.metrics.data").joinpath("fade_models.json").read_text()
    data = json.loads(text)
    return {k: (torch.tensor(data[k]["mu"], dtype=torch.float64).flatten(),
                torch.tensor(data[k]["cov"], dtype=torch.float64)) for k in ("fogfree", "foggy")}


@lru_cache(maxsize=None)
def _gauss7() -> tuple[tuple[float, ...], ...]:
    """FADE's 7x7 window with the reference's summation order (§A.4), as python floats."""
    f = [[math.exp(-((0 + r * r) + c * c) / (2 * (7 / 6) ** 2)) for c in range(-3, 4)] for r in range(-3, 4)]
    total = 0.0
    for c in range(7):
        for r in range(7):
            total += f[r][c]
    f = [[v / total for v in row] for row in f]
    column_sums = []
    for c in range(7):
        acc = 0.0
        for r in range(7):
            acc += f[r][c]
        column_sums.append(acc)
    total = 0.0
    for v in column_sums:
        total += v
    return tuple(tuple(v / total for v in row) for row in f)


#: Where |x - local mean| is below this, the residue is a rounding residue (8-bit levels
#: differ by at least 1, the smallest window weight is 1e-3): its sign needs the chain.
_TIE_LEVELS = 1e-9


def _local_mean_and_square(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """FADE's 7x7 local means of ``x`` and ``x * x`` (B, H, W) each, replicate borders, with
    the values of the reference's explicit multiply-add chain (§A.4: column 6 to 0,
    row 6 to 0 within each, every product rounded before it is added).

    Everywhere the separable form (7 + 7 fused multiply-adds) gives the mean to ~1e-14;
    only where the pixel equals its local mean up to rounding (flat or evenly sloped
    neighbourhoods, whose MSCN sign and variance residue the convention fixes by the summation
    order) are both sums redone as the exact 49-term chain, on those pixels alone.
    """
    w = _gauss7()
    u = [sum(row) for row in w]  # w = u u^T up to rounding: the window is a normalised outer product
    b, h, wd = x.shape
    both = torch.stack([x, x * x], 1)  # (B, 2, H, W)
    xp = F.pad(both, (3, 3, 3, 3), mode="replicate")
    rows = _fused_sum((u[c], xp[..., c : c + wd]) for c in range(7))
    sums = _fused_sum((u[r], rows[..., r : r + h, :]) for r in range(7))
    tie = ((x - sums[:, 0]).abs() < _TIE_LEVELS).flatten()
    if bool(tie.any()):
        k = tie.nonzero().squeeze(1)
        img, pix = k // (h * wd), k % (h * wd)
        base = img * ((h + 6) * (wd + 6)) + (pix // wd) * (wd + 6) + pix % wd  # window corner in xp
        flat = xp.transpose(0, 1).reshape(2, -1)
        exact = torch.zeros((2, k.numel()), dtype=x.dtype, device=x.device)
        tmp = torch.empty_like(exact)
        for c in range(6, -1, -1):
            for r in range(6, -1, -1):
                exact.add_(torch.mul(flat.index_select(1, base + (r * (wd + 6) + c)), w[r][c], out=tmp))
        sums = sums.permute(1, 0, 2, 3).reshape(2, -1)
        sums[:, k] = exact
        sums = sums.reshape(2, b, h, wd).permute(1, 0, 2, 3)
    return sums[:, 0], sums[:, 1]


@lru_cache(maxsize=None)
def ce_taps() -> tuple[float, ...]:
    """Weights for offsets -9..10 of CE.m's 20-tap second-derivative kernel (§3.4 step 2)."""
    sigma = 3.25
    xs = [-9.75 + k for k in range(20)]
    gs = [math.exp(-(x * x) / (2 * sigma * sigma)) for x in xs]
    total = sum(gs)
    gs = [g / total for g in gs]
    d = [(x * x / sigma**4 - 1 / sigma**2) * g for x, g in zip(xs, gs)]
    mean = sum(d) / 20
    d = [v - mean for v in d]
    scale = sum(0.5 * x * x * v for x, v in zip(xs, d))
    d = [v / scale for v in d]
    return tuple(d[10 - o] for o in range(-9, 11))


def _copy_pad_filter(x: torch.Tensor, dim: int) -> torch.Tensor:
    """CE filtering along ``dim`` with copy padding: 10 rows/columns copied in order at each end."""
    n = x.shape[dim]
    head, tail = x.narrow(dim, 0, 10), x.narrow(dim, n - 10, 10)
    xp = torch.cat([head, x, tail], dim)
    # fused multiply-adds: within 1e-14 of the reference's chain
    return _fused_sum((t, xp.narrow(dim, 10 + o, n)) for o, t in zip(range(-9, 11), ce_taps()))


def _contrast_energy(plane: torch.Tensor, tau) -> torch.Tensor:
    """CE.m on planes (..., H, W), ``tau`` a float or broadcastable tensor."""
    z = torch.sqrt(_copy_pad_filter(plane, -1) ** 2 + _copy_pad_filter(plane, -2) ** 2)
    zmax = z.amax(dim=(-2, -1), keepdim=True)
    rn = z * zmax / (z + 0.1 * zmax).clamp_min(1e-300)
    ce = torch.where(rn - tau > 1e-7, rn - tau, torch.zeros_like(rn))
    return torch.where(zmax > 0, ce, torch.zeros_like(ce))


def _var1_masked(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    n = mask.sum(-1).to(values.dtype)
    v = torch.where(mask, values, torch.zeros_like(values))
    mean = v.sum(-1) / n.clamp_min(1)
    ss = torch.where(mask, (values - mean[..., None]) ** 2, torch.zeros_like(values)).sum(-1)
    var = ss / (n - 1).clamp_min(1)
    var = torch.where(n == 1, torch.zeros_like(var), var)
    return torch.where(n == 0, torch.full_like(var, float("nan")), var)


@lru_cache(maxsize=None)
def _plogp_of_counts(device) -> torch.Tensor:
    """``p log2 p`` with p = count / 64 for the 65 possible counts of an 8x8 patch (0 for 0):
    a gather per histogram bin instead of a logarithm."""
    prob = torch.arange(65, dtype=torch.float64) / 64
    return torch.where(prob > 0, prob * torch.log2(prob.clamp_min(1e-300)), torch.zeros_like(prob)).to(device)


def fade(q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """FADE fog density ``D = Df / (Dff + 1)`` (§3.4) and a (B,) undefined mask."""
    b = q.shape[0]
    h, w = 8 * (q.shape[-2] // 8), 8 * (q.shape[-1] // 8)
    if h < 10 or w < 10:
        return torch.full((b,), float("nan"), dtype=q.dtype, device=q.device), torch.ones(b, dtype=torch.bool, device=q.device)
    q = q[..., :h, :w]
    r, g, bl = q[:, 0], q[:, 1], q[:, 2]
    ig = octave_gray(q)
    dark = torch.minimum(torch.minimum(r, g), bl) / 255
    mx, mn = torch.maximum(torch.maximum(r, g), bl), torch.minimum(torch.minimum(r, g), bl)
    sat = torch.where(mx > 0, (mx - mn) / torch.where(mx > 0, mx, torch.ones_like(mx)), torch.zeros_like(mx))
    rg, by = r - g, 0.5 * (r + g) - bl
    mu, mean_square = _local_mean_and_square(ig)
    sigma = torch.sqrt((mean_square - mu * mu).abs())
    mscn = (ig - mu) / (sigma + 1)
    cv = sigma / mu  # 0/0 -> NaN where the neighbourhood is black
    pair = mscn * torch.roll(mscn, shifts=1, dims=-2)  # row i-1, circular over the image
    opponent = torch.stack([0.299 * r + 0.587 * g + 0.114 * bl, 0.5 * r + 0.5 * g - bl, r - g], 1)
    tau = torch.tensor([CE_TAU["gray"], CE_TAU["by"], CE_TAU["rg"]], dtype=q.dtype, device=q.device)
    ce_gray, ce_by, ce_rg = _contrast_energy(opponent, tau.reshape(1, 3, 1, 1)).unbind(1)

    def patches(x):
        return blocks_crop(x, 8).flatten(1, 2)  # (B, P, 64)

    pp = patches(pair)
    igp = patches(ig).long()
    hist = torch.zeros(*igp.shape[:2], 256, dtype=torch.int32, device=q.device)
    hist.scatter_add_(-1, igp, torch.ones_like(igp, dtype=torch.int32))
    entropy = -_plogp_of_counts(q.device).index_select(0, hist.flatten()).reshape(hist.shape).sum(-1)
    rgp, byp = patches(rg), patches(by)
    feats = torch.stack([
        patches(mscn).var(-1, correction=1),
        _var1_masked(pp, pp >= 0),
        _var1_masked(pp, pp <= 0),
        patches(sigma).mean(-1),
        patches(cv).mean(-1),
        patches(ce_gray).mean(-1), patches(ce_by).mean(-1), patches(ce_rg).mean(-1),
        entropy,
        patches(dark).mean(-1),
        patches(sat).mean(-1),
        torch.sqrt(rgp.var(-1, correction=1) + byp.var(-1, correction=1)) + 0.3 * torch.sqrt(rgp.mean(-1) ** 2 + byp.mean(-1) ** 2),
    ], -1)  # (B, P, 12)
    return _fade_density(feats)


@lru_cache(maxsize=None)
def _fade_model_terms(device) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per model (fog-free, foggy): mu (2, 12), cov^-1 (2, 12, 12), 1^T cov^-1 (2, 12), 1^T cov^-1 1 (2,)."""
    models = fade_models()
    nus = torch.stack([models[k][0] for k in ("fogfree", "foggy")]).to(device)
    qinv = torch.stack([torch.linalg.inv(models[k][1]) for k in ("fogfree", "foggy")]).to(device)
    return nus, qinv, qinv.sum(-2), qinv.sum(dim=(-2, -1))


def _fade_density(feats: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """FADE's density and undefined mask (B,) from the (B, P, 12) patch features: both models'
    Mahalanobis distances at once, as batched products."""
    feat = torch.log1p(feats)
    valid = torch.isfinite(feat.sum(-1))  # patches with a NaN (or infinite) feature drop out
    # var1 over the 12 features, written out: torch's var over a last axis this short is ~10x slower
    spread = ((feat - feat.mean(-1, keepdim=True)) ** 2).sum(-1) / 11
    s = torch.where(valid, spread, torch.zeros_like(spread))
    nus, qinv, ones_q, ones_q_ones = _fade_model_terms(feats.device)
    d = nus[:, None, None, :] - feat  # (2, B, P, 12); a patch's NaN stays in its own row, dropped below
    dqd = ((d @ qinv[:, None]) * d).sum(-1)
    oqd = (d @ ones_q[:, None, :, None])[..., 0]
    # Sherman-Morrison form of d ((cov + s 11^T) / 2)^-1 d^T
    m2 = 2 * (dqd - s * oqd**2 / (1 + s * ones_q_ones[:, None, None]))
    dist = torch.where(valid, torch.sqrt(m2.clamp_min(0)), torch.zeros_like(m2)).sum(-1) / valid.sum(-1).clamp_min(1)
    return dist[0] / (dist[1] + 1), ~valid.any(-1)


@lru_cache(maxsize=None)
def _native_tables() -> dict[str, torch.Tensor]:
    """The constants the C kernel reads, float64: ln(level + 1e-5), the three rgb2gray
    products per level, the Canny and FADE windows, CE's taps and thresholds, p log2 p."""
    levels = torch.arange(256, dtype=torch.float64)
    window = _gauss7()
    return {
        "log": torch.log(levels + 1e-5),
        "gray": torch.stack([wt * (levels / 255) for wt in (0.298936, 0.587043, 0.114021)]).contiguous(),
        "gauss16": torch.tensor(_octave_gauss16(), dtype=torch.float64),
        "u7": torch.tensor([sum(row) for row in window], dtype=torch.float64),
        "w49": torch.tensor(window, dtype=torch.float64).contiguous(),
        "ce": torch.tensor(ce_taps(), dtype=torch.float64),
        "tau": torch.tensor([CE_TAU["gray"], CE_TAU["by"], CE_TAU["rg"]], dtype=torch.float64),
        "plogp": _plogp_of_counts(torch.device("cpu")).contiguous(),
    }


def _ccf_parts_native(kern, q8: torch.Tensor):
    """(CI, CONI, FADE) (B,) each and the CONI and FADE undefined masks through the C kernel
    (:mod:`ruig.metrics.kernel`), finished by the same functions as the torch code."""
    with torch_single_threaded():
        b, _, h, w = q8.shape
        tabs = _native_tables()
        with_coni = h >= 64 and w >= 64
        with_fade = 8 * (h // 8) >= 10 and 8 * (w // 8) >= 10

        def one(img, parts):
            # With two threads for the image, CI and CONI run beside FADE, which takes as long
            # alone (1280x720 on a 2-core AMD EPYC: CCF 1.3-1.4x faster than in sequence);
            # in a batch the threads go to the images.
            gray = kern.octave_gray(img, tabs["gray"], parts)

            def ci_coni():
                ci = kern.ccf_ci(img, tabs["log"])
                enough = math.floor(EDGE_FRACTION * 4096) + 1  # the count matters only up to qualifying
                return ci, kern.coni_octave(gray, tabs["gauss16"], enough) if with_coni else None

            def feats():
                return kern.fade_features(img, gray, tabs, _TIE_LEVELS) if with_fade else None

            if parts > 1:
                fade_feats, ci_and_coni = in_parallel([feats, ci_coni])  # this thread takes FADE
                return [ci_and_coni, fade_feats]
            return [ci_coni(), feats()]

        results = per_image(one, q8)
        ci = _ci_of(*torch.stack([r[0][0] for r in results]).unbind(1))
        if with_coni:
            coni, bad_coni = _coni_of_blocks(torch.stack([r[0][1][0] for r in results]),
                                             torch.stack([r[0][1][1] for r in results]))
        else:
            coni, bad_coni = torch.zeros(b, dtype=torch.float64), torch.ones(b, dtype=torch.bool)
        if with_fade:
            density, bad_fade = _fade_density(torch.stack([r[1] for r in results]))
        else:
            density, bad_fade = torch.full((b,), float("nan"), dtype=torch.float64), torch.ones(b, dtype=torch.bool)
        return (ci, coni, density), bad_coni, bad_fade


def ccf(x: torch.Tensor, convention: str = "matlab", canny: str = "octave", nan_policy: str = "raise",
        components: bool = False, backend: str = "auto"):
    """CCF of (B, 3, H, W) sRGB in [0, 1] (or uint8) -> (B,) float64, at the given resolution.

    Undefined (``nan_policy``) when a side is under 64 px or no 64x64 block has edges, or
    FADE has no valid patch. ``components=True`` also returns (CI, CONI, FADE).
    ``backend``: :data:`ruig.metrics.common.BACKENDS` (the C kernel computes Octave's Canny).
    """
    check_convention("ccf", convention, CCF_CONVENTIONS)
    check_convention("ccf canny", canny, CANNY_VARIANTS)
    fast = kernel_levels(x, backend, None if canny == "octave" else f"canny={canny}")
    if fast is not None:
        (ci, coni, density), bad_coni, bad_fade = _ccf_parts_native(*fast)
    else:
        q = to_8bit_levels(x)
        ci = colourfulness_index(q)
        coni, bad_coni = contrast_index(q, canny)
        density, bad_fade = fade(q)
    value = 0.17593 * ci + 0.61759 * coni + 0.33988 * (10 - density)
    value = apply_nan_policy(value, bad_coni | bad_fade, nan_policy,
                             "ccf[matlab]: undefined, image under 64 px, no 64x64 block with edges, or no valid FADE patch")
    return (value, (ci, coni, density)) if components else value
