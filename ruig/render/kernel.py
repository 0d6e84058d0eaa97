"""The render's CPU fast path (``render_kernel.c``): its build, its typed entry points, and
which parameters it knows.

It computes the grey-reflector render in uniform water (:func:`ruig.render.render` with
neither reflectance, forward scattering nor the classic model) for uint8 or float32 images
on the CPU when no gradient is wanted, in two passes per image: the physics pass (sRGB
decode, the revised model from the range tables, the channel sums) and the camera pass
(gains, noise, sRGB encode and 8-bit quantisation). The camera gains between them come from
:func:`ruig.render.functional.camera_gains`, the same function the torch stages use. The
reference is the torch composition of the stage functions;
``tests/test_render_kernel.py`` fails, naming the stage, where the two disagree.

On 640x480 frames it renders about 4x faster than the torch stages on one core
(``scripts/bench_render.py``). The library is compiled when RUIG is installed and loaded by
:mod:`ruig.native`. Where it was not built (no C compiler at install time),
``render(backend="auto")`` uses the torch stages with one warning: the same images except
for rare values one 8-bit level apart.
"""

from __future__ import annotations

import ctypes
from dataclasses import fields
from functools import lru_cache
from pathlib import Path
from typing import Callable

import torch

from ruig import native
from ruig.optics.lut import RangeTables
from ruig.render import functional
from ruig.render.functional import (ENCODE_TABLE_SIZE, RenderParams, Stages, _check_range, _decode_table, _encode_table,
                                    linear_to_srgb, quantize_8bit, srgb_to_linear)

NAME = "render_kernel"

#: The :class:`ruig.render.RenderParams` fields that this fast path renders with. A field
#: outside this set that a batch carries (a parameter added to a stage) sends the render to
#: the torch stages, with one warning naming it, until the kernel learns it.
KNOWN_PARAMS = frozenset({"water", "camera", "depth_m", "k_veil", "exposure_target", "wb_gains", "noise_shot",
                          "noise_read", "noise_seed", "medium_sigma", "medium_seed", "forward_scatter_px_per_m",
                          "lamp_share", "noise_shared"})  # a lamp that lights a sample is refused by fast_path_refusal

