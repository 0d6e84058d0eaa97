"""Shared steps of the no-reference underwater metrics (``docs/metrics.md`` §0)."""

from __future__ import annotations

import math

import torch

from ruig.errors import InvalidParameterError, UnknownNameError

NAN_POLICIES = ("raise", "nan")


def check_images(x: torch.Tensor) -> None:
    """What every metric refuses in one line: another shape than (B, 3, H, W), no image or no
    pixel, an integer type other than uint8 (int64 levels 0..255 would read as [0, 1] and
    saturate), and, for floats, NaN or infinite pixels (no metric of them is defined)."""
    if x.dim() != 4 or x.shape[1] != 3:
        raise InvalidParameterError(f"metrics take (B, 3, H, W) sRGB images, got shape {tuple(x.shape)}")
    if x.shape[0] == 0 or x.shape[2] == 0 or x.shape[3] == 0:
        raise InvalidParameterError(f"metrics take at least one image of at least one pixel, got shape {tuple(x.shape)}")
    if x.dtype != torch.uint8 and not x.is_floating_point():
        raise InvalidParameterError(f"metrics take float sRGB in [0, 1] or uint8 levels, got {x.dtype} "
                                    "(for 8-bit levels in another integer type: x.to(torch.uint8))")


def to_8bit_levels(x: torch.Tensor) -> torch.Tensor:
    """(B, 3, H, W) sRGB in [0, 1] -> float64 levels 0..255, ``clip(round_half_even(255 x))``."""
    check_images(x)
    if x.dtype == torch.uint8:
        return x.double()
    if not bool(torch.isfinite(x).all()):
        raise InvalidParameterError("metrics take finite images: this one holds NaN or infinite pixels")
    return torch.round(x.double() * 255.0).clamp(0, 255)


def quantize_for_metrics(x: torch.Tensor) -> torch.Tensor:
    """:func:`to_8bit_levels` as uint8, which every metric takes without quantising again (an
    image scored by several metrics is quantised once). Images the metrics refuse (NaN
    pixels, int64 levels, no pixel) are refused here, in the same words."""
    check_images(x)
    if x.dtype == torch.uint8:
        return x
    fast = kernel_levels(x)
    if fast is not None:
        return fast[1]
    return to_8bit_levels(x).to(torch.uint8)


#: ``backend=`` of the metrics: "auto" is the C kernel (:mod:`ruig.metrics.kernel`) where it
#: serves the call, else the torch code; "kernel" insists (an error says why it cannot
#: serve); "torch" is the torch code, the reference.
BACKENDS = ("auto", "kernel", "torch")


def kernel_levels(x: torch.Tensor, backend: str = "auto", convention: str | None = None):
    """``(kernel, uint8 levels (B, 3, H, W) contiguous)`` where the metric kernel computes
    this call, else None (the torch code). ``convention``: the caller's, when the kernel does
    not compute it (the kernel serves only the default conventions)."""
    if backend not in BACKENDS:
        raise UnknownNameError("metric backend", backend, BACKENDS)
    check_images(x)
    if backend == "torch":
        return None
    from ruig.metrics.kernel import kernel

    why = k = q = None
    if convention is not None:
        why = f"it computes the default conventions only, not {convention!r}"
    elif x.device.type != "cpu":
        why = f"it runs on the CPU, the images are on {x.device}"
    elif x.dim() != 4 or x.shape[1] != 3:
        why = f"it takes (B, 3, H, W) images, got shape {tuple(x.shape)}"
    elif x.requires_grad:
        why = "it computes no gradients, and the images require them"
    elif x.dtype not in (torch.uint8, torch.float32, torch.float64):
        why = f"it reads uint8, float32 or float64 images, not {x.dtype}"
    elif (k := kernel()) is None:
        why = "it is not available (not built when RUIG was installed, or stale: see the warning)"
    elif x.dtype == torch.uint8:
        q = x
    elif x.dtype == torch.float32:
        q = k.levels(x)
    elif bool(torch.isfinite(x).all()):
        q = to_8bit_levels(x).to(torch.uint8)
    if why is None and q is None:  # the torch code refuses values that are not finite
        why = "the images hold values that are not finite"
    if why is not None:
        if backend == "kernel":
            raise InvalidParameterError(f"metric backend 'kernel' cannot run: {why}; use backend='auto' or 'torch'")
        return None
    # The kernel reads dense (B, 3, H, W) levels: any other layout of the input (a permuted
    # HWC photo, a slice, channels-last) is copied into that order here, for every dtype.
    return k, q.contiguous()


