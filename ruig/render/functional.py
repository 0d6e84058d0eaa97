"""The underwater renderer as pure tensor functions (kornia style).

Pipeline (DESIGN sections 1-2), every stage optional::

    sRGB in-air image --decode--> linear J --physics--> J T(r; d) + k_veil B(r; d)
        --auto exposure--> --white-balance error--> --Poisson-Gaussian noise-->
        --encode--> sRGB --8-bit quantisation--> degraded image

All functions take batches (B, 3, H, W) with per-sample parameters (B,), follow the input's
device and dtype, and are differentiable with respect to the clean image (quantisation
passes gradients straight through).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from functools import lru_cache

import kornia
import torch

from ruig.errors import InvalidParameterError
from ruig.optics.lut import (RANGE_NODES_CAP, Optics, backscatter_at, batch_optics, interp_range, optics_at,
                             range_slopes, transmission_at)

#: NYU Depth v2 colour camera at 640x480: fx, fy, cx, cy (pixels).
NYU_INTRINSICS = (518.8579, 519.46961, 325.58245, 253.73617)


@lru_cache(maxsize=None)
def _decode_table(device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    """kornia's sRGB decode of the 256 8-bit levels."""
    levels = torch.arange(256, dtype=torch.float64).div(255).reshape(1, 1, 1, -1).expand(1, 3, 1, -1)
    return kornia.color.rgb_to_linear_rgb(levels)[0, 0, 0].to(device, dtype)


def srgb_to_linear(image: torch.Tensor) -> torch.Tensor:
    """sRGB-encoded (B, 3, H, W) -> linear RGB (kornia.color).

    uint8 input (levels 0..255) is decoded through a 256-entry table of kornia's conversion:
    the same values, in one gather instead of five passes (measured 8x faster at 640x480).
    """
    if image.dtype == torch.uint8:
        return _decode_table(image.device, torch.float32).index_select(0, image.flatten().int()).reshape(image.shape)
    return kornia.color.rgb_to_linear_rgb(image)


def linear_to_srgb(image: torch.Tensor) -> torch.Tensor:
    """Linear RGB -> sRGB-encoded, clipped to [0, 1] (kornia.color)."""
    return kornia.color.linear_rgb_to_rgb(image.clamp(0.0, 1.0))


def depth_to_range(depth_m: torch.Tensor, intrinsics: torch.Tensor) -> torch.Tensor:
    """z-depth along the optical axis (B, H, W) -> range along each pixel's ray (B, H, W).

    ``intrinsics`` is (B, 4) = fx, fy, cx, cy in pixels of this image;
    r = Z sqrt(1 + ((u - cx)/fx)^2 + ((v - cy)/fy)^2) (DESIGN section 2). Written in this
    separable closed form rather than as the norm of kornia's ``depth_to_3d_v2`` points (the
    same values, which the tests check) because it needs no per-pixel 3-D grid: ~10x faster.
    """
    dtype, device = depth_m.dtype, depth_m.device
    fx, fy, cx, cy = (v[:, None] for v in intrinsics.to(device, dtype).unbind(-1))
    h, w = depth_m.shape[-2:]
    ax = ((torch.arange(w, dtype=dtype, device=device)[None] - cx) / fx) ** 2  # (B, W)
    ay = ((torch.arange(h, dtype=dtype, device=device)[None] - cy) / fy) ** 2  # (B, H)
    return depth_m * torch.sqrt(1 + ay[:, :, None] + ax[:, None, :])


def _check_range(range_m: torch.Tensor) -> torch.Tensor:
    if range_m.dim() == 4:
        range_m = range_m.squeeze(1)
    lo, hi = torch.aminmax(range_m)  # one pass; NaN propagates and fails both comparisons
    if not (bool(lo >= 0) and bool(hi < math.inf)):
        if not torch.isfinite(range_m).all():
            raise InvalidParameterError("range_m contains NaN or Inf; fill or mask depth holes first")
        raise InvalidParameterError("range_m contains negative values")
    return range_m


