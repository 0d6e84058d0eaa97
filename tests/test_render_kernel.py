"""The render's CPU kernel against the torch stages (the reference), stage by stage; its
binding, its build and its fallback."""

from __future__ import annotations

import dataclasses
import re

import pytest
import torch

import ruig.render.functional as fn
import ruig.render.pipeline as pipeline
from ruig import native
from ruig.data import ParameterSampler, SamplerConfig
from ruig.errors import InvalidParameterError, UnknownNameError
from ruig.render import RenderParams, Stages, kernel as kernel_module, render

BUILT = native.library_path("ruig.render", "render_kernel") is not None
needs_cc = pytest.mark.skipif(not BUILT, reason="the render kernel was not built at install time (no C compiler)")


def _case(b=3, h=37, w=53, seed=3, smooth=False):
    gen = torch.Generator().manual_seed(seed)
    clean = torch.randint(0, 256, (b, 3, h, w), dtype=torch.uint8, generator=gen)
    range_m = torch.rand(b, h, w, generator=gen) * 8
    if smooth:  # as real depth maps: neighbours within a table node or two, a few jumps
        ramp = 2.0 + 0.1 * torch.linspace(0, 1, w) + 0.5 * torch.linspace(0, 1, h)[:, None]
        jumps = torch.rand(b, h, w, generator=gen) < 0.01
        range_m = torch.where(jumps, range_m, ramp + 0.005 * torch.rand(b, h, w, generator=gen))
    range_m[:, 0, 0] = 0.0  # the first node
    range_m[:, -1, -1] = 1e4  # past the table: its last node
    # the kernel's own parameter set: a parameter that a stage and the sampler gain later is
    # no key of these cases, so these tests keep testing the kernel
    items = [{k: v for k, v in ParameterSampler().sample(0, 0, 11 + i, 2.0).items() if k in kernel_module.KNOWN_PARAMS}
             for i in range(b)]
    for k, (it, water) in enumerate(zip(items, ["I", "IB", "9C", "II", "5C"])):
        it["water"] = water
        it["medium_sigma"], it["medium_seed"] = 0.3, 1000 + k  # an optional parameter, off in the default sampler
    return clean, range_m, RenderParams.collate(items)


def test_kernel_was_built_here():
    if not BUILT:
        pytest.fail("the render kernel was not built at install time: it cannot be checked")
    k = kernel_module.kernel()
    assert k is not None and k.path.is_file()


# Each stage of the fast path, isolated on top of the physics, with the torch functions that
# are its reference. Linear in and out unless the stage is the sRGB curves.
_LINEAR = dict(decode_srgb=False, exposure=False, white_balance=False, noise=False, quantize=False)
STAGES = {
    "physics (underwater_linear)": Stages(**_LINEAR),
    "nonuniform_medium (medium_field)": Stages(**{**_LINEAR, "nonuniform_medium": True}),
    "exposure (auto_exposure, camera_gains)": Stages(**{**_LINEAR, "exposure": True}),
    "white_balance (white_balance_error)": Stages(**{**_LINEAR, "white_balance": True}),
    "noise (sensor_noise)": Stages(**{**_LINEAR, "noise": True}),
    "decode and encode (srgb_to_linear, linear_to_srgb)": Stages.physics_only(),
    "decode only (srgb_to_linear, linear out)": Stages(**{**_LINEAR, "decode_srgb": True, "encode_srgb": False}),
    "encode only (linear in, linear_to_srgb)": Stages(**{**_LINEAR, "encode_srgb": True}),
    "quantize (quantize_8bit)": Stages(decode_srgb=False, exposure=False, white_balance=False, noise=False),
    "encode and quantize (encode_quantize)": Stages(exposure=False, white_balance=False, noise=False),
    "all stages": Stages(nonuniform_medium=True),
}


def stage_mismatches(clean, range_m, params) -> dict[str, str]:
    """Stage -> how the kernel differs from the torch stages, for each stage that does."""
    out = {}
    for name, stages in STAGES.items():
        for image in (clean, clean.float() / 255):
            got = render(image, range_m, params, stages, backend="kernel")
            ref = render(image, range_m, params, stages, backend="torch")
            off = (got.double() - ref.double()).abs()
            if stages.quantize:  # 8-bit levels: one level at most, near level boundaries only
                bad = float(off.max()) > 1 / 255 + 1e-6 or float((off > 1e-6).double().mean()) > 2e-3
            else:
                bad = not torch.allclose(got.double(), ref.double(), rtol=1e-5, atol=2e-6)
            if bad:
                out[name] = f"{image.dtype} input: largest difference {float(off.max()):.3g}"
    return out