def curve_table(fn: Callable[[torch.Tensor], torch.Tensor], bits: int, octaves: int) -> torch.Tensor:
    """The kernel's table (float32) of a tone curve ``fn`` (a torch function of (1, 3, 1, N)
    float64 images, as :func:`ruig.render.srgb_to_linear`) over cells of ``2^bits`` per
    octave, octaves ``2^-octaves .. 2^0`` (``tone_curve`` in the C source): per cell, its
    value at the cell's start and the slope to the next cell's, side by side; then the slope
    of the line through 0 that it follows up to the end of the first cell."""
    cells = (octaves + 1) << bits
    index = torch.arange(cells + 1, dtype=torch.int64)
    mantissa = 1 + (index % (1 << bits)).double() / (1 << bits)
    x = torch.ldexp(mantissa, index // (1 << bits) - octaves)
    x[-1] = 2.0  # the end of the last cell
    y = fn(x.reshape(1, 1, 1, -1).expand(1, 3, 1, -1))[0, 0, 0]
    slope0 = y[:1] / x[:1]
    return torch.cat([torch.stack([y[:-1], y[1:] - y[:-1]], 1).reshape(-1), slope0]).to(torch.float32)


def kernel_source() -> str:
    return native.kernel_source("ruig.render", NAME)


def _ptr(t: torch.Tensor | None):
    return None if t is None else t.data_ptr()


class Kernel:
    """The loaded library with typed entry points (their ctypes read from the C source by
    :func:`ruig.native.bind`)."""

    def __init__(self, lib: ctypes.CDLL):
        """``lib``: the library opened by :func:`ruig.native.open_library` (entry points typed
        from the C prototypes)."""
        bits, octaves = ctypes.c_int32(), ctypes.c_int32()
        lib.ruig_render_curve_layout(ctypes.byref(bits), ctypes.byref(octaves))
        #: the tone curves' cells: 2^bits per octave, octaves 2^-octaves .. 2^0
        self.curve_layout = (bits.value, octaves.value)
        self._curves: dict = {}
        self.path = Path(lib._name)
        self.level = native.level_of(self.path)  # the x86-64 level it was built for
        self._physics = lib.ruig_render_physics
        self._camera = lib.ruig_render_camera

    def curve(self, fn: Callable[[torch.Tensor], torch.Tensor]) -> torch.Tensor:
        """:func:`curve_table` of ``fn`` in this build's layout (made once per function)."""
        if fn not in self._curves:
            self._curves[fn] = curve_table(fn, *self.curve_layout)
        return self._curves[fn]

    def physics(self, clean: torch.Tensor, decode: torch.Tensor | None, range_m: torch.Tensor,
                t: torch.Tensor, b_per_m: torch.Tensor, nodes_per_m: float, k_veil: float,
                veil: torch.Tensor, out: torch.Tensor) -> torch.Tensor | None:
        """One sample: linear ``J T + min(k B/r r, veil)`` into ``out`` (3, P) float32
        contiguous; returns its channel means (3,) float64, or None where a range is NaN,
        Inf or negative.

        ``clean`` (3, H, W), its H and W collapsing to one pixel stride (planar or
        interleaved, read in place): uint8 levels with ``decode`` their 256-entry table, or
        float32, through the tone curve ``decode`` (:func:`curve_table`) where it is given.
        ``range_m`` (P,), ``t`` and ``b_per_m`` (3, n), ``veil`` (3,) float32 contiguous:
        the range tables of T and B / r (before k_veil) and k_veil b_inf.
        """
        p = range_m.shape[0]
        sums = torch.empty(3, dtype=torch.float64)
        u8 = clean.dtype == torch.uint8
        rc = self._physics(p, _ptr(clean) if u8 else None, clean.stride(0), clean.stride(2),
                           _ptr(decode) if u8 else None, None if u8 else _ptr(clean), None if u8 else _ptr(decode),
                           _ptr(range_m), _ptr(t),
                           _ptr(b_per_m), t.shape[-1], nodes_per_m, k_veil, _ptr(veil), _ptr(out), _ptr(sums))
        if rc == 1:
            return None
        if rc:
            raise MemoryError(f"the render kernel could not allocate its {t.shape[-1]}-node table")
        return sums / p

    def camera(self, x: torch.Tensor, gains: list[float], shot: float, read_var: float, noise: torch.Tensor | None,
               curve: torch.Tensor | None, table: torch.Tensor | None) -> torch.Tensor:
        """One sample (3, P) float32 in place: ``x gain_c [+ sqrt(read_var + x gain_c shot) n]``,
        then clipped to [0, 1] through the tone ``curve`` (:func:`curve_table`), or through
        the 8-bit encode ``table`` (x in its cells), or neither."""
        p = x.shape[1]
        last = float(table.numel() - 1) if table is not None else 0.0
        for c in range(3):
            self._camera(p, _ptr(x[c]), gains[c], gains[c] * shot, read_var,
                         None if noise is None else _ptr(noise[c * p:]), _ptr(curve), _ptr(table), last)
        return x


def extra_params(params: RenderParams) -> tuple[str, ...]:
    """The fields of ``params`` that are set and not in :data:`KNOWN_PARAMS`."""
    return tuple(f.name for f in fields(params) if f.name not in KNOWN_PARAMS and getattr(params, f.name) is not None)


def fast_path_refusal(clean: torch.Tensor, params: RenderParams, stages: Stages) -> str | None:
    """Why the CPU kernel (this module) cannot render this call, or None: it
    renders grey reflectors in uniform or field-scaled water, uint8 or float32 images on the
    CPU without gradients, with the parameters it knows."""
    if stages.reflectance or stages.forward_scatter or stages.classic:
        return "it renders grey reflectors only (no reflectance, forward_scatter or classic stage)"
    if clean.device.type != "cpu":
        return f"it runs on the CPU, the images are on {clean.device}"
    if clean.dtype not in (torch.uint8, torch.float32):
        return f"it reads uint8 or float32 images, not {clean.dtype}"
    if torch.is_grad_enabled() and clean.requires_grad:
        return "it computes no gradients, and the images require them"
    if functional.lamp_on(params, stages):
        return "it renders daylight only (a lamp lights a sample: artificial_light)"
    extra = extra_params(params)
    if extra:
        return f"it does not know the parameter(s) {', '.join(extra)} (add them to ruig.render.kernel)"
    return None


def render_with(kern: Kernel, clean: torch.Tensor, range_m: torch.Tensor, params: RenderParams, stages: Stages,
                optics: RangeTables) -> torch.Tensor:
    """:func:`ruig.render.render` through ``kern`` (float32), on the range (B, H, W) that
    ``render`` prepared (scaled by the medium field, not yet checked: the physics pass checks
    it): the physics pass per sample, the camera gains of all samples from
    :func:`~ruig.render.functional.camera_gains`, the camera pass per sample."""
    b, _, h, w = clean.shape
    p, f32 = h * w, torch.float32
    table_encode = stages.encodes and stages.quantize
    # With the table encode, outputs are in table cells (linear * ENCODE_TABLE_SIZE): the
    # factor rides on the gains and the noise levels instead of costing a pass.
    scale = float(ENCODE_TABLE_SIZE) if table_encode else 1.0
    decode = encode_curve = None
    if clean.dtype == torch.uint8:
        decode = _decode_table(clean.device, f32) if stages.decode_srgb else torch.arange(256, dtype=f32) / 255
    else:
        decode = kern.curve(srgb_to_linear) if stages.decode_srgb else None
    if h > 1 and clean.stride(2) != w * clean.stride(3):
        clean = clean.contiguous()  # H and W must collapse to one pixel stride (planar and HWC images do)
    if stages.encodes and not table_encode:
        encode_curve = kern.curve(linear_to_srgb)
    r = range_m.reshape(b, p).to(f32).contiguous()
    t, b_per_m = optics.transmission.to(f32).contiguous(), optics.backscatter_per_m.to(f32).contiguous()
    k_veil = params.k_veil.to(f32)
    veil = (optics.b_inf.to(f32) * k_veil[:, None]).contiguous()
    nodes_per_m = (1.0 / optics.range_step_m.double()).tolist()
    out, means = torch.empty(b, 3, p, dtype=f32), torch.empty(b, 3, dtype=torch.float64)
    for i in range(b):
        mean = kern.physics(clean[i], decode, r[i], t[i], b_per_m[i], nodes_per_m[i], float(k_veil[i]), veil[i], out[i])
        if mean is None:
            _check_range(range_m)  # raises, naming the problem
        means[i] = mean
    gains = torch.full((b, 3), scale)
    if stages.exposure or stages.white_balance:
        # looked up at each call: the torch stages' own function
        gains = gains * functional.camera_gains(means.to(f32), params.exposure_target.to(f32) if stages.exposure else None,
                                                params.wb_gains.to(f32) if stages.white_balance else None)
    shot = (params.noise_shot.to(f32) * scale).tolist()
    read_var = (params.noise_read.to(f32) * scale).square().tolist()
    enc = _encode_table(clean.device, f32) if table_encode else None
    for i, g in enumerate(gains.tolist()):
        shared = None if params.noise_shared is None else float(params.noise_shared[i])
        noise = functional.noise_planes(3, h, w, int(params.noise_seed[i]), shared) if stages.noise else None
        kern.camera(out[i], g, shot[i] if stages.noise else 0.0, read_var[i] if stages.noise else 0.0, noise,
                    encode_curve, enc)
    out = out.reshape(b, 3, h, w)
    if not stages.encodes:
        out = out.clamp_(0, 1)
        return quantize_8bit(out) if stages.quantize else out
    return out


def load_kernel(path: Path) -> Kernel:
    """The kernel in the library at ``path`` (another build, e.g. from
    :func:`ruig.native.compile_library`)."""
    return Kernel(native.open_library(path, kernel_source()))


@lru_cache(maxsize=None)
def kernel() -> Kernel | None:
    """The installed kernel; None, after one warning, where it was not built or is stale."""
    return native.load_kernel("ruig.render", NAME, Kernel, "the render's fast path", "rendering uses the torch stages")