def lab_statistics(lab: torch.Tensor) -> torch.Tensor:
    """Per image of CIELab ``lab`` (B, 3, H, W), as ``kornia.color.rgb_to_lab`` gives: its
    mean chroma C*ab and the standard deviation of its lightness L*, both in CIELab units
    (0-100 for L*), (B, 2), differentiable."""
    chroma = (lab[:, 1].square() + lab[:, 2].square() + 1e-6).sqrt()  # eps: a gradient at grey
    return torch.stack([chroma.flatten(1).mean(1), lab[:, 0].flatten(1).std(1)], 1)


def check_convention(metric: str, convention: str, choices: tuple[str, ...]) -> None:
    if convention not in choices:
        raise UnknownNameError(f"{metric} convention", convention, choices)


def apply_nan_policy(values: torch.Tensor, undefined: torch.Tensor, policy: str, what: str) -> torch.Tensor:
    """Raise (naming the convention and cause) or set NaN where ``undefined`` (B,) is true."""
    if policy not in NAN_POLICIES:
        raise UnknownNameError("nan_policy", policy, NAN_POLICIES)
    if bool(undefined.any()):
        if policy == "raise":
            raise ValueError(what)
        values = values.masked_fill(undefined, float("nan"))
    return values


def blocks_crop(plane: torch.Tensor, size: int) -> torch.Tensor:
    """Crop tiling: (..., H, W) -> (..., k_r, k_c, size * size); trailing rows/columns dropped."""
    h, w = plane.shape[-2:]
    kr, kc = h // size, w // size
    p = plane[..., : kr * size, : kc * size]
    p = p.reshape(*p.shape[:-2], kr, size, kc, size).transpose(-3, -2)
    return p.reshape(*p.shape[:-2], size * size)


def sorted_quantile_pair(values: torch.Tensor, low: float = 0.01, high: float = 0.99) -> tuple[torch.Tensor, torch.Tensor]:
    """``s[floor(low N)]`` and ``s[ceil(high N) - 1]`` of the ascending sorted (B, N) values."""
    n = values.shape[-1]
    s = values.sort(dim=-1).values
    return s[..., int(math.floor(low * n))], s[..., int(math.ceil(high * n)) - 1]


def level_quantile_pair(levels: torch.Tensor, low: float = 0.01, high: float = 0.99) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`sorted_quantile_pair` of (B, N) integer levels 0..255, from a histogram: the
    same order statistics without sorting (O(N))."""
    b, n = levels.shape
    counts = torch.zeros(b, 256, dtype=torch.int64, device=levels.device)
    counts.scatter_add_(1, levels.long(), torch.ones_like(levels, dtype=torch.int64))
    return tuple(v.to(levels.dtype) for v in quantile_pair_of_counts(counts, n, low, high))


def quantile_pair_of_counts(counts: torch.Tensor, n: int, low: float = 0.01,
                            high: float = 0.99) -> tuple[torch.Tensor, torch.Tensor]:
    """The levels ``s[floor(low N)]`` and ``s[ceil(high N) - 1]`` (float64, (B,) each) of the
    values counted by ``counts`` (B, 256) over levels 0..255, N values in all."""
    below = torch.cumsum(counts, 1)  # number of values <= level
    ranks = torch.tensor([[int(math.floor(low * n)), int(math.ceil(high * n)) - 1]], device=counts.device)
    at = torch.searchsorted(below, ranks.expand(counts.shape[0], 2).contiguous(), right=True)  # first level with more values
    at = at.to(torch.float64)
    return at[:, 0], at[:, 1]
