"""``render``: the stage functions of :mod:`ruig.render.functional` composed, or the CPU
kernel of :mod:`ruig.render.kernel` in their place where it serves (``backend=``)."""

from __future__ import annotations

import warnings

import torch

from ruig.errors import InvalidParameterError, UnknownNameError
from ruig.optics.lut import RangeTables, batch_optics
from ruig.render import kernel as kernel_module
from ruig.render.functional import RenderParams, Stages, _check_range, medium_field, render_stages

#: ``render(backend=...)``: "auto" is the CPU kernel where it serves the render
#: (:func:`ruig.render.kernel.fast_path_refusal`), else the torch stages; "kernel" insists on the kernel (an
#: error says why it cannot serve); "torch" is the composition of the stage functions.
BACKENDS = ("auto", "kernel", "torch")
_WARNED_UNKNOWN: set[tuple[str, ...]] = set()


def check_backend(backend: str) -> str:
    """``backend`` if it is one of :data:`BACKENDS`, else an error naming the choices."""
    if backend not in BACKENDS:
        raise UnknownNameError("render backend", backend, BACKENDS)
    return backend


def _kernel_for(clean: torch.Tensor, params: RenderParams, stages: Stages, backend: str):
    """The loaded kernel that renders this call, or None for the torch stages."""
    if check_backend(backend) == "torch":
        return None
    why = kernel_module.fast_path_refusal(clean, params, stages)
    if why is None:
        kern = kernel_module.kernel()
        if kern is not None:
            return kern
        why = "it is not available (not built when RUIG was installed, or stale: see the warning)"
    if backend == "kernel":
        raise InvalidParameterError(f"render(backend='kernel') cannot run: {why}; use backend='auto' or 'torch'")
    extra = kernel_module.extra_params(params)
    if extra and extra not in _WARNED_UNKNOWN:  # a stage grew a parameter: say once that this is slower
        _WARNED_UNKNOWN.add(extra)
        warnings.warn(f"ruig: the render kernel cannot render this batch: {why}; rendering with the torch stages",
                      RuntimeWarning, stacklevel=3)
    return None


#: Per-sample parameters that must be finite and >= 0 (> 0 for the last two), with their meaning.
_NONNEGATIVE = (("k_veil", "a factor of the backscatter"), ("noise_shot", "a factor"), ("noise_read", "a linear std"))
_POSITIVE = (("exposure_target", "a mean linear grey level (BT.601 weights)"), ("wb_gains", "gains"))
#: Optional per-sample shares, in [0, 1] where given.
_SHARES = (("lamp_share", "the lamp's share of the light"), ("noise_shared", "the share of the channels' common noise"))


def check_params(params: RenderParams) -> None:
    """Refuse per-sample parameters outside their domain in one line (a negative k_veil
    would subtract backscatter and darken a channel to 0; negative noise has no meaning)."""
    for names, positive in ((_NONNEGATIVE, False), (_POSITIVE, True)):
        for name, what in names:
            v = getattr(params, name)
            bad = ~torch.isfinite(v) | ((v <= 0) if positive else (v < 0))
            if bool(bad.any()):
                first = v[bad].flatten()[0].item()
                raise InvalidParameterError(f"{name} must be finite and {'>' if positive else '>='} 0 ({what}), "
                                            f"got {first!r}")
    for name, what in _SHARES:
        v = getattr(params, name)
        if v is not None:
            bad = ~torch.isfinite(v) | (v < 0) | (v > 1)
            if bool(bad.any()):
                raise InvalidParameterError(f"{name} must be in [0, 1] ({what}), got {v[bad][0].item()!r}")