@needs_cc
@pytest.mark.parametrize("smooth", [False, True])
def test_every_stage_of_the_kernel_equals_its_torch_function(smooth):
    clean, range_m, params = _case(smooth=smooth)
    bad = stage_mismatches(clean, range_m, params)
    assert not bad, ("the render kernel (ruig/render/render_kernel.c) differs from the torch stage functions "
                     f"in stage(s): {bad}; change the kernel to match, or render with backend='torch'")


def test_decode_and_encode_are_separate_switches():
    """Linear in gives linear out unless the encode is asked for; sRGB in can give linear out."""
    clean, range_m, params = _case(b=1)
    x = clean.float() / 255
    lin = dict(_LINEAR)
    for backend in ("torch", "kernel") if kernel_module.kernel() is not None else ("torch",):
        plain = render(x, range_m, params, Stages(**lin), backend=backend)
        encoded = render(x, range_m, params, Stages(**lin, encode_srgb=True), backend=backend)
        assert torch.allclose(encoded, fn.linear_to_srgb(plain), atol=1e-5)
        both = render(x, range_m, params, Stages(**{**lin, "decode_srgb": True}), backend=backend)
        decoded = render(x, range_m, params, Stages(**{**lin, "decode_srgb": True, "encode_srgb": False}), backend=backend)
        assert torch.allclose(both, fn.linear_to_srgb(decoded), atol=1e-5)
        assert float((both - plain).abs().max()) > 0.05  # the decode is on: another image
    assert Stages(decode_srgb=False).encodes is False and Stages().encodes is True


@needs_cc
def test_a_stage_changed_in_torch_only_is_named(monkeypatch):
    """A researcher's new noise model, in the torch stage alone: the check names that stage
    and no other."""
    clean, range_m, params = _case(b=2)
    real = fn.sensor_noise
    monkeypatch.setattr(fn, "sensor_noise", lambda x, shot, read, seeds, *a, **kw: real(x, 4 * shot, 2 * read, seeds, *a, **kw))
    bad = stage_mismatches(clean, range_m, params)
    assert set(bad) == {"noise (sensor_noise)", "all stages"}


@needs_cc
def test_the_camera_gains_are_one_function_for_both_paths(monkeypatch):
    """camera_gains is the kernel's formula too: an auto-exposure that aims at half the
    target changes both paths alike."""
    clean, range_m, params = _case(b=2)
    params.exposure_target = params.exposure_target * 0.2  # no gain reaches the cap
    stages = STAGES["exposure (auto_exposure, camera_gains)"]
    before = render(clean, range_m, params, stages, backend="kernel")
    real = fn.camera_gains

    def half(means, target, wb, max_gain=fn.MAX_EXPOSURE_GAIN):
        return real(means, None if target is None else 0.5 * target, wb, max_gain)

    monkeypatch.setattr(fn, "camera_gains", half)
    after = render(clean, range_m, params, stages, backend="kernel")
    torch.testing.assert_close(after, before * 0.5, rtol=1e-6, atol=1e-7)
    assert not stage_mismatches(clean, range_m, params)


@needs_cc
@pytest.mark.parametrize("curve", ["srgb_to_linear", "linear_to_srgb"])
def test_tone_curve_tables_follow_the_torch_curves(curve):
    """The kernel's float sRGB decode and encode interpolate a table made from the torch
    functions: within 3e-7 of them in float64 over [0, 1], exact at 0 and 1."""
    kern = kernel_module.kernel()
    f = getattr(fn, curve)
    x = torch.cat([torch.linspace(0, 1, 1_000_001), torch.tensor([1e-9, 1e-6, 0.0031308, 0.04045, 1.0])])
    x = x.float()
    ref = f(x.double().reshape(1, 1, 1, -1).expand(1, 3, 1, -1))[0, 0, 0]
    planes = x.expand(3, -1).contiguous()
    if curve == "linear_to_srgb":  # the camera pass: gain 1, no noise, the encode curve
        got = kern.camera(planes.clone(), [1.0, 1.0, 1.0], 0.0, 0.0, None, kern.curve(f), None)
    else:  # the physics pass with T = 1 and no backscatter: the decoded input itself
        got = torch.empty_like(planes)
        ones, zeros = torch.ones(3, 2), torch.zeros(3, 2)
        kern.physics(planes[:, None], kern.curve(f), torch.zeros(x.numel()), ones, zeros, 1.0, 1.0, torch.zeros(3), got)
    err = (got[0].double() - ref).abs()
    assert float(err.max()) <= 3e-7, f"{curve}: {float(err.max()):.3g} at x = {float(x[err.argmax()])}"
    assert float(got[0, 0]) == 0.0 and abs(float(got[0, -1]) - 1.0) <= 1e-7


