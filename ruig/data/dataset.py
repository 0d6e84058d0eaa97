"""Dataset that renders underwater versions of clean RGB-D frames on the fly.

Nothing is precomputed: each ``__getitem__`` resizes and crops the clean frame (adjusting
the intrinsics), converts z-depth to range, draws its parameters from (seed, epoch, index)
and renders. Validation/test datasets use ``fixed_params=True``: the same parameters and a
centre crop for an index in every epoch.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import kornia
import numpy as np
import torch
from torch.utils.data import Dataset, Sampler

from ruig.baselines import gray_world, gray_world_gains
from ruig.data.sampling import ParameterSampler, generator_for
from ruig.data.sources import RGBD, scale_intrinsics
from ruig.errors import InvalidParameterError
from ruig.memory import retain_freed_memory
from ruig.render.functional import RenderParams, Stages, depth_to_range, linear_to_srgb, srgb_to_linear
from ruig.render.pipeline import render


#: Where :class:`Augment`'s grey balance takes its gains from.
GREY_BALANCE_SCOPES = ("crop", "frame", "subject")


@dataclass(frozen=True)
class Augment:
    """pix2pix's paired augmentation: resize to ``load_size`` (square), random crop to
    ``crop_size``, horizontal flip. ``load_size=None`` crops at native resolution.

    ``grey_balance=(low, high)``: before rendering, the clean crop is gray-world balanced
    (:func:`ruig.baselines.gray_world`) with a strength drawn from that range (its middle
    for centre crops). The clean image is both the render's scene and the training target,
    so this moves the scene colours the network learns to expect towards neutral; in-air
    photographs are warmer on average (mean CIELab b* about +13 for the mix) than the
    references of real underwater pairs. ``(0, 0)``, the default, leaves the photographs
    as they are.

    ``grey_balance_scope``: ``"crop"`` computes the balance's gains from the crop itself (a
    crop filled by a red coral is forced to a grey mean); ``"frame"`` computes them from the
    whole (resized) frame and applies them to the crop, so a crop keeps its colour relative
    to the rest of its photograph (a red coral on a reef stays red); ``"subject"`` computes
    them from the frame's pixels that are not open water (``RGBD.water``, the underwater
    photographs' SUIM masks or open-water heuristic; the whole frame where it has none or
    where under 5 % of it is not water), so the scene is balanced on its subject and its
    open water keeps its own colour relative to it (blue water stays blue, where the frame's
    balance turns it grey).

    ``grey_balance_norm``: the Minkowski norm p of the frame balance's channel means
    (:func:`ruig.baselines.gray_world_gains`; ``scope="frame"`` only): 1, the default, is gray
    world; 6 is shades of grey, whose estimate leans on the brighter pixels.

    ``stretch``: strength (0-1) of an auto-levels of the clean crop's lightness, before
    rendering: the frame's 1st and 99th luma percentiles (after the grey balance) are moved
    that fraction of the way to black and white, on CIELab L* only, so chroma and hue stay
    (:func:`stretch_lightness`). The training targets then fill the display range as
    restored photographs do (the clean scenes' darkest percentile sits at L* 7-11, the
    references of real pairs at L* 2-3). 0, the default, leaves the levels as they are.

    ``stretch_black``: the black point's own strength (0-1), where the 1st percentile goes;
    None, the default, is ``stretch`` (the white point always takes ``stretch``).

    ``saturation=(low, high)``: the clean crop's CIELab chroma (a*, b*) is scaled by a factor
    drawn from that range (its middle for centre crops), lightness and hue kept, after the
    balance and in the stretch's CIELab pass (:func:`stretch_lightness`); the scene and the
    target both, so the restorer sees saturated subjects under every water. ``(1, 1)``, the
    default, leaves it.
    """

    load_size: int | None = 286
    crop_size: int = 256
    flip: bool = True
    grey_balance: tuple[float, float] = (0.0, 0.0)
    grey_balance_scope: str = "crop"
    stretch: float = 0.0
    grey_balance_norm: float = 1.0
    stretch_black: float | None = None
    saturation: tuple[float, float] = (1.0, 1.0)

    def __post_init__(self):
        if isinstance(self.crop_size, bool) or not isinstance(self.crop_size, int) or self.crop_size < 1:
            raise InvalidParameterError(f"data.crop_size must be an integer >= 1, got {self.crop_size!r}")
        if self.load_size is not None and (isinstance(self.load_size, bool) or not isinstance(self.load_size, int)
                                           or self.load_size < self.crop_size):
            raise InvalidParameterError(f"data.load_size must be null or an integer >= crop_size ({self.crop_size}), "
                                        f"got {self.load_size!r}")
        if not isinstance(self.flip, bool):
            raise InvalidParameterError(f"data.flip must be true or false, got {self.flip!r}")
        object.__setattr__(self, "grey_balance", _checked_range(self.grey_balance, "data.grey_balance", 1.0))
        if self.grey_balance_scope not in GREY_BALANCE_SCOPES:
            raise InvalidParameterError(f"data.grey_balance_scope must be one of {', '.join(GREY_BALANCE_SCOPES)}, "
                                        f"got {self.grey_balance_scope!r}")
        try:
            stretch = float(self.stretch)
        except (TypeError, ValueError):
            stretch = -1.0  # not a number: refused below
        if isinstance(self.stretch, bool) or not 0.0 <= stretch <= 1.0:
            raise InvalidParameterError(f"data.stretch must be a number in [0, 1], got {self.stretch!r}")
        object.__setattr__(self, "stretch", stretch)
        if self.stretch_black is not None:
            try:
                black = float(self.stretch_black)
            except (TypeError, ValueError):
                black = -1.0  # not a number: refused below
            if isinstance(self.stretch_black, bool) or not 0.0 <= black <= 1.0:
                raise InvalidParameterError(f"data.stretch_black must be null or a number in [0, 1], "
                                            f"got {self.stretch_black!r}")
            object.__setattr__(self, "stretch_black", black)
        try:
            norm = float(self.grey_balance_norm)
        except (TypeError, ValueError):
            norm = 0.0  # not a number: refused below
        if isinstance(self.grey_balance_norm, bool) or not 1.0 <= norm <= 64.0:
            raise InvalidParameterError(f"data.grey_balance_norm must be a number in [1, 64], got {self.grey_balance_norm!r}")
        if norm != 1.0 and self.grey_balance_scope != "frame":
            raise InvalidParameterError("data.grey_balance_norm other than 1 needs data.grey_balance_scope=frame")
        object.__setattr__(self, "grey_balance_norm", norm)
        object.__setattr__(self, "saturation", _checked_range(self.saturation, "data.saturation", 4.0))


def _checked_range(value, key: str, top: float) -> tuple[float, float]:
    """``value`` as a range ``(low, high)`` with ``0 <= low <= high <= top``, or a one-line
    error naming ``key``."""
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError):
        low, high = 1.0, 0.0  # not two numbers: refused below
    if not 0.0 <= low <= high <= top:
        raise InvalidParameterError(f"{key} must be [low, high] with 0 <= low <= high <= {top:g}, got {value!r}")
    return low, high


def _to_tensor(rgb: np.ndarray) -> torch.Tensor:
    """(H, W, 3) uint8 -> (3, H, W) uint8 tensor (no copy beyond contiguity)."""
    return torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1)


def frame_grey_gains(levels: torch.Tensor, norm: float = 1.0, weight: torch.Tensor | None = None) -> torch.Tensor:
    """Gray-world gains (1, 3, 1, 1) (:func:`ruig.baselines.gray_world_gains`, Minkowski
    ``norm``) of a whole frame of 8-bit levels (1, 3, H, W), from every 4th pixel of every 4th
    row (a mean needs no more). ``weight`` (1, 1, H, W) in [0, 1]: the channel means are
    weighted by it (the subject's pixels; ``norm`` 1 only), the whole frame where its sum is
    under 5 % of the pixels."""
    lin = srgb_to_linear(levels[..., ::4, ::4].float() / 255.0)
    if weight is None:
        return gray_world_gains(lin, norm)
    w = weight[..., ::4, ::4].float()
    if float(w.sum()) < 0.05 * w.numel():
        return gray_world_gains(lin, norm)
    # a weighted gray world: gray_world_gains has no weights
    means = ((lin * w).sum(dim=(-2, -1), keepdim=True) / w.sum()).clamp_min(1e-6)
    return means.mean(dim=1, keepdim=True) / means


def frame_levels(levels: torch.Tensor, gains: torch.Tensor | None, strength: float,
                 black: float | None = None) -> tuple[float, float]:
    """The sRGB black and white points (lo, hi) of :class:`Augment`'s ``stretch`` for a frame
    of 8-bit levels (1, 3, H, W), from every 4th pixel of every 4th row, after the linear
    ``gains`` (grey balance) if any: its 1st and 99th luma percentiles (kornia's
    ``rgb_to_grayscale``, Rec. 601 weights on sRGB), moved ``strength`` of the way to 0 and 1
    (the black point ``black`` of the way, where given).
    The percentiles are written here: kornia's ``normalize_min_max`` stretches min and max,
    which one specular pixel decides."""
    x = levels[..., ::4, ::4].float() / 255.0
    if gains is not None:
        x = linear_to_srgb((srgb_to_linear(x) * gains).clamp_(0, 1))
    luma = kornia.color.rgb_to_grayscale(x).flatten()
    p_lo, p_hi = (float(v) for v in torch.quantile(luma, torch.tensor([0.01, 0.99])))
    if p_hi - p_lo < 0.05:  # a flat frame: stretching would only amplify its noise
        return 0.0, 1.0
    return (strength if black is None else black) * p_lo, 1.0 - strength * (1.0 - p_hi)


def stretch_lightness(x: torch.Tensor, lo: float, hi: float, chroma: float = 1.0) -> torch.Tensor:
    """Levels ``lo -> 0``, ``hi -> 1`` of sRGB ``x`` (B, 3, H, W), on its lightness alone: the
    CIELab L* of the linearly stretched image with the a*, b* of ``x`` (kornia), so the
    contrast grows and the colours' chroma and hue stay (a stretch of the three channels
    would also scale their differences, i.e. saturate every colour). ``chroma``: a factor on
    a*, b* in the same pass (hue kept; colours pushed out of the sRGB gamut are clipped)."""
    lab = kornia.color.rgb_to_lab(x)
    if (lo, hi) == (0.0, 1.0):
        lightness = lab[:, :1]
    else:
        lightness = kornia.color.rgb_to_lab(((x - lo) / (hi - lo)).clamp(0, 1))[:, :1]
    return kornia.color.lab_to_rgb(torch.cat([lightness, lab[:, 1:] * chroma], 1)).clamp_(0, 1)


def prepare_clean(frame: RGBD, augment: Augment, gen: torch.Generator | None) -> tuple[torch.Tensor, torch.Tensor]:
    """Resize, crop and flip a frame identically for image and depth; returns the sRGB image
    as uint8 levels (3, h, w) and the range (h, w) in metres, computed after cropping with
    the adjusted intrinsics. Resized (or grey-balanced) images are rounded back to 8 bits,
    as pix2pix's PIL resize does. ``gen=None`` means a centre crop and no flip."""
    img = _to_tensor(frame.rgb)[None]
    depth = torch.from_numpy(np.ascontiguousarray(frame.depth_m))[None, None].float()
    fx, fy, cx, cy = frame.intrinsics
    h, w = img.shape[-2:]
    if augment.load_size is not None:
        size = (augment.load_size, augment.load_size)
        # torch's antialiased bilinear on 8-bit channels-last images (PIL-style and rounded to
        # 8 bits, as pix2pix's PIL resize) rather than kornia.geometry.resize, which
        # antialiases with a Gaussian blur on floats: measured 100x faster.
        img = img.contiguous(memory_format=torch.channels_last)
        img = torch.nn.functional.interpolate(img, size, mode="bilinear", antialias=True, align_corners=False)
        depth = torch.nn.functional.interpolate(depth, size, mode="nearest")
        fx, fy, cx, cy = scale_intrinsics((fx, fy, cx, cy), (h, w), size)
        h, w = size
    crop = augment.crop_size
    low, high = augment.grey_balance
    strength = None
    if high > 0.0:
        strength = (low + high) / 2 if gen is None else low + (high - low) * float(torch.rand((), generator=gen))
    gains = None
    if strength is not None and augment.grey_balance_scope == "frame":
        gains = frame_grey_gains(img, augment.grey_balance_norm)
    elif strength is not None and augment.grey_balance_scope == "subject":
        subject = None
        if frame.water is not None:
            water = torch.from_numpy(np.ascontiguousarray(frame.water, dtype=np.float32))[None, None]
            subject = 1.0 - torch.nn.functional.interpolate(water, img.shape[-2:], mode="bilinear", align_corners=False)
        gains = frame_grey_gains(img, 1.0, subject)
    black_white = None
    if augment.stretch > 0.0 or augment.stretch_black:
        black_white = frame_levels(img, None if gains is None else gains.pow(strength), augment.stretch,
                                   augment.stretch_black)
    if h < crop or w < crop:
        raise ValueError(f"frame {frame.name} is {w}x{h}, smaller than crop_size {crop}")
    if gen is None:
        top, left, flip = (h - crop) // 2, (w - crop) // 2, False
    else:
        top = int(torch.randint(h - crop + 1, (), generator=gen))
        left = int(torch.randint(w - crop + 1, (), generator=gen))
        flip = augment.flip and bool(torch.rand((), generator=gen) < 0.5)
    img = img[..., top : top + crop, left : left + crop]
    depth = depth[..., top : top + crop, left : left + crop]
    if gains is not None:
        lin = srgb_to_linear(img.float() / 255.0) * gains.pow(strength)
        img = (linear_to_srgb(lin.clamp_(0, 1)) * 255.0).round_().to(torch.uint8)
    elif strength is not None:
        img = (gray_world(img, strength) * 255.0).round_().to(torch.uint8)  # uint8: decoded by table
    lo, hi = (0.0, 1.0) if black_white is None else black_white
    s_low, s_high = augment.saturation
    chroma = 1.0
    if (s_low, s_high) != (1.0, 1.0):
        chroma = (s_low + s_high) / 2 if gen is None else s_low + (s_high - s_low) * float(torch.rand((), generator=gen))
    if (lo, hi) != (0.0, 1.0) or chroma != 1.0:  # the stretch and the saturation: one CIELab pass
        img = (stretch_lightness(img.float() / 255.0, lo, hi, chroma) * 255.0).round_().to(torch.uint8)
    cx, cy = cx - left, cy - top
    if flip:
        img, depth, cx = img.flip(-1), depth.flip(-1), (crop - 1) - cx
    intr = torch.tensor([[fx, fy, cx, cy]], dtype=torch.float32)
    rng_m = depth[:, 0] if frame.depth_is_range else depth_to_range(depth[:, 0], intr)
    return img[0].contiguous(), rng_m[0].contiguous()