def reflectance_direct(linear: torch.Tensor, range_m: torch.Tensor, optics: Optics) -> torch.Tensor:
    """Reflectance-aware direct signal D = M(r; d) C J (Mallett & Yuksel 2019 basis).

    ``C = M(0; 0)^-1`` turns the in-air camera colour J into basis weights whose spectrum the
    camera sees as J in air, so r = d = 0 returns J, and a grey J (a flat spectrum, since the
    basis sums to one) reproduces the grey-reflector path J T exactly. Saturated colours
    attenuate with their own spectra (a red object in type I water about twice as fast as
    a white one).
    """
    if optics.reflectance is None:
        raise InvalidParameterError("optics were built without the reflectance matrices (with_mallett=False)")
    m = optics.reflectance  # (B, 3, 3, n)
    # In-air matrix of each sample's camera: M(0; 0) = column 0 of the table at d = 0.
    m0 = optics.reflectance_in_air  # (B, 3, 3)
    weights = torch.linalg.solve(m0.to(linear.dtype), linear.flatten(2))  # (B, 3, HW)
    per_pixel = interp_range(m.flatten(1, 2), range_m, optics.range_step_m)  # (B, 9, H, W)
    per_pixel = per_pixel.unflatten(1, (3, 3)).flatten(3)  # (B, 3, 3, HW)
    return torch.einsum("bckp,bkp->bcp", per_pixel.to(linear.dtype), weights).reshape(linear.shape)