@needs_cc
@pytest.mark.parametrize("dtype", [torch.uint8, torch.float32])
@pytest.mark.parametrize("stages", [Stages(quantize=False), Stages(**_LINEAR)], ids=["srgb", "linear"])
def test_kernel_reads_strided_inputs_in_place(dtype, stages):
    """Channels-last, 4-channel and cropped images give the planar image's render exactly:
    the kernel reads them through their strides (float input included, no copy)."""
    clean, range_m, params = _case(b=2)
    planar = clean if dtype == torch.uint8 else clean.float() / 255
    ref = render(planar, range_m, params, stages, backend="kernel")
    torch.testing.assert_close(ref, render(planar, range_m, params, stages, backend="torch"), rtol=1e-5, atol=2e-6)
    hwc = planar.permute(0, 2, 3, 1).contiguous().permute(0, 3, 1, 2)  # channels-last, as images are read
    assert hwc.stride(1) == 1
    torch.testing.assert_close(render(hwc, range_m, params, stages), ref, rtol=0, atol=0)
    alpha = torch.ones_like(planar[:, :1])
    rgba = torch.cat([planar, alpha], 1).permute(0, 2, 3, 1).contiguous().permute(0, 3, 1, 2)[:, :3]  # 4-value pixels
    torch.testing.assert_close(render(rgba, range_m, params, stages), ref, rtol=0, atol=0)
    wide = torch.zeros(2, 3, 37, 60, dtype=dtype)
    wide[..., :53] = planar
    torch.testing.assert_close(render(wide[..., :53], range_m, params, stages), ref, rtol=0, atol=0)  # rows apart


def test_gradients_and_float64_render_with_the_torch_stages():
    clean, range_m, params = _case(b=1)
    x = (clean.double() / 255).requires_grad_(True)
    out = render(x, range_m.double(), params, Stages(quantize=False))
    assert out.dtype == torch.float64 and out.requires_grad
    y = (clean.float() / 255).requires_grad_(True)
    render(y, range_m, params, Stages(quantize=False)).sum().backward()
    assert y.grad is not None and float(y.grad.abs().sum()) > 0


def test_backend_is_an_argument_with_clear_refusals():
    clean, range_m, params = _case(b=1)
    with pytest.raises(UnknownNameError, match="render backend"):
        render(clean, range_m, params, backend="fast")
    with pytest.raises(InvalidParameterError, match="cannot run: it reads uint8 or float32 images, not torch.float64"):
        render(clean.double() / 255, range_m, params, backend="kernel")
    with pytest.raises(InvalidParameterError, match="cannot run: it renders grey reflectors only"):
        render(clean, range_m, params, Stages(reflectance=True), backend="kernel")
    with pytest.raises(InvalidParameterError, match="cannot run: it computes no gradients"):
        render((clean.float() / 255).requires_grad_(True), range_m, params, backend="kernel")


@dataclasses.dataclass
class _NoiseRowParams(RenderParams):
    """RenderParams with one more sampled parameter, as a researcher adds one."""

    noise_row: torch.Tensor | None = dataclasses.field(default=None, metadata={"dtype": torch.float32})


@needs_cc
def test_a_parameter_the_kernel_does_not_know_sends_the_render_to_torch(monkeypatch):
    items = [dict(ParameterSampler().sample(0, 0, i, 2.0), noise_row=0.01 * i) for i in range(2)]
    params = _NoiseRowParams.collate(items)
    assert torch.equal(params.noise_row, torch.tensor([0.0, 0.01]))  # filled from the samples' key
    clean, range_m, _ = _case(b=2)
    monkeypatch.setattr(pipeline, "_WARNED_UNKNOWN", set())
    with pytest.warns(RuntimeWarning, match="does not know the parameter\\(s\\) noise_row"):
        got = render(clean, range_m, params)
    torch.testing.assert_close(got, render(clean, range_m, params, backend="torch"), rtol=0, atol=0)
    with pytest.raises(InvalidParameterError, match="noise_row"):
        render(clean, range_m, params, backend="kernel")