def scene_grey(levels: torch.Tensor) -> float:
    """Mean linear grey level of a clean crop of 8-bit levels (3, H, W), with the BT.601
    weights of the renderer's auto-exposure (:func:`ruig.render.functional.camera_gains`),
    from every 4th pixel of every 4th row; at least 1e-3 (a black crop)."""
    from ruig.render.functional import grey_mean

    return max(float(grey_mean(srgb_to_linear(levels[None, :, ::4, ::4].float() / 255.0))[0]), 1e-3)


def median_range(range_m: torch.Tensor) -> float:
    """Median range of a frame (H, W), from every 4th pixel of every 4th row: the range scale
    only needs a robust statistic of the scene (30x faster than the full median at 256^2)."""
    return float(range_m[..., ::4, ::4].median())


class UnderwaterDataset(Dataset):
    """Clean RGB-D source -> dict(degraded, clean, range_m, params).

    ``degraded``/``clean``: (3, h, w) sRGB in [0, 1]; ``range_m``: (h, w) metres after the
    sampled range scale; ``params``: the sampled parameters (enough to re-render exactly).
    ``render_now=False`` leaves ``degraded`` out, for rendering on the accelerator after the
    batch transfer (:func:`render_batch`); ``backend`` is the render's
    (:func:`ruig.render.render`). ``with_noiseless``: also ``noiseless``, the same render
    without sensor noise and 8-bit quantisation (:func:`noiseless_stages`), for a loss that
    does not charge the restorer for the noise it cannot remove. ``unpaired``
    (:class:`ruig.data.unpaired.UnpairedPhotos`): also ``real``, a crop of a real degraded
    photograph of the same size, and ``real_classes``, its SUIM class codes (the clean
    photographs' colours per class join the batch once, in the data module's
    ``on_after_batch_transfer``).
    """

    def __init__(self, source: Sequence[RGBD], sampler: ParameterSampler | None = None, *, seed: int = 0,
                 augment: Augment = Augment(), stages: Stages = Stages(), fixed_params: bool = False,
                 render_now: bool = True, length: int | None = None, backend: str = "auto", with_veil: bool = False,
                 with_noiseless: bool = False, unpaired=None):
        self.with_veil, self.with_noiseless = bool(with_veil), bool(with_noiseless)
        self.unpaired = unpaired  # ruig.data.unpaired.UnpairedPhotos: a real crop with each sample
        self.source, self.sampler = source, sampler or ParameterSampler()
        self.seed, self.augment, self.stages = int(seed), augment, stages
        self.fixed_params, self.render_now, self.backend = fixed_params, render_now, backend
        self.length = len(source) if length is None else int(length)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        """New parameters and crops for every index (ignored with ``fixed_params``)."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, index: int | tuple[int, int]) -> dict:
        """``index``, or ``(epoch, index)`` as :class:`EpochSampler` yields it (the epoch then
        travels with the index, so DataLoader workers can persist across epochs)."""
        epoch, index = (int(index[0]), int(index[1])) if isinstance(index, tuple) else (self.epoch, index)
        epoch = 0 if self.fixed_params else epoch
        frame = self.source[index % len(self.source)]
        gen = None if self.fixed_params else generator_for(self.seed + 1, epoch, index)
        levels, range_m = prepare_clean(frame, self.augment, gen)
        params = self.sampler.sample(self.seed, epoch, index, median_range(range_m))
        if self.sampler.config.exposure_relative:  # a factor of the scene's own mean grey level
            params["exposure_target"] = params["exposure_target"] * scene_grey(levels)
        range_m = range_m * params["range_scale"]
        item = {"clean": levels.float().div_(255.0), "range_m": range_m, "params": params, "name": frame.name}
        if self.render_now:
            with torch.no_grad():
                out = render(levels[None], range_m[None], RenderParams.collate([params]), self.stages,
                             backend=self.backend)
            item["degraded"] = out[0]
            if self.with_noiseless:
                with torch.no_grad():
                    out = render(levels[None], range_m[None], RenderParams.collate([params]),
                                 noiseless_stages(self.stages), backend=self.backend)
                item["noiseless"] = out[0]
        if self.with_veil:
            item["veil"] = veil_of(levels[None], range_m[None], [params], self.stages)[0]
        if self.unpaired is not None:
            real_gen = generator_for(self.seed + 2, epoch, index)
            item["real"], item["real_classes"] = self.unpaired.crop(real_gen, self.augment.load_size, levels.shape[-1])
        return item


class EpochSampler(Sampler):
    """Indices ``(epoch, index)`` over ``range(length)``, shuffled by (seed, epoch) when
    ``shuffle``; :meth:`set_epoch` before each epoch (Lightning calls it, as for
    ``DistributedSampler``).

    The sampler runs in the main process, so the epoch reaches every worker with each index
    and the workers can be persistent: with the epoch set on the dataset instead, each worker
    keeps the copy of the epoch it was started with.
    """

    def __init__(self, length: int, seed: int = 0, shuffle: bool = True):
        self.length, self.seed, self.shuffle, self.epoch = int(length), int(seed), bool(shuffle), 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return self.length

    def __iter__(self):
        epoch = self.epoch
        # index = length: a stream no sample of this dataset uses
        order = torch.randperm(self.length, generator=generator_for(self.seed, epoch, self.length)) if self.shuffle \
            else torch.arange(self.length)
        return iter([(epoch, i) for i in order.tolist()])


def collate(items: list[dict]) -> dict:
    """Stack a list of samples; ``params`` stays a list of dicts (strings and floats)."""
    out = {k: torch.stack([it[k] for it in items])
           for k in ("clean", "range_m", "degraded", "noiseless", "veil", "real", "real_classes")
           if k in items[0]}
    out["params"] = [it["params"] for it in items]
    out["name"] = [it["name"] for it in items]
    return out


def render_batch(batch: dict, stages: Stages = Stages(), backend: str = "auto") -> torch.Tensor:
    """Render a collated batch where it lies (e.g. on the GPU after transfer); the same
    result as rendering in the workers (the clean images hold 8-bit levels)."""
    levels = (batch["clean"] * 255.0).round().to(torch.uint8)
    with torch.no_grad():
        return render(levels, batch["range_m"], RenderParams.collate(batch["params"]), stages, backend=backend)


def noiseless_stages(stages: Stages) -> Stages:
    """``stages`` without sensor noise and 8-bit quantisation: the render the camera would
    record with a perfect sensor (same exposure, white balance and physics)."""
    return replace(stages, noise=False, quantize=False)


def veil_of(levels: torch.Tensor, range_m: torch.Tensor, params: list[dict], stages: Stages = Stages()) -> torch.Tensor:
    """The sRGB colour (B, 3) of open water in the renders of ``levels`` (B, 3, H, W) with
    ``params`` (:func:`ruig.render.functional.veil_colour`): the water's colour as each
    render records it, an auxiliary training target. The auto-exposure's mean is taken on a
    4 x 4 subsample (1/16 of the physics pass that the render already did in full)."""
    from ruig.optics.lut import batch_optics
    from ruig.render.functional import veil_colour

    p = RenderParams.collate(params)
    optics = batch_optics(p.water, p.camera, p.depth_m, with_mallett=stages.reflectance)
    with torch.no_grad():  # the exposure needs only the frame's mean: every 4th pixel of every 4th row
        return veil_colour(levels[..., ::4, ::4], range_m[..., ::4, ::4], p, stages, optics)


def worker_init_fn(worker_id: int) -> None:
    """One thread per DataLoader worker (the workers already run in parallel), and freed
    memory kept for reuse (:func:`retain_freed_memory`).

    Streams need no per-worker seeding: every sample's randomness comes from
    (seed, epoch, index), so results do not depend on the worker that renders them.
    """
    torch.set_num_threads(1)
    retain_freed_memory()
