"""The fused C render kernel against the torch code it replaces, its build and its fallback."""

from __future__ import annotations

import shutil

import pytest
import torch

from ruig.data import ParameterSampler
from ruig.render import RenderParams, Stages, render
from ruig.render import native

HAVE_CC = native.find_compiler() is not None


def _torch_render(monkeypatch, *args, **kw):
    with monkeypatch.context() as m:
        m.setattr(native, "kernel", lambda: None)
        return render(*args, **kw)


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
    items = [ParameterSampler().sample(0, 0, 11 + i, 2.0) for i in range(b)]
    for it, water in zip(items, ["I", "IB", "9C", "II", "5C"]):
        it["water"] = water
    return clean, range_m, RenderParams.collate(items)


def test_kernel_builds_here():
    if not HAVE_CC:
        pytest.fail("no C compiler on this machine: the fused kernel cannot be checked")
    k = native.kernel()
    assert k is not None and k.path.is_file()


STAGE_SETS = {
    "all": Stages(),
    "unquantised": Stages(quantize=False),
    "no_noise": Stages(noise=False),
    "no_exposure_wb": Stages(exposure=False, white_balance=False),
    "linear_io": Stages(decode_srgb=False),
    "physics_only": Stages.physics_only(),
}


@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler")
@pytest.mark.parametrize("smooth", [False, True])
@pytest.mark.parametrize("name", list(STAGE_SETS))
def test_kernel_equals_torch_path(monkeypatch, name, smooth):
    stages = STAGE_SETS[name]
    clean, range_m, params = _case(smooth=smooth)
    if smooth:  # the input is what real depth gives: most runs of 16 pixels within three consecutive nodes
        from ruig.optics import batch_optics

        step = float(batch_optics(params.water, params.camera, params.depth_m).range_step_m[0])
        nodes = (range_m[0].flatten()[: 16 * (range_m[0].numel() // 16)] / step).long().reshape(-1, 16)
        assert float(((nodes - nodes[:, :1]).abs().amax(1) <= 1).float().mean()) > 0.6
    calls = []
    kern = native.kernel()
    with monkeypatch.context() as m:  # the default render goes through the kernel
        m.setattr(kern, "render", lambda *a: calls.append(1) or native.Kernel.render(kern, *a))
        got = render(clean, range_m, params, stages)
    assert calls == [1]
    ref = _torch_render(monkeypatch, clean, range_m, params, stages)
    assert got.shape == ref.shape == clean.shape and got.dtype == torch.float32
    if stages.quantize:
        assert torch.all((got * 255).round() == got * 255)
        off = (got - ref).abs()
        assert float(off.max()) <= 1 / 255 + 1e-6  # one level at most, where rounding differs
        assert float((off > 0).float().mean()) < 2e-3
    else:
        torch.testing.assert_close(got, ref, rtol=1e-5, atol=2e-6)


@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler")
def test_kernel_reads_strided_and_float_inputs(monkeypatch):
    clean, range_m, params = _case(b=2)
    unq = Stages(quantize=False)
    ref = render(clean, range_m, params, unq)
    hwc = clean.permute(0, 2, 3, 1).contiguous().permute(0, 3, 1, 2)  # channels-last, as images are read
    torch.testing.assert_close(render(hwc, range_m, params, unq), ref, rtol=0, atol=0)
    alpha = torch.full_like(clean[:, :1], 255)
    rgba = torch.cat([clean, alpha], 1).permute(0, 2, 3, 1).contiguous().permute(0, 3, 1, 2)[:, :3]  # 4-byte pixels
    torch.testing.assert_close(render(rgba, range_m, params, unq), ref, rtol=0, atol=0)
    cropped = torch.randint(0, 256, (2, 3, 37, 60), dtype=torch.uint8)
    cropped[..., :53] = clean
    torch.testing.assert_close(render(cropped[..., :53], range_m, params, unq), ref, rtol=0, atol=0)
    as_float = clean.float() / 255
    torch.testing.assert_close(render(as_float, range_m, params, unq),
                               _torch_render(monkeypatch, as_float, range_m, params, unq), rtol=1e-5, atol=2e-6)


@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler")
def test_kernel_keeps_gradients_and_float64_on_torch():
    clean, range_m, params = _case(b=1)
    x = (clean.double() / 255).requires_grad_(True)
    out = render(x, range_m.double(), params, Stages(quantize=False))
    assert out.dtype == torch.float64 and out.requires_grad
    y = (clean.float() / 255).requires_grad_(True)
    render(y, range_m, params, Stages(quantize=False)).sum().backward()
    assert y.grad is not None and float(y.grad.abs().sum()) > 0


def _cpu_flags() -> set[str]:
    try:
        with open("/proc/cpuinfo") as f:
            return next((set(line.split(":", 1)[1].split()) for line in f if line.startswith("flags")), set())
    except OSError:
        return set()


#: Builds besides this machine's: the portable loops (no -march), and the AVX2 loops where the
#: CPU runs them.
OTHER_BUILDS = {"portable": (native.flag_sets()[-1], "portable"),
                "avx2": (native.flag_sets()[-1] + ("-mavx2", "-mfma"), "avx2")}


def _other_build(name, tmp_path):
    flags, loops = OTHER_BUILDS[name]
    if name == "avx2" and not {"avx2", "fma"} <= _cpu_flags():
        pytest.skip("this CPU does not run AVX2 with FMA")
    k = native.load_kernel(tmp_path, flags=[flags])
    assert k is not None and k.loops == loops
    assert k.layout == ("node-major" if loops == "portable" else "planes")
    return k


@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler")
def test_native_build_runs_the_widest_loops_of_this_cpu():
    cpu = _cpu_flags()
    if {"avx512f", "avx512bw", "avx512vl", "avx512vbmi"} <= cpu:
        expected = "avx512"
    elif {"avx2", "fma"} <= cpu:
        expected = "avx2"
    else:
        expected = "portable"
    assert native.kernel().loops == expected


@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler")
@pytest.mark.parametrize("build", list(OTHER_BUILDS))
def test_other_builds_equal_the_torch_code(tmp_path, monkeypatch, build):
    """The loops that other machines build give the torch code's images too: random and
    smooth ranges, interleaved and planar 8-bit input, partial last steps, 8-bit output."""
    k = _other_build(build, tmp_path)
    for smooth in (False, True):
        clean, range_m, params = _case(b=2, smooth=smooth)
        hwc = clean.permute(0, 2, 3, 1).contiguous().permute(0, 3, 1, 2)
        for stages in (Stages(quantize=False), Stages()):
            ref = _torch_render(monkeypatch, clean, range_m, params, stages)
            with monkeypatch.context() as m:
                m.setattr(native, "kernel", lambda: k)
                for image in (clean, hwc):
                    got = render(image, range_m, params, stages)
                    if stages.quantize:
                        off = (got - ref).abs()
                        assert float(off.max()) <= 1 / 255 + 1e-6 and float((off > 0).float().mean()) < 2e-3
                    else:
                        torch.testing.assert_close(got, ref, rtol=1e-5, atol=2e-6)
    assert len(list(tmp_path.glob("grey_kernel-*.so"))) == 1
    assert native.load_kernel(tmp_path, flags=[OTHER_BUILDS[build][0]]).path == k.path  # built once, reused


def test_no_compiler_falls_back_with_a_warning(tmp_path, monkeypatch):
    monkeypatch.setattr(native, "find_compiler", lambda: None)
    monkeypatch.setenv("RUIG_CACHE_DIR", str(tmp_path))
    native.kernel.cache_clear()
    try:
        with pytest.warns(RuntimeWarning, match="no C compiler"):
            assert native.kernel() is None
        clean, range_m, params = _case(b=1)
        out = render(clean, range_m, params)  # the torch code
        assert out.shape == clean.shape
    finally:
        native.kernel.cache_clear()


def test_refusing_compiler_and_switch_off(tmp_path, monkeypatch):
    false = shutil.which("false")
    assert native.build_kernel(false, native.flag_sets()[-1], tmp_path) is None
    assert native.load_kernel(tmp_path, cc=false) is None
    assert not list(tmp_path.glob("*.so"))
    monkeypatch.setenv(native.ENV_SWITCH, "0")
    native.kernel.cache_clear()
    try:
        assert native.kernel() is None
    finally:
        native.kernel.cache_clear()


@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler")
@pytest.mark.parametrize("build", ["native", *OTHER_BUILDS])
def test_kernel_tables_are_values_and_slopes_in_the_builds_layout(tmp_path, build):
    from ruig.optics.lut import range_slopes

    kern = native.kernel() if build == "native" else _other_build(build, tmp_path)
    gen = torch.Generator().manual_seed(9)
    n = 41
    t, kb = torch.rand(2, 3, n, generator=gen), torch.rand(2, 3, n, generator=gen)
    k_veil = [0.37, 1.9]
    kbk = kb * torch.tensor(k_veil)[:, None, None]  # as the torch code scales it
    quantities = (t, kbk, range_slopes(t), range_slopes(kbk))
    if kern.layout == "node-major":
        expected = torch.zeros(2, n, 16)
        for j, plane in enumerate(quantities):
            expected[:, :, 4 * j:4 * j + 3] = plane.transpose(1, 2)
        got = kern.rows(t, kb, k_veil).reshape(2, n, 16)
        assert torch.equal(got[:, -1, 8:], torch.zeros(2, 8))  # no slope past the last node
    else:
        expected = torch.zeros(2, 12, n + 32)
        expected[..., :n] = torch.cat(quantities, 1)
        got = kern.rows(t, kb, k_veil).reshape(2, 12, n + 32)
        assert torch.equal(got[:, 6:, n - 1], torch.zeros(2, 6))  # no slope past the last node
    assert torch.equal(got, expected)


@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler")
@pytest.mark.parametrize("bad, message", [(float("nan"), "NaN or Inf"), (float("inf"), "NaN or Inf"),
                                          (-0.5, "negative")])
def test_kernel_finds_one_bad_range_anywhere(monkeypatch, bad, message):
    """The kernel checks the range in its own pass: one bad pixel of the second sample, in a
    full step of 16 pixels or in the last, partial one, is found and named."""
    from ruig.errors import InvalidParameterError

    clean, range_m, params = _case(b=2, h=5, w=7)  # 35 pixels: two steps of 16 and a tail of 3
    calls = []
    kern = native.kernel()
    for flat in (3, 20, 34):
        r = range_m.clone()
        r[1].view(-1)[flat] = bad
        with monkeypatch.context() as m:
            m.setattr(kern, "render", lambda *a: calls.append(1) or native.Kernel.render(kern, *a))
            with pytest.raises(InvalidParameterError, match=message):
                render(clean, r, params)
        with pytest.raises(InvalidParameterError, match=message):
            _torch_render(monkeypatch, clean, r, params)
    assert len(calls) == 3


@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler")
def test_kernel_caps_the_exposure_gain_as_the_torch_code(monkeypatch):
    """A dark frame (deep, turbid, far) needs more than MAX_EXPOSURE_GAIN, and a black one
    (no light, no veil) would divide by zero: both paths cap the gain alike."""
    from ruig.render.functional import MAX_EXPOSURE_GAIN

    clean, range_m, params = _case(b=2)
    params.water = ["9C", "9C"]
    params.depth_m = torch.tensor([20.0, 20.0], dtype=torch.float64)
    params.k_veil = torch.tensor([0.05, 0.0])
    clean[1] = 0
    far = range_m + 6.0
    linear_io = Stages(decode_srgb=False, quantize=False, noise=False, white_balance=False)
    got = render(clean, far, params, linear_io)
    torch.testing.assert_close(got, _torch_render(monkeypatch, clean, far, params, linear_io), rtol=1e-5, atol=2e-6)
    assert torch.equal(got[1], torch.zeros_like(got[1]))  # black stays black
    plain = render(clean, far, params, Stages(decode_srgb=False, exposure=False, quantize=False, noise=False,
                                              white_balance=False))
    lit = plain[0] > 1e-7
    assert float(plain[0].max()) * MAX_EXPOSURE_GAIN < 1  # nothing clipped at 1
    torch.testing.assert_close(got[0][lit] / plain[0][lit], torch.full_like(plain[0][lit], MAX_EXPOSURE_GAIN),
                               rtol=1e-5, atol=0)


@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler")
def test_half_precision_input_goes_to_the_torch_code():
    """The kernel reads uint8 or float32 only: float16 images render through the torch code
    (float32 out), as their float32 copies do within half precision."""
    clean, range_m, params = _case(b=2)
    as_float = clean.float() / 255
    calls = []
    kern = native.kernel()
    unq = Stages(quantize=False)
    with pytest.MonkeyPatch.context() as m:
        m.setattr(kern, "render", lambda *a: calls.append(1) or native.Kernel.render(kern, *a))
        half = render(as_float.half(), range_m, params, unq)
    assert calls == [] and half.dtype == torch.float32
    torch.testing.assert_close(half, render(as_float, range_m, params, unq), rtol=0, atol=2e-3)