def test_collate_names_a_missing_parameter():
    item = ParameterSampler().sample(0, 0, 0, 2.0)
    del item["noise_read"]
    with pytest.raises(InvalidParameterError, match="sample parameters lack 'noise_read'"):
        RenderParams.collate([item])


@pytest.mark.parametrize("module", ["ruig.render.kernel", "ruig.metrics.kernel"])
def test_bindings_come_from_the_c_prototypes(module):
    """Every entry point of a kernel source gets its ctypes from its own prototype: one
    argument per C parameter, pointers as pointers, sizes as int64."""
    import ctypes
    import importlib
    import re

    source = importlib.import_module(module).kernel_source()
    points = native.entry_points(source)
    exported = re.findall(r"^(?!static)[A-Za-z_][\w \t*]*?\b(ruig_\w+)\s*\(", source, flags=re.MULTILINE)
    assert sorted(points) == sorted(set(exported)) and points
    for name, (args, _) in points.items():
        proto = re.search(rf"\b{name}\s*\(([^)]*)\)", source).group(1)
        params = [] if proto.strip() in ("", "void") else proto.split(",")
        assert len(args) == len(params), name
        for decl, arg in zip(params, args):
            assert (arg is ctypes.c_void_p) == ("*" in decl), f"{name}: {decl}"
            if "int64_t" in decl and "*" not in decl:
                assert arg is ctypes.c_int64
    with pytest.raises(TypeError, match="C type 'size_t' has no ctypes binding"):
        native.entry_points("size_t ruig_bad(size_t n) {\n")


@pytest.mark.slow
@needs_cc
def test_baseline_build_equals_the_torch_stages(tmp_path):
    """The default-target build (what a CPU without AVX runs) gives the same images."""
    lib = native.compile_library(native.source_path("ruig.render", "render_kernel"), tmp_path / "baseline.so")
    assert lib is not None
    k = kernel_module.load_kernel(lib)
    assert k.level == "default"
    saved = kernel_module.kernel
    kernel_module.kernel = lambda: k
    try:
        for smooth in (False, True):
            clean, range_m, params = _case(b=2, smooth=smooth)
            assert not stage_mismatches(clean, range_m, params)
    finally:
        kernel_module.kernel = saved


def test_a_kernel_not_built_falls_back_with_a_warning(monkeypatch):
    monkeypatch.setattr(native, "library_path", lambda package, name: None)
    kernel_module.kernel.cache_clear()
    try:
        with pytest.warns(RuntimeWarning, match="the render's fast path is not available \\(it was not built"):
            assert kernel_module.kernel() is None
        clean, range_m, params = _case(b=1)
        assert render(clean, range_m, params).shape == clean.shape  # the torch stages
        with pytest.raises(InvalidParameterError, match="cannot run: it is not available"):
            render(clean, range_m, params, backend="kernel")
    finally:
        kernel_module.kernel.cache_clear()


def test_switch_off(monkeypatch):
    monkeypatch.setenv(native.ENV_SWITCH, "0")
    kernel_module.kernel.cache_clear()
    try:
        assert kernel_module.kernel() is None
    finally:
        kernel_module.kernel.cache_clear()


@needs_cc
@pytest.mark.parametrize("bad, message", [(float("nan"), "NaN or Inf"), (float("inf"), "NaN or Inf"),
                                          (-0.5, "negative")])
def test_kernel_finds_one_bad_range_anywhere(bad, message):
    """The kernel checks the range in its own pass: one bad pixel of the second sample, in a
    full chunk or in the last, partial one, is found and named."""
    clean, range_m, params = _case(b=2, h=23, w=23)  # 529 pixels: two chunks of 256 and a tail
    for flat in (3, 300, 528):
        r = range_m.clone()
        r[1].view(-1)[flat] = bad
        for backend in ("kernel", "torch"):
            with pytest.raises(InvalidParameterError, match=message):
                render(clean, r, params, backend=backend)