def render(clean: torch.Tensor, range_m: torch.Tensor, params: RenderParams, stages: Stages = Stages(),
           optics: RangeTables | None = None, backend: str = "auto") -> torch.Tensor:
    """Render underwater versions of sRGB images ``clean`` (B, 3, H, W) at ``range_m``.

    ``clean`` is float in [0, 1] or uint8 levels (decoded through a table, faster).
    Returns sRGB (B, 3, H, W) in [0, 1] (linear when ``Stages.encodes`` is off).
    ``optics`` may be passed to reuse the per-sample tables.

    ``backend`` (:data:`BACKENDS`): the torch stages, composed below, are the reference and
    the gradient and accelerator path. On the CPU, "auto" renders grey reflectors with the
    C kernel of :mod:`ruig.render.kernel` (about 4x faster; compiled when RUIG is installed),
    which gives the same images except for rare values one 8-bit level apart.
    """
    if clean.dim() != 4 or clean.shape[1] != 3:
        raise InvalidParameterError(f"clean must be (B, 3, H, W), got {tuple(clean.shape)}")
    b, _, h, w = clean.shape
    if b == 0 or h == 0 or w == 0:
        raise InvalidParameterError(f"clean holds no pixels: shape {tuple(clean.shape)}")
    if clean.dtype != torch.uint8 and not clean.is_floating_point():
        raise InvalidParameterError(f"clean must be float in [0, 1] or uint8 levels 0..255, got {clean.dtype} "
                                    "(for 8-bit levels in another integer type: x.to(torch.uint8))")
    if clean.is_floating_point() and not bool(torch.isfinite(clean).all()):
        raise InvalidParameterError("clean holds NaN or infinite pixels")  # both backends: the same error
    check_params(params)
    if tuple(range_m.shape) not in ((b, h, w), (b, 1, h, w)):
        raise InvalidParameterError(f"range_m must be (B, H, W) = {(b, h, w)} as clean {tuple(clean.shape)}, "
                                    f"got {tuple(range_m.shape)}")
    if len(params.water) != b:
        raise InvalidParameterError(f"params hold {len(params.water)} samples, clean {b}")
    if stages.classic and (stages.reflectance or stages.forward_scatter):
        raise InvalidParameterError("Stages(classic=True) is the constant-coefficient model alone; it does not "
                                    "combine with reflectance or forward_scatter")
    kern = _kernel_for(clean, params, stages, backend)
    if optics is None:
        optics = batch_optics(params.water, params.camera, params.depth_m, with_mallett=stages.reflectance,
                              dtype=torch.float64 if clean.dtype == torch.float64 else torch.float32,
                              device=clean.device)
    range_m = range_m.to(clean.device)
    range_m = range_m.squeeze(1) if range_m.dim() == 4 else range_m  # (B, H, W)
    if kern is None:  # the kernel checks the range in its own pass
        range_m = _check_range(range_m)
    if stages.nonuniform_medium and params.medium_sigma is not None:  # positive, finite: keeps what the check finds
        range_m = range_m * medium_field(tuple(range_m.shape), params.medium_sigma, params.medium_seed,
                                         dtype=range_m.dtype, device=range_m.device)
    if kern is not None:
        return kernel_module.render_with(kern, clean, range_m, params, stages, optics)
    return render_stages(clean, range_m, params, stages, optics)


def render_one(clean: torch.Tensor, range_m: torch.Tensor, *, water: str, depth_m: float,
               camera: str = "nikon_d90") -> torch.Tensor:
    """One sRGB image (3, H, W) in [0, 1] at ranges (H, W) or (1, H, W) -> underwater sRGB
    (3, H, W), with k_veil = 1 and every camera stage off.

    >>> import torch
    >>> img = torch.full((3, 4, 4), 0.5)
    >>> out = render_one(img, torch.zeros(4, 4), water="I", depth_m=0.0)
    >>> bool(torch.allclose(out, img, atol=1e-5))
    True
    """
    if clean.dim() != 3 or clean.shape[0] != 3:
        raise InvalidParameterError(f"clean must be (3, H, W), got {tuple(clean.shape)}")
    if tuple(range_m.shape) not in (tuple(clean.shape[1:]), (1, *clean.shape[1:])):
        raise InvalidParameterError(f"range_m must be (H, W) = {tuple(clean.shape[1:])} as clean "
                                    f"{tuple(clean.shape)}, or (1, H, W); got {tuple(range_m.shape)}")
    r = range_m.reshape(1, *clean.shape[1:])
    params = RenderParams.plain([water], [float(depth_m)], camera)
    if params.depth_m.lt(0).any() or not torch.isfinite(params.depth_m).all():
        raise InvalidParameterError(f"depth_m must be finite and >= 0, got {depth_m!r}")
    return render(clean[None], r, params, Stages.physics_only())[0]