def direct_and_backscatter(linear: torch.Tensor, range_m: torch.Tensor, optics: Optics,
                           reflectance: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """Direct signal ``J T_c(r; d)`` (or the reflectance-aware ``M C J``) and backscatter
    ``B_c(r; d)``, each (B, 3, H, W), from one range lookup."""
    range_m = _check_range(range_m).to(linear.dtype)
    if reflectance:
        return reflectance_direct(linear, range_m, optics), backscatter_at(optics, range_m).to(linear.dtype)
    t, veil = optics_at(optics, range_m)
    return linear * t.to(linear.dtype), veil.to(linear.dtype)


def underwater_linear(linear: torch.Tensor, range_m: torch.Tensor, optics: Optics,
                      k_veil: torch.Tensor | float = 1.0, reflectance: bool = False) -> torch.Tensor:
    """Revised model in linear units: ``J T_c(r; d) + k_veil B_c(r; d)``, (B, 3, H, W).

    ``optics`` comes from :func:`ruig.optics.batch_optics` for the batch's water types,
    cameras and vertical depths; ``range_m`` is (B, H, W) or (B, 1, H, W).
    """
    direct, veil = direct_and_backscatter(linear, range_m, optics, reflectance)
    k = torch.as_tensor(k_veil, dtype=linear.dtype, device=linear.device).reshape(-1, 1, 1, 1)
    return direct + k * veil


#: Range (m) at which the classic model's constant coefficient is taken.
CLASSIC_RANGE_M = 5.0


def constant_coefficient_model(linear: torch.Tensor, range_m: torch.Tensor, optics: Optics,
                               k_veil: torch.Tensor | float = 1.0) -> torch.Tensor:
    """The classic model of earlier synthetic sets (UWCNN style), for ablations:
    ``J t_vertical e^{-beta r} + k_veil b_inf (1 - e^{-beta r})`` with ONE wideband
    coefficient per channel for both terms, whatever the range: beta_D = beta_B = beta_d at
    :data:`CLASSIC_RANGE_M`. The constants come from the batch's own tables (``optics``):
    t_vertical = T(0; d), beta = -ln(T(5 m; d) / T(0; d)) / 5 m. (B, 3, H, W) linear in and
    out; ``range_m`` (B, H, W) in metres, already checked."""
    b = linear.shape[0]
    probe = torch.tensor([0.0, CLASSIC_RANGE_M], device=linear.device).expand(b, 1, 2)
    t = transmission_at(optics, probe).to(linear.dtype)  # (B, 3, 1, 2): T(0; d), T(5 m; d)
    t_vertical = t[..., :1]
    beta = torch.log(t_vertical / t[..., 1:]) / CLASSIC_RANGE_M  # 1/m
    decay = torch.exp(-beta * range_m.to(linear.dtype).unsqueeze(1))
    k = torch.as_tensor(k_veil, dtype=linear.dtype, device=linear.device).reshape(-1, 1, 1, 1)
    return linear * t_vertical * decay + k * optics.b_inf.to(linear.dtype)[..., None, None] * (1 - decay)


# ----------------------------------------------------------------------- camera stages
#: Largest auto-exposure gain: a real camera does not record a black frame at 20 m.
MAX_EXPOSURE_GAIN = 64.0


def auto_exposure(linear: torch.Tensor, target_mean: torch.Tensor, max_gain: float = MAX_EXPOSURE_GAIN) -> torch.Tensor:
    """Scale each image so its mean linear luminance equals ``target_mean`` (B,).

    A real camera does not record a black frame at 20 m; the gain is capped at ``max_gain``.
    """
    lum = kornia.color.rgb_to_grayscale(linear).mean(dim=(1, 2, 3))
    gain = (target_mean.to(linear.dtype) / lum.clamp_min(1e-8)).clamp(max=max_gain)
    return linear * gain.reshape(-1, 1, 1, 1)


def white_balance_error(linear: torch.Tensor, gains: torch.Tensor) -> torch.Tensor:
    """Multiply channels by per-sample gains (B, 3) (mis-set white balance)."""
    return linear * gains.to(linear.dtype).reshape(-1, 3, 1, 1)


#: Length of the bank of standard normals that sensor noise is read from (16 MiB in float32).
NOISE_BANK_SIZE = 1 << 22


@lru_cache(maxsize=None)
def _noise_bank(device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    gen = torch.Generator().manual_seed(0x5EED)
    return torch.randn(NOISE_BANK_SIZE, generator=gen).to(device, dtype)


def standard_normal(n: int, seed: int, device=None, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """``n`` i.i.d. N(0, 1) values for one sample, a function of ``seed`` only (any device).

    Up to half the bank size they are a window of a fixed bank of standard normals,
    starting at an offset given by the seed: drawing fresh normals costs ~4 ns each on a CPU
    (more than the whole physics of a pixel), a window costs nothing. Values within one
    image are independent; two images share values only at shifted positions (about 3
    million distinct windows for a 640x480 frame). Larger images draw from a generator
    seeded with ``seed``.
    """
    device = torch.device("cpu") if device is None else torch.device(device)
    if n <= NOISE_BANK_SIZE // 2:
        start = int(seed) % (NOISE_BANK_SIZE - n + 1)
        return _noise_bank(device, dtype)[start : start + n]
    gen = torch.Generator().manual_seed(int(seed))
    return torch.randn(n, generator=gen, dtype=torch.float32).to(device, dtype)


def sensor_noise(linear: torch.Tensor, shot: torch.Tensor, read: torch.Tensor, seeds: torch.Tensor) -> torch.Tensor:
    """Poisson-Gaussian noise, as the usual heteroscedastic Gaussian approximation:
    ``x + sqrt(shot * x + read^2) * n``, n ~ N(0, 1) from :func:`standard_normal` per sample
    (in C, H, W order)."""
    b, c, h, w = linear.shape
    noise = torch.stack([standard_normal(c * h * w, s, linear.device, linear.dtype) for s in seeds.tolist()])
    noise = noise.reshape(b, c, h, w)
    shot = shot.to(linear.dtype).reshape(-1, 1, 1, 1)
    read = read.to(linear.dtype).reshape(-1, 1, 1, 1)
    sigma = torch.sqrt(shot * linear.clamp_min(0) + read * read)
    return linear + sigma * noise


def medium_field(shape: tuple[int, int, int], sigma: torch.Tensor, seeds: torch.Tensor, cells: int = 4,
                 dtype: torch.dtype = torch.float32, device=None) -> torch.Tensor:
    """A smooth, mean-one random field (B, H, W) that scales the attenuation per pixel.

    Log-normal: ``exp(sigma g - sigma^2 / 2)`` with g a unit-variance Gaussian field drawn on a
    (cells + 1)^2 grid from each sample's seed and upsampled bicubically. Scaling a and b
    (hence c) by s along a line of sight equals scaling its range by s in both the direct
    and the backscatter term, so the renderer applies the field to the range.
    """
    b, h, w = shape
    grids = []
    for seed in seeds.tolist():
        gen = torch.Generator().manual_seed(int(seed))
        grids.append(torch.randn(1, cells + 1, cells + 1, generator=gen, dtype=torch.float64))
    g = torch.nn.functional.interpolate(torch.stack(grids), (h, w), mode="bicubic", align_corners=True)[:, 0]
    g = (g - g.mean(dim=(-2, -1), keepdim=True)) / g.std(dim=(-2, -1), keepdim=True).clamp_min(1e-12)
    s = sigma.to(torch.float64).reshape(-1, 1, 1)
    return torch.exp(s * g - s * s / 2).to(device=device, dtype=dtype)


FORWARD_SCATTER_SIGMAS_PX = (0.0, 0.75, 1.5, 3.0, 6.0)


def forward_scatter(direct: torch.Tensor, range_m: torch.Tensor, px_per_m: torch.Tensor) -> torch.Tensor:
    """Range-dependent blur of the direct signal (forward scattering, as STSR models it).

    Each pixel's blur is a Gaussian of ``px_per_m * range`` pixels (capped at 6 px), blended
    linearly between copies blurred by kornia at a few fixed widths.
    """
    sigma = (px_per_m.to(direct.dtype).reshape(-1, 1, 1) * range_m).clamp(0, FORWARD_SCATTER_SIGMAS_PX[-1])
    levels = [direct]
    for s in FORWARD_SCATTER_SIGMAS_PX[1:]:
        k = 2 * math.ceil(3 * s) + 1
        levels.append(kornia.filters.gaussian_blur2d(direct, (k, k), (s, s), border_type="reflect"))
    out = torch.zeros_like(direct)
    for i in range(len(FORWARD_SCATTER_SIGMAS_PX) - 1):
        lo, hi = FORWARD_SCATTER_SIGMAS_PX[i], FORWARD_SCATTER_SIGMAS_PX[i + 1]
        inside = ((sigma >= lo) & ((sigma < hi) | (hi == FORWARD_SCATTER_SIGMAS_PX[-1]))).unsqueeze(1)
        w = ((sigma - lo) / (hi - lo)).clamp(0, 1).unsqueeze(1)
        out = torch.where(inside, torch.lerp(levels[i], levels[i + 1], w), out)
    return out


def quantize_8bit(image: torch.Tensor) -> torch.Tensor:
    """Round to 1/255 steps; the gradient passes straight through."""
    q = torch.round(image.clamp(0, 1) * 255.0) / 255.0
    return image + (q - image).detach()


#: Cells of linear [0, 1] in the table that encodes and quantises in one gather.
ENCODE_TABLE_SIZE = 1 << 17


@lru_cache(maxsize=None)
def _encode_table(device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    """``round(255 srgb(x)) / 255`` (kornia's encode) at the centres of the cells
    ``[i, i + 1) / ENCODE_TABLE_SIZE`` of linear values, i = 0..ENCODE_TABLE_SIZE."""
    n = ENCODE_TABLE_SIZE
    x = ((torch.arange(n + 1, dtype=torch.float64) + 0.5) / n).clamp(max=1.0)
    enc = kornia.color.linear_rgb_to_rgb(x.reshape(1, 1, 1, -1).expand(1, 3, 1, -1))[0, 0, 0]
    return (torch.round(enc * 255.0) / 255.0).to(device, dtype)


def encode_quantize(linear: torch.Tensor) -> torch.Tensor:
    """Linear -> 8-bit sRGB levels / 255 through one table gather (no gradient).

    Equal to ``quantize_8bit(linear_to_srgb(x))`` except for values within half a table
    cell (3.8e-6 in linear units) of a level boundary, which may land one level off
    (about 0.1 % of the values of a rendered image): 6x faster than encoding with pow.
    """
    return _encode_scaled(linear * ENCODE_TABLE_SIZE)


def _encode_scaled(scaled: torch.Tensor, table: torch.Tensor | None = None) -> torch.Tensor:
    """:func:`encode_quantize` of ``scaled / ENCODE_TABLE_SIZE``; clamps ``scaled`` in place."""
    table = _encode_table(scaled.device, scaled.dtype) if table is None else table
    return table.index_select(0, scaled.clamp_(0, ENCODE_TABLE_SIZE).to(torch.int32).reshape(-1)).reshape(scaled.shape)


def _render_grey(clean: torch.Tensor, r: torch.Tensor, params: RenderParams, stages: Stages,
                 optics: Optics, compiled: bool = False, kern=None) -> torch.Tensor:
    """:func:`render` for grey reflectors in uniform water, on (B, C, H*W) views; ``r`` is the
    range (B, H, W) in metres, checked unless ``kern`` (the fused C kernel) is given, which
    checks it itself.

    The same model in fewer passes over memory than the composition of the stage
    functions: one gather fetches T, k B/r and their slopes to the next range node for the
    three channels; exposure, white balance and the noise scale fold into per-sample
    factors; with quantisation on (and no gradient wanted), encoding and quantising is one
    gather (:func:`encode_quantize`). ``kern`` does all of it in one call per sample
    (:mod:`ruig.render.native`); ``compiled`` runs the per-pixel part through
    ``torch.compile`` instead (fused loops).
    """
    b, _, h, w = clean.shape
    no_grad = not (torch.is_grad_enabled() and clean.requires_grad)
    table_encode = stages.decode_srgb and stages.quantize and no_grad
    # With the table encode, outputs are in table cells (linear * ENCODE_TABLE_SIZE): the
    # factor rides on the gains and the noise levels instead of costing a pass.
    encode_scale = float(ENCODE_TABLE_SIZE) if table_encode else 1.0
    if kern is not None:
        x = _render_grey_native(kern, clean, r, params, stages, optics, encode_scale, table_encode)
    else:
        x = _render_grey_torch(clean, r, params, stages, optics, compiled, encode_scale, table_encode)
    x = x.reshape(b, 3, h, w)
    if table_encode:
        return x
    x = linear_to_srgb(x) if stages.decode_srgb else x.clamp(0, 1)
    return quantize_8bit(x) if stages.quantize else x


def _decode_for(clean: torch.Tensor, stages: Stages, dtype: torch.dtype) -> torch.Tensor | None:
    """The 256-entry table that uint8 ``clean`` levels go through (sRGB decode or /255), or
    None for float input."""
    if clean.dtype != torch.uint8:
        return None
    if stages.decode_srgb:
        return _decode_table(clean.device, dtype)
    return torch.arange(256, device=clean.device, dtype=dtype) / 255


def _render_grey_native(kern, clean, r, params: RenderParams, stages: Stages, optics: Optics, encode_scale: float,
                        table_encode: bool) -> torch.Tensor:
    """The per-pixel part of :func:`_render_grey` through the fused C kernel, (B, 3, P);
    per-sample values go in as plain floats (each a float32 value, as the torch code uses)."""
    b, _, h, w = clean.shape
    p = h * w
    decode = _decode_for(clean, stages, torch.float32)
    if decode is not None:
        if h > 1 and clean.stride(2) != w * clean.stride(3):
            clean = clean.contiguous()  # H and W must collapse to one pixel stride
    else:
        clean = (srgb_to_linear(clean) if stages.decode_srgb else clean).reshape(b, 3, p).contiguous()
    f32 = torch.float32
    steps = optics.range_step_m.tolist()
    k_veil = params.k_veil.to(f32).tolist()
    b_inf = optics.b_inf.to(f32).tolist()
    target = params.exposure_target.to(f32).tolist() if stages.exposure else [None] * b
    wb = params.wb_gains.to(f32).tolist() if stages.white_balance else [[1.0, 1.0, 1.0]] * b
    noise = None
    shot, read_var = [0.0] * b, [0.0] * b
    if stages.noise:
        shot = [v * encode_scale for v in params.noise_shot.to(f32).tolist()]  # exact: the scale is 1 or 2^17
        read_var = [(v * encode_scale) ** 2 for v in params.noise_read.to(f32).tolist()]  # float32's square once rounded
        noise = [standard_normal(3 * p, s) for s in params.noise_seed.tolist()]
    scalars = [{"nodes_per_m": 1.0 / steps[i], "k_veil": k_veil[i], "b_inf": b_inf[i], "scale": encode_scale,
                "exposure_target": target[i], "wb_gains": wb[i], "noise_shot": shot[i], "noise_read_var": read_var[i]}
               for i in range(b)]
    x = kern.render(clean, decode, r.reshape(b, p).to(f32).contiguous(), optics.transmission.to(f32).contiguous(),
                    optics.backscatter_per_m.to(f32).contiguous(), scalars, noise,
                    _encode_table(clean.device, f32) if table_encode else None)
    if x is None:
        _check_range(r)  # raises, naming the problem
    return x


def _render_grey_torch(clean, r, params: RenderParams, stages: Stages, optics: Optics, compiled: bool,
                       encode_scale: float, table_encode: bool) -> torch.Tensor:
    """The per-pixel part of :func:`_render_grey` in torch (eager or compiled), (B, 3, P)."""
    b, _, h, w = clean.shape
    p = h * w
    dev = clean.device
    dtype = torch.float64 if clean.dtype == torch.float64 else torch.float32
    decode = _decode_for(clean, stages, dtype)
    if decode is None:
        clean = (srgb_to_linear(clean) if stages.decode_srgb else clean).reshape(b, 3, p)
    r = r.to(dev, dtype).reshape(b, 1, p)
    k = params.k_veil.to(dev, dtype).reshape(-1, 1, 1)
    t, kb = optics.transmission.to(dtype), optics.backscatter_per_m.to(dtype) * k  # (B, 3, n) each
    veil_limit = optics.b_inf.to(dev, dtype)[..., None] * k  # k_veil b_inf (B, 3, 1), linear units
    target = params.exposure_target.to(dev, dtype) if stages.exposure else None
    wb = params.wb_gains.to(dev, dtype).reshape(-1, 3, 1) if stages.white_balance else None
    shot = read_var = noise = None
    if stages.noise:
        shot = params.noise_shot.to(dev, dtype).reshape(-1, 1, 1) * encode_scale
        read_var = (params.noise_read.to(dev, dtype) * encode_scale).square().reshape(-1, 1, 1)
        noise = [standard_normal(3 * p, s, dev, dtype) for s in params.noise_seed.tolist()]
        noise = (noise[0][None] if b == 1 else torch.stack(noise)).reshape(b, 3, p)
    encode = _encode_table(dev, dtype) if table_encode else None
    if clean.dtype == torch.uint8:
        clean = clean.contiguous()  # (e.g. a permuted H, W, 3 array): one small copy, then plain loops
    tb = torch.cat([t, kb], 1)  # (B, 6, n)
    table = torch.cat([tb, range_slopes(tb)], 1)  # (B, 12, n)
    if compiled:  # one table length for every water type: one compiled kernel per image shape
        table = torch.nn.functional.pad(table, (0, RANGE_NODES_CAP - table.shape[-1]), mode="replicate")
    nodes_per_m = 1.0 / optics.range_step_m.to(dev, dtype).reshape(-1, 1, 1)
    args = (clean, r, decode, table, nodes_per_m, veil_limit, target, wb, shot, read_var, noise, encode,
            encode_scale)
    if not compiled:
        return _grey_pixels(*args)
    from torch._dynamo.exc import BackendCompilerFailed

    try:
        return _compiled_grey_pixels()(*args)
    except BackendCompilerFailed as err:  # inductor needs a C++ toolchain; say so in one line
        first = (str(err).strip().splitlines() or [err.__class__.__name__])[0]
        raise InvalidParameterError(f"compiled rendering failed (torch.compile needs a working C++ compiler): {first}") from err


def _camera_gains(mean: torch.Tensor | None, target, wb, encode_scale: float, like: torch.Tensor) -> torch.Tensor:
    """Per-sample, per-channel gains (B, 3, 1): ``encode_scale`` x auto-exposure (mean linear
    luminance of ``mean`` (B, 3) brought to ``target``, capped at MAX_EXPOSURE_GAIN) x the
    white-balance gains ``wb`` (B, 3, 1); ``None`` switches a factor off. ``like`` (B, 3, 1)
    gives dtype and device. ``ruig_grey_render`` in ``grey_kernel.c`` computes the same gains
    in C for the fused kernel (the kernel-against-torch tests hold the two equal)."""
    gain = torch.full_like(like, encode_scale)
    if target is not None:
        lum = 0.299 * mean[:, 0] + 0.587 * mean[:, 1] + 0.114 * mean[:, 2]  # kornia.color.rgb_to_grayscale's weights
        gain = gain * (target / lum.clamp_min(1e-8)).clamp(max=MAX_EXPOSURE_GAIN).reshape(-1, 1, 1)
    if wb is not None:
        gain = gain * wb
    return gain


def _grey_pixels(clean, r, decode, table, nodes_per_m, veil_limit, target, wb, shot, read_var, noise, encode,
                 encode_scale: float) -> torch.Tensor:
    """Per-pixel part of :func:`_render_grey`, (B, 3, P) out; ``None`` switches a stage off.

    ``clean`` is uint8 levels (B, 3, H, W) with ``decode`` their table, or linear (B, 3, P)
    with ``decode`` None; ``r`` (B, 1, P) metres; ``table`` (B, 12, n) of T, k B/r and their
    slopes per node; ``shot`` and ``read_var`` are the noise parameters in output units
    (times ``encode_scale`` and its square).
    """
    b = r.shape[0]
    lin = clean if decode is None else decode.index_select(0, clean.reshape(-1).to(torch.int32)).reshape(b, 3, -1)
    pos = (r * nodes_per_m).clamp_(0, table.shape[-1] - 1)
    i0 = pos.to(torch.int32)
    frac = pos - i0
    rows = (table[0].index_select(1, i0[0, 0])[None] if b == 1
            else torch.stack([table[i].index_select(1, i0[i, 0]) for i in range(b)]))
    vals = torch.addcmul(rows[:, :6], rows[:, 6:], frac)
    x = torch.addcmul(torch.minimum(vals[:, 3:] * r, veil_limit), lin, vals[:, :3])
    gain = _camera_gains(x.mean(2) if target is not None else None, target, wb, encode_scale, veil_limit)
    if noise is not None:
        sigma = torch.addcmul(read_var, x, gain * shot).sqrt_()
        x = torch.addcmul(x * gain, sigma, noise)
    elif target is not None or wb is not None or encode_scale != 1.0:
        x = x * gain
    return x if encode is None else _encode_scaled(x, encode)


@lru_cache(maxsize=None)
def _compiled_grey_pixels():
    return torch.compile(_grey_pixels, dynamic=False)


# ----------------------------------------------------------------------------- pipeline
@dataclass
class RenderParams:
    """Per-sample parameters of one batch (every tensor has length B).

    ``water`` and ``camera`` are lists of names; ``exposure_target`` is the mean linear
    luminance after auto-exposure; ``wb_gains`` (B, 3); ``noise_shot``/``noise_read`` in
    linear units; ``noise_seed`` int64; ``medium_sigma``/``medium_seed`` the log-std and
    seed of the nonuniform-medium field (None: uniform water).
    """

    water: list[str]
    camera: list[str]
    depth_m: torch.Tensor
    k_veil: torch.Tensor
    exposure_target: torch.Tensor
    wb_gains: torch.Tensor
    noise_shot: torch.Tensor
    noise_read: torch.Tensor
    noise_seed: torch.Tensor
    medium_sigma: torch.Tensor | None = None
    medium_seed: torch.Tensor | None = None
    forward_scatter_px_per_m: torch.Tensor | None = None

    @classmethod
    def plain(cls, water: Sequence[str], depth_m, camera: Sequence[str] | str = "nikon_d90") -> "RenderParams":
        """Physics only: k_veil 1 and neutral camera parameters."""
        depth = torch.as_tensor(depth_m, dtype=torch.float64).reshape(-1)
        b = depth.shape[0]
        cams = [camera] * b if isinstance(camera, str) else list(camera)
        return cls(list(water), cams, depth, torch.ones(b), torch.full((b,), 0.18), torch.ones(b, 3),
                   torch.zeros(b), torch.zeros(b), torch.zeros(b, dtype=torch.int64))

    @classmethod
    def collate(cls, items: Sequence[dict]) -> "RenderParams":
        """Stack per-sample parameter dicts (as the dataset returns them) into a batch."""
        def t(key, dtype=torch.float32):
            return torch.tensor([it[key] for it in items], dtype=dtype)
        out = cls([it["water"] for it in items], [it["camera"] for it in items], t("depth_m", torch.float64),
                  t("k_veil"), t("exposure_target"), t("wb_gains"), t("noise_shot"), t("noise_read"),
                  t("noise_seed", torch.int64))
        if all("medium_sigma" in it for it in items):
            out.medium_sigma, out.medium_seed = t("medium_sigma"), t("medium_seed", torch.int64)
        if all("forward_scatter_px_per_m" in it for it in items):
            out.forward_scatter_px_per_m = t("forward_scatter_px_per_m")
        return out

    def to_dicts(self) -> list[dict]:
        """Inverse of :meth:`collate`: plain per-sample values (for logs and manifests)."""
        out = []
        for i in range(len(self.water)):
            d = {}
            for f in fields(self):
                if getattr(self, f.name) is None:
                    continue
                v = getattr(self, f.name)[i]
                d[f.name] = v.tolist() if isinstance(v, torch.Tensor) else v
            out.append(d)
        return out


@dataclass(frozen=True)
class Stages:
    """Switches of the optional stages. ``Stages.physics_only()`` is the plain path."""

    decode_srgb: bool = True
    reflectance: bool = False
    nonuniform_medium: bool = False
    forward_scatter: bool = False
    exposure: bool = True
    white_balance: bool = True
    noise: bool = True
    quantize: bool = True
    #: The classic constant-coefficient model instead of the revised one (ablations only).
    classic: bool = False

    @classmethod
    def physics_only(cls) -> "Stages":
        return cls(exposure=False, white_balance=False, noise=False, quantize=False)


def _grey_kernel(clean: torch.Tensor):
    """The fused C kernel where it serves this render: float32 or uint8 images on the CPU, no
    gradient wanted, and the kernel built (None otherwise)."""
    if clean.device.type != "cpu" or clean.dtype not in (torch.uint8, torch.float32):
        return None
    if torch.is_grad_enabled() and clean.requires_grad:
        return None
    from ruig.render import native

    return native.kernel()


def render(clean: torch.Tensor, range_m: torch.Tensor, params: RenderParams, stages: Stages = Stages(),
           optics: Optics | None = None, compiled: bool = False) -> torch.Tensor:
    """Render underwater versions of sRGB images ``clean`` (B, 3, H, W) at ``range_m``.

    ``clean`` is float in [0, 1] or uint8 levels (decoded through a table, faster).

    Returns sRGB (B, 3, H, W) in [0, 1] (linear when ``decode_srgb`` is off).
    ``optics`` may be passed to reuse the per-sample tables. ``compiled=True`` runs the
    per-pixel work of the grey-reflector path (no reflectance mode, no forward scattering)
    through ``torch.compile``, after a first call that compiles for several seconds (per
    process and input shape). On the CPU the default is faster still: float32 renders
    without gradients use the fused C kernel of :mod:`ruig.render.native` (built once per
    machine; the torch code where no C compiler is found or ``RUIG_NATIVE=0``). Every path
    gives the same images except for rare values one 8-bit level apart.
    """
    if clean.dim() != 4 or clean.shape[1] != 3:
        raise InvalidParameterError(f"clean must be (B, 3, H, W), got {tuple(clean.shape)}")
    b, _, h, w = clean.shape
    if tuple(range_m.shape) not in ((b, h, w), (b, 1, h, w)):
        raise InvalidParameterError(f"range_m must be (B, H, W) = {(b, h, w)} as clean {tuple(clean.shape)}, "
                                    f"got {tuple(range_m.shape)}")
    if len(params.water) != b:
        raise InvalidParameterError(f"params hold {len(params.water)} samples, clean {b}")
    if optics is None:
        optics = batch_optics(params.water, params.camera, params.depth_m, with_mallett=stages.reflectance,
                              dtype=torch.float64 if clean.dtype == torch.float64 else torch.float32,
                              device=clean.device)
    if stages.classic and (stages.reflectance or stages.forward_scatter):
        raise InvalidParameterError("Stages(classic=True) is the constant-coefficient model alone; it does not "
                                    "combine with reflectance or forward_scatter")
    grey = not (stages.reflectance or stages.forward_scatter or stages.classic)
    kern = _grey_kernel(clean) if grey and not compiled else None
    range_m = range_m.to(clean.device)
    range_m = range_m.squeeze(1) if range_m.dim() == 4 else range_m  # (B, H, W)
    if kern is None:  # the kernel checks the range in its own pass
        range_m = _check_range(range_m)
    if stages.nonuniform_medium and params.medium_sigma is not None:  # positive, finite: keeps what the check finds
        range_m = range_m * medium_field(tuple(range_m.shape), params.medium_sigma, params.medium_seed,
                                         dtype=range_m.dtype, device=range_m.device)
    if grey:
        return _render_grey(clean, range_m, params, stages, optics, compiled, kern)
    if not stages.decode_srgb and clean.dtype == torch.uint8:
        clean = clean.float() / 255.0
    x = srgb_to_linear(clean) if stages.decode_srgb else clean
    if stages.classic:
        x = constant_coefficient_model(x, range_m, optics, params.k_veil.to(clean.device))
    elif stages.forward_scatter and params.forward_scatter_px_per_m is not None:
        direct, veil = direct_and_backscatter(x, range_m, optics, stages.reflectance)
        direct = forward_scatter(direct, range_m.to(x.dtype), params.forward_scatter_px_per_m.to(clean.device))
        x = direct + params.k_veil.to(clean.device, x.dtype).reshape(-1, 1, 1, 1) * veil
    else:
        x = underwater_linear(x, range_m, optics, params.k_veil.to(clean.device), stages.reflectance)
    if stages.exposure:
        x = auto_exposure(x, params.exposure_target.to(clean.device))
    if stages.white_balance:
        x = white_balance_error(x, params.wb_gains.to(clean.device))
    if stages.noise:
        x = sensor_noise(x, params.noise_shot.to(clean.device), params.noise_read.to(clean.device), params.noise_seed)
    x = linear_to_srgb(x) if stages.decode_srgb else x.clamp(0, 1)
    if stages.quantize:
        x = quantize_8bit(x)
    return x


def render_one(clean: torch.Tensor, range_m: torch.Tensor, *, water: str, depth_m: float,
               camera: str = "nikon_d90") -> torch.Tensor:
    """One sRGB image (3, H, W) in [0, 1] at ranges (H, W) or (1, H, W) -> underwater sRGB
    (3, H, W), with k_veil = 1 and every camera stage off (DESIGN section 4).

    >>> import torch
    >>> img = torch.full((3, 4, 4), 0.5)
    >>> out = render_one(img, torch.zeros(4, 4), water="I", depth_m=0.0)
    >>> bool(torch.allclose(out, img, atol=1e-5))
    True
    """
    if clean.dim() != 3 or clean.shape[0] != 3:
        raise InvalidParameterError(f"clean must be (3, H, W), got {tuple(clean.shape)}")
    r = range_m.reshape(1, *clean.shape[1:])
    params = RenderParams.plain([water], [float(depth_m)], camera)
    if params.depth_m.lt(0).any() or not torch.isfinite(params.depth_m).all():
        raise InvalidParameterError(f"depth_m must be finite and >= 0, got {depth_m!r}")
    return render(clean[None], r, params, Stages.physics_only())[0]