@needs_cc
def test_kernel_caps_the_exposure_gain_as_the_torch_stages():
    """A dark frame (deep, turbid, far) needs more than MAX_EXPOSURE_GAIN, and a black one
    (no light, no veil) would divide by zero: both paths cap the gain alike."""
    clean, range_m, params = _case(b=2)
    params.water = ["9C", "9C"]
    params.depth_m = torch.tensor([20.0, 20.0], dtype=torch.float64)
    params.k_veil = torch.tensor([0.05, 0.0])
    clean[1] = 0
    far = range_m + 6.0
    linear_io = Stages(decode_srgb=False, quantize=False, noise=False, white_balance=False)
    got = render(clean, far, params, linear_io, backend="kernel")
    torch.testing.assert_close(got, render(clean, far, params, linear_io, backend="torch"), rtol=1e-5, atol=2e-6)
    assert torch.equal(got[1], torch.zeros_like(got[1]))  # black stays black
    plain = render(clean, far, params, Stages(**_LINEAR))
    lit = plain[0] > 1e-7
    assert float(plain[0].max()) * fn.MAX_EXPOSURE_GAIN < 1  # nothing clipped at 1
    torch.testing.assert_close(got[0][lit] / plain[0][lit], torch.full_like(plain[0][lit], fn.MAX_EXPOSURE_GAIN),
                               rtol=1e-5, atol=0)


def test_half_precision_input_renders_with_the_torch_stages():
    """The kernel reads uint8 or float32 only: float16 images render through the torch
    stages, in half precision as every stage function follows its input's dtype, and give
    what their float32 copies give within half precision."""
    clean, range_m, params = _case(b=2)
    as_float = clean.float() / 255
    unq = Stages(quantize=False)
    assert "float16" in kernel_module.fast_path_refusal(as_float.half(), params, unq)
    half = render(as_float.half(), range_m, params, unq)
    assert half.dtype == torch.float16
    torch.testing.assert_close(half.float(), render(as_float, range_m, params, unq), rtol=0, atol=4e-3)


@needs_cc
def test_shared_noise_moves_the_noise_from_colour_to_lightness_on_both_paths():
    # A flat grey patch, read noise only (0.004, the same sigma in every channel; shot noise
    # would scale it by each channel's level): with noise_shared 1 a pixel's three
    # channels get the same draw, so the noise leaves the YCbCr chroma and stays in luma; 0.5
    # halves the chroma variance; each share renders the same on the kernel and the torch stages.
    clean = torch.full((3, 3, 48, 48), 0.3)
    range_m = torch.zeros(3, 48, 48)
    items = [dict(ParameterSampler().sample(0, 0, i, 2.0), noise_shot=0.0, noise_read=0.004, noise_shared=s)
             for i, s in enumerate((0.0, 0.5, 1.0))]
    params = RenderParams.collate(items)
    stages = Stages(decode_srgb=False, exposure=False, white_balance=False, quantize=False)
    got = render(clean, range_m, params, stages, backend="kernel")
    torch.testing.assert_close(got, render(clean, range_m, params, stages, backend="torch"), rtol=1e-5, atol=2e-6)
    noise = got - got.mean(dim=(-2, -1), keepdim=True)
    grey = noise.mean(1)  # the lightness part
    colour = (noise - grey[:, None]).pow(2).mean(dim=(1, 2, 3))
    luma = grey.pow(2).mean(dim=(1, 2))
    sigma2 = 0.004**2
    assert float(colour[2]) < 1e-6 * sigma2 and abs(float(luma[2]) / sigma2 - 1) < 0.05  # all the noise in lightness
    assert abs(float(colour[0]) / (sigma2 * 2 / 3) - 1) < 0.05  # independent: 2/3 of the variance is colour
    assert abs(float(colour[1] / colour[0]) - 0.5) < 0.05  # half the colour noise
    # the default sampler emits no such key, and bad shares are refused by name
    assert "noise_shared" not in ParameterSampler().sample(0, 0, 0, 2.0)
    assert "noise_shared" in SamplerConfig().omitted_keys
    with pytest.raises(InvalidParameterError, match=re.escape("noise_shared must be [lo, hi] within [0, 1]")):
        SamplerConfig(noise_shared=(0.5, 1.5))
    params.noise_shared[0] = 1.5
    with pytest.raises(InvalidParameterError, match="noise_shared must be in \\[0, 1\\]"):
        render(clean, range_m, params, stages)
