"""The underwater renderer as pure tensor functions (kornia style).

Pipeline (the revised model; README, "Physics in one paragraph"), every stage optional::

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
from dataclasses import MISSING, dataclass, field, fields
from functools import lru_cache

import kornia
import torch

from ruig.errors import InvalidParameterError
from ruig.optics.lut import RangeTables, backscatter_at, batch_optics, interp_range, optics_at, transmission_at

#: NYU Depth v2 colour camera at 640x480: fx, fy, cx, cy (pixels).
NYU_INTRINSICS = (518.8579, 519.46961, 325.58245, 253.73617)


@lru_cache(maxsize=None)
def _decode_table(device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    """:func:`srgb_to_linear` of the 256 8-bit levels."""
    levels = torch.arange(256, dtype=torch.float64).div(255).reshape(1, 1, 1, -1).expand(1, 3, 1, -1)
    return srgb_to_linear(levels)[0, 0, 0].to(device, dtype)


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
    r = Z sqrt(1 + ((u - cx)/fx)^2 + ((v - cy)/fy)^2). Written in this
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


def reflectance_direct(linear: torch.Tensor, range_m: torch.Tensor, optics: RangeTables) -> torch.Tensor:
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


def direct_and_backscatter(linear: torch.Tensor, range_m: torch.Tensor, optics: RangeTables,
                           reflectance: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """Direct signal ``J T_c(r; d)`` (or the reflectance-aware ``M C J``) and backscatter
    ``B_c(r; d)``, each (B, 3, H, W), from one range lookup."""
    range_m = _check_range(range_m).to(linear.dtype)
    if reflectance:
        return reflectance_direct(linear, range_m, optics), backscatter_at(optics, range_m).to(linear.dtype)
    t, veil = optics_at(optics, range_m)
    return linear * t.to(linear.dtype), veil.to(linear.dtype)


def underwater_linear(linear: torch.Tensor, range_m: torch.Tensor, optics: RangeTables,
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


def constant_coefficient_model(linear: torch.Tensor, range_m: torch.Tensor, optics: RangeTables,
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



# ----------------------------------------------------------------------- artificial light
#: Range (m) inside which a lamp's light no longer grows as 1/r^2: a lamp's beam is no point
#: source, and a subject closer than this fills the frame with its own glare.
LAMP_NEAR_M = 0.5


def lamp_direct(linear: torch.Tensor, range_m: torch.Tensor, surface: RangeTables,
                reflectance: bool = False) -> torch.Tensor:
    """The signal (B, 3, H, W) of a lamp at the camera (an ROV's or a diver's video light):
    its light travels to the subject and back, ``2 r`` of water, and falls off with the
    square of the range, ``J T_c(2r; 0) / max(r, LAMP_NEAR_M)^2``. ``surface`` holds the
    range tables at vertical depth 0 (:func:`ruig.optics.batch_optics`), whose illuminant
    is D65 unattenuated: a lamp of daylight's spectrum, as white LED video lights are near,
    that no depth of water above tints. ``reflectance``: the Mallett-basis direct signal
    (:func:`reflectance_direct`) along the same ``2 r``. The lamp's own backscatter is left
    out: lamps sit apart from the lens (on arms, on an ROV's frame) so that it stays small
    next to the subject's return.
    """
    range_m = range_m.to(linear.dtype)
    there_and_back = 2.0 * range_m
    if reflectance:
        signal = reflectance_direct(linear, there_and_back, surface)
    else:
        signal = linear * transmission_at(surface, there_and_back).to(linear.dtype)
    return signal / range_m.clamp_min(LAMP_NEAR_M).square().unsqueeze(1)


def grey_mean(linear: torch.Tensor) -> torch.Tensor:
    """Mean linear grey level (B,) of each image, with :func:`camera_gains`' BT.601 weights."""
    return kornia.color.rgb_to_grayscale(linear.mean(dim=(2, 3))[:, :, None, None])[:, 0, 0, 0]


def lamp_weights(ambient: torch.Tensor, lamp: torch.Tensor, share: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-sample weights (B, 1, 1, 1) of the daylight image ``ambient`` and the lamp's
    ``lamp`` in ``w_a ambient + w_l lamp``: the lamp gives ``share`` (0-1) of the mean grey
    level and the sum keeps the daylight image's mean (the exposure stage sets the level)."""
    share = share.to(ambient.dtype).reshape(-1, 1, 1, 1)
    m_a = grey_mean(ambient).reshape(-1, 1, 1, 1)
    m_l = grey_mean(lamp).reshape(-1, 1, 1, 1).clamp_min(1e-12)
    return 1.0 - share, share * m_a / m_l


def lamp_lit(linear: torch.Tensor, ambient: torch.Tensor, range_m: torch.Tensor, params: "RenderParams",
             stages: "Stages") -> tuple[torch.Tensor, torch.Tensor]:
    """``ambient`` (the daylight render of ``linear``) lit also by a lamp at the camera
    (:func:`lamp_direct`) with ``params.lamp_share`` of the light, and the weight (B, 1, 1, 1)
    that the daylight (its veiling light included) keeps. A share of 0 returns ``ambient``."""
    # the per-sample tables at the surface: the lamp's light, untinted by the water above
    surface = batch_optics(params.water, params.camera, torch.zeros(len(params.water), dtype=torch.float64),
                           with_mallett=stages.reflectance,
                           dtype=torch.float64 if linear.dtype == torch.float64 else torch.float32,
                           device=linear.device)
    lamp = lamp_direct(linear, range_m, surface, stages.reflectance)
    w_a, w_l = lamp_weights(ambient, lamp, params.lamp_share.to(linear.device))
    return w_a * ambient + w_l * lamp, w_a

# ----------------------------------------------------------------------- camera stages
#: Largest auto-exposure gain: a real camera does not record a black frame at 20 m.
MAX_EXPOSURE_GAIN = 64.0


def camera_gains(channel_means: torch.Tensor, target: torch.Tensor | None, wb: torch.Tensor | None,
                 max_gain: float = MAX_EXPOSURE_GAIN) -> torch.Tensor:
    """Per-sample, per-channel camera gains (B, 3): auto-exposure (the linear ``channel_means``
    (B, 3) weighted by BT.601's luma weights 0.299/0.587/0.114, kornia's
    ``rgb_to_grayscale``, which is not CIE luminance (0.2126/0.7152/0.0722 for linear
    sRGB), brought to ``target`` (B,), the gain capped at ``max_gain``) times the white-balance gains ``wb`` (B, 3). ``None`` switches a
    factor off. The one formula of both render paths: the torch stages
    (:func:`auto_exposure`, :func:`white_balance_error`) and the CPU kernel, which gets its
    gains from here."""
    gain = torch.ones_like(channel_means)
    if target is not None:
        lum = kornia.color.rgb_to_grayscale(channel_means[:, :, None, None])[:, 0, 0, 0]
        gain = gain * (target.to(channel_means) / lum.clamp_min(1e-8)).clamp(max=max_gain)[:, None]
    if wb is not None:
        gain = gain * wb.to(channel_means)
    return gain


def auto_exposure(linear: torch.Tensor, target_mean: torch.Tensor, max_gain: float = MAX_EXPOSURE_GAIN) -> torch.Tensor:
    """Scale each image so its mean linear grey level (BT.601 weights, :func:`camera_gains`)
    equals ``target_mean`` (B,).

    A real camera does not record a black frame at 20 m; the gain is capped at ``max_gain``.
    """
    return linear * camera_gains(linear.mean(dim=(2, 3)), target_mean, None, max_gain)[:, :, None, None]


def white_balance_error(linear: torch.Tensor, gains: torch.Tensor) -> torch.Tensor:
    """Multiply channels by per-sample gains (B, 3) (mis-set white balance), as
    :func:`camera_gains` gives them."""
    ones = torch.ones(linear.shape[:2], dtype=linear.dtype, device=linear.device)
    return linear * camera_gains(ones, None, gains)[:, :, None, None]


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


def noise_planes(c: int, h: int, w: int, seed: int, shared: float | None = None, device=None,
                 dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """The unit normals (c * h * w,) of one sample's sensor noise, in C, H, W order, from
    :func:`standard_normal`. ``shared``: the share (0-1) of each value's variance that is
    common to the channels of its pixel, ``sqrt(1 - s) n_c + sqrt(s) n_common`` (a (c + 1)-plane
    draw), so the noise lies more in lightness than in colour, as in a camera's output after
    its chroma denoising; None: one independent draw per channel."""
    if shared is None:
        return standard_normal(c * h * w, seed, device, dtype)
    draw = standard_normal((c + 1) * h * w, seed, device, dtype).view(c + 1, h * w)
    return draw[:c].mul(math.sqrt(1.0 - shared)).add_(draw[c:], alpha=math.sqrt(shared)).reshape(-1)  # one new buffer


def sensor_noise(linear: torch.Tensor, shot: torch.Tensor, read: torch.Tensor, seeds: torch.Tensor,
                 shared: torch.Tensor | None = None) -> torch.Tensor:
    """Poisson-Gaussian noise, as the usual heteroscedastic Gaussian approximation:
    ``x + sqrt(shot * x + read^2) * n``, n ~ N(0, 1) from :func:`noise_planes` per sample
    (in C, H, W order; ``shared`` (B,): the share of the channels' common noise, None: 0)."""
    b, c, h, w = linear.shape
    shares = [None] * b if shared is None else [float(v) for v in shared.tolist()]
    noise = torch.stack([noise_planes(c, h, w, s, sh, linear.device, linear.dtype) for s, sh in zip(seeds.tolist(), shares)])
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
    """:func:`quantize_8bit` of :func:`linear_to_srgb` at the centres of the cells
    ``[i, i + 1) / ENCODE_TABLE_SIZE`` of linear values, i = 0..ENCODE_TABLE_SIZE."""
    n = ENCODE_TABLE_SIZE
    x = ((torch.arange(n + 1, dtype=torch.float64) + 0.5) / n).clamp(max=1.0)
    enc = quantize_8bit(linear_to_srgb(x.reshape(1, 1, 1, -1).expand(1, 3, 1, -1)))[0, 0, 0]
    return enc.to(device, dtype)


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


# ----------------------------------------------------------------------------- pipeline
def _names():
    return field(metadata={"names": True})


def _values(dtype: torch.dtype = torch.float32, optional: bool = False):
    return field(default=None, metadata={"dtype": dtype}) if optional else field(metadata={"dtype": dtype})


@dataclass
class RenderParams:
    """Per-sample parameters of one batch (every tensor has length B).

    ``water`` and ``camera`` are lists of names; ``exposure_target`` is the mean linear
    grey level (BT.601 weights, :func:`camera_gains`) after auto-exposure; ``wb_gains`` (B, 3); ``noise_shot``/``noise_read`` in
    linear units; ``noise_seed`` int64; ``medium_sigma``/``medium_seed`` the log-std and
    seed of the nonuniform-medium field (None: uniform water); ``lamp_share`` the share (0-1)
    of a lamp at the camera in the light (:func:`lamp_lit`; None: daylight only);
    ``noise_shared`` the share (0-1) of the noise common to a pixel's channels
    (:func:`noise_planes`; None: independent). A parameter added to a stage
    is one more field here (float32 unless its ``_values`` says otherwise): the sampler's
    key of the same name fills it (:meth:`collate`).
    """

    water: list[str] = _names()
    camera: list[str] = _names()
    depth_m: torch.Tensor = _values(torch.float64)
    k_veil: torch.Tensor = _values()
    exposure_target: torch.Tensor = _values()
    wb_gains: torch.Tensor = _values()
    noise_shot: torch.Tensor = _values()
    noise_read: torch.Tensor = _values()
    noise_seed: torch.Tensor = _values(torch.int64)
    medium_sigma: torch.Tensor | None = _values(optional=True)
    medium_seed: torch.Tensor | None = _values(torch.int64, optional=True)
    forward_scatter_px_per_m: torch.Tensor | None = _values(optional=True)
    lamp_share: torch.Tensor | None = _values(optional=True)
    noise_shared: torch.Tensor | None = _values(optional=True)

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
        """Stack per-sample parameter dicts (as the dataset returns them) into a batch: every
        field from the key of its name (an optional field only where every sample has it);
        other keys are ignored."""
        if not items:
            raise InvalidParameterError("RenderParams.collate needs at least one sample")
        values = {}
        for f in fields(cls):
            if not all(f.name in it for it in items):
                if f.default is MISSING:
                    raise InvalidParameterError(f"sample parameters lack {f.name!r}")
                continue
            column = [it[f.name] for it in items]
            values[f.name] = list(column) if f.metadata.get("names") else torch.tensor(column, dtype=f.metadata["dtype"])
        return cls(**values)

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
    """Switches of the optional stages. ``Stages.physics_only()`` is the plain path.

    ``decode_srgb``: the clean image is sRGB (decoded to linear first); off, it is linear.
    ``encode_srgb``: the render is sRGB-encoded; off, it stays linear; None (the default)
    follows ``decode_srgb``, so that linear in gives linear out."""

    decode_srgb: bool = True
    encode_srgb: bool | None = None
    reflectance: bool = False
    nonuniform_medium: bool = False
    forward_scatter: bool = False
    exposure: bool = True
    white_balance: bool = True
    noise: bool = True
    quantize: bool = True
    #: The classic constant-coefficient model instead of the revised one (ablations only).
    classic: bool = False
    #: A lamp at the camera lights the scene too, with ``RenderParams.lamp_share`` of the
    #: light (:func:`lamp_lit`).
    artificial_light: bool = False

    @classmethod
    def physics_only(cls) -> "Stages":
        return cls(exposure=False, white_balance=False, noise=False, quantize=False)

    @property
    def encodes(self) -> bool:
        """Whether the render is sRGB-encoded (``encode_srgb``, or ``decode_srgb`` where unset)."""
        return self.decode_srgb if self.encode_srgb is None else self.encode_srgb


def veil_colour(clean, range_m, params: RenderParams, stages: Stages, optics: RangeTables) -> torch.Tensor:
    """The sRGB colour (B, 3) that open water (infinite range: pure veiling light
    ``k_veil b_inf``) has in the render of ``clean`` with ``params``: through the same
    auto-exposure and white-balance gains (:func:`camera_gains`), without noise. The water's
    colour as the photograph records it, an auxiliary target that a render knows exactly.
    Uniform water only (the nonuniform medium and forward scattering are left out)."""
    dev = clean.device
    if clean.dtype == torch.uint8:
        clean = clean.float() / 255.0
    x = linear = srgb_to_linear(clean) if stages.decode_srgb else clean
    k = params.k_veil.to(dev, x.dtype)
    if stages.classic:
        x = constant_coefficient_model(x, range_m, optics, k)
    else:
        x = underwater_linear(x, range_m, optics, k, stages.reflectance)
    daylight = torch.ones_like(k)
    if lamp_on(params, stages):  # open water returns none of the lamp's light: the daylight's veil alone
        x, w_a = lamp_lit(linear, x, range_m, params, stages)
        daylight = w_a.reshape(-1)
    gains = camera_gains(x.mean(dim=(2, 3)), params.exposure_target.to(dev) if stages.exposure else None,
                         params.wb_gains.to(dev) if stages.white_balance else None)
    veil = ((k * daylight)[:, None] * optics.b_inf.to(dev, x.dtype) * gains).clamp(0, 1)
    return linear_to_srgb(veil[..., None, None])[..., 0, 0] if stages.encodes else veil


def lamp_on(params: RenderParams, stages: Stages) -> bool:
    """Whether a lamp lights any sample of the batch (the stage on and a share above 0)."""
    return stages.artificial_light and params.lamp_share is not None and bool((params.lamp_share > 0).any())


def render_stages(clean, range_m, params: RenderParams, stages: Stages, optics: RangeTables) -> torch.Tensor:
    """The reference: the composition of the stage functions above, on a checked (B, H, W)
    range (already scaled by the medium field where that stage is on); :func:`ruig.render.render`
    calls it after its checks, or the CPU kernel in its place."""
    dev = clean.device
    wants_grad = torch.is_grad_enabled() and clean.requires_grad
    if not stages.decode_srgb and clean.dtype == torch.uint8:
        clean = clean.float() / 255.0
    x = linear = srgb_to_linear(clean) if stages.decode_srgb else clean
    if stages.classic:
        x = constant_coefficient_model(x, range_m, optics, params.k_veil.to(dev))
    elif stages.forward_scatter and params.forward_scatter_px_per_m is not None:
        direct, veil = direct_and_backscatter(x, range_m, optics, stages.reflectance)
        direct = forward_scatter(direct, range_m.to(x.dtype), params.forward_scatter_px_per_m.to(dev))
        x = direct + params.k_veil.to(dev, x.dtype).reshape(-1, 1, 1, 1) * veil
    else:
        x = underwater_linear(x, range_m, optics, params.k_veil.to(dev), stages.reflectance)
    if lamp_on(params, stages):
        x = lamp_lit(linear, x, range_m, params, stages)[0]
    if stages.exposure:
        x = auto_exposure(x, params.exposure_target.to(dev))
    if stages.white_balance:
        x = white_balance_error(x, params.wb_gains.to(dev))
    if stages.noise:
        x = sensor_noise(x, params.noise_shot.to(dev), params.noise_read.to(dev), params.noise_seed, params.noise_shared)
    if stages.encodes and stages.quantize and not wants_grad and x.dtype in (torch.float32, torch.float64):
        return encode_quantize(x)  # the same levels from a table of linear_to_srgb, in one gather
    x = linear_to_srgb(x) if stages.encodes else x.clamp(0, 1)
    return quantize_8bit(x) if stages.quantize else x
