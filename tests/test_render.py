"""Renderer physics against ruig.optics.wideband, limits, gradients, reflectance mode, errors."""

from __future__ import annotations

import math
import re

import kornia
import pytest
import torch

from ruig.errors import InvalidParameterError, UnknownNameError
from ruig.optics import WATER_TYPES, wideband
from ruig.render import RenderParams, Renderer, Stages, depth_to_range, render, render_one


def lin(x):
    return kornia.color.rgb_to_linear_rgb(x)


@pytest.mark.parametrize("water", WATER_TYPES)
@pytest.mark.parametrize("depth_m", [0.0, 3.0, 11.0])
def test_flat_image_matches_paper_eq7(water, depth_m):
    grey = 0.6
    r = 1.5
    clean = torch.full((3, 4, 5), grey, dtype=torch.float64)
    out = render_one(clean, torch.full((4, 5), r, dtype=torch.float64), water=water, depth_m=depth_m)
    wb = wideband(water, depth_m, r)
    j = float(lin(clean[None])[0, 0, 0, 0])
    expected = torch.tensor(wb.render_grey(j), dtype=torch.float64)
    got = lin(out[None])[0, :, 0, 0]
    torch.testing.assert_close(got, expected.clamp(max=1.0), rtol=2e-3, atol=1e-6)
    assert torch.all(out == out[:, :1, :1])  # flat in, flat out


def test_zero_range_at_surface_returns_clean():
    clean = torch.rand(3, 6, 7, generator=torch.Generator().manual_seed(0))
    out = render_one(clean, torch.zeros(6, 7), water="9C", depth_m=0.0)
    torch.testing.assert_close(out, clean, atol=2e-5, rtol=0)


def test_zero_range_at_depth_is_vertical_transmission():
    clean = torch.full((3, 2, 2), 0.8, dtype=torch.float64)
    out = render_one(clean, torch.zeros(2, 2, dtype=torch.float64), water="III", depth_m=6.0)
    wb = wideband("III", 6.0, 0.0)
    torch.testing.assert_close(lin(out[None])[0, :, 0, 0], lin(clean[None])[0, :, 0, 0] * torch.tensor(wb.t_vertical, dtype=torch.float64), rtol=1e-3, atol=1e-7)


@pytest.mark.parametrize("water", ["I", "II", "7C"])
def test_far_pixels_tend_to_veiling_light_and_near_keeps_more_scene(water):
    # a checkerboard seen at increasing range: its contrast must fall monotonically
    h, w = 8, 64
    board = (torch.arange(w) % 2).float().expand(3, h, w).clone() * 0.8 + 0.1
    ranges = torch.linspace(0.1, 400.0, w).expand(h, w)
    out = render_one(board, ranges, water=water, depth_m=4.0)
    lin_out = lin(out[None])[0]
    contrast = (lin_out[:, :, 0::2] - lin_out[:, :, 1::2]).abs().mean(dim=(0, 1))
    assert torch.all(contrast[1:] <= contrast[:-1] + 1e-6) and contrast[-1] < 1e-3 < contrast[0]
    b_inf = torch.tensor(wideband(water, 4.0, 1.0).b_inf)
    torch.testing.assert_close(lin_out[:, 0, -1], b_inf.float(), rtol=2e-3, atol=1e-5)


def test_depth_to_range_matches_formula():
    depth = torch.full((1, 5, 7), 2.0, dtype=torch.float64)
    fx, fy, cx, cy = 4.0, 5.0, 3.0, 2.0
    r = depth_to_range(depth, torch.tensor([[fx, fy, cx, cy]], dtype=torch.float64))
    assert float(r[0, 2, 3]) == pytest.approx(2.0)  # principal point: range = z
    expected = 2.0 * math.sqrt(1 + ((6 - cx) / fx) ** 2 + ((4 - cy) / fy) ** 2)
    assert float(r[0, 4, 6]) == pytest.approx(expected, rel=1e-12)


def test_depth_to_range_equals_kornia_back_projection():
    depth = torch.rand(2, 9, 13, dtype=torch.float64) * 5 + 0.5
    intr = torch.tensor([[10.0, 11.0, 6.2, 4.1], [7.0, 7.5, 5.0, 3.0]], dtype=torch.float64)
    k = torch.zeros(2, 3, 3, dtype=torch.float64)
    k[:, 0, 0], k[:, 1, 1], k[:, 0, 2], k[:, 1, 2], k[:, 2, 2] = intr[:, 0], intr[:, 1], intr[:, 2], intr[:, 3], 1
    points = kornia.geometry.depth.depth_to_3d_v2(depth, k)
    torch.testing.assert_close(depth_to_range(depth, intr), points.norm(dim=-1), rtol=1e-12, atol=1e-12)


@pytest.mark.slow
def test_gradcheck_float64():
    gen = torch.Generator().manual_seed(1)
    clean = torch.rand(2, 3, 3, 4, dtype=torch.float64, generator=gen).mul(0.8).add(0.1).requires_grad_()
    rng_m = torch.rand(2, 3, 4, dtype=torch.float64, generator=gen) * 3 + 0.2
    params = RenderParams.plain(["I", "5C"], [2.0, 6.0])
    params.noise_shot[:] = 1e-4
    params.noise_read[:] = 1e-3
    params.wb_gains = torch.tensor([[1.1, 1.0, 0.9], [0.95, 1.0, 1.05]])
    params.noise_seed = torch.tensor([3, 4])
    stages = Stages(quantize=False, reflectance=True)
    assert torch.autograd.gradcheck(lambda x: render(x, rng_m, params, stages), (clean,), eps=1e-6, atol=1e-5)


def test_quantisation_passes_gradient_and_lands_on_8bit_levels():
    clean = torch.rand(1, 3, 4, 4).requires_grad_()
    out = render(clean, torch.ones(1, 4, 4), RenderParams.plain(["II"], [3.0]), Stages(noise=False))
    levels = out.detach() * 255
    torch.testing.assert_close(levels, levels.round(), atol=1e-4, rtol=0)
    out.sum().backward()
    assert clean.grad.abs().sum() > 0


def test_module_equals_function_and_noise_is_replayable():
    clean = torch.rand(2, 3, 8, 8, generator=torch.Generator().manual_seed(2))
    rng_m = torch.full((2, 8, 8), 2.0)
    params = RenderParams.plain(["IB", "3C"], [4.0, 4.0])
    params.noise_shot[:] = 0.002
    params.noise_seed = torch.tensor([11, 12])
    a = Renderer()(clean, rng_m, params)
    b = render(clean, rng_m, params)
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    params.noise_seed = torch.tensor([11, 13])
    c = render(clean, rng_m, params)
    assert torch.equal(a[0], c[0]) and not torch.equal(a[1], c[1])


def test_float32_and_float64_agree():
    clean = torch.rand(1, 3, 8, 8, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    rng_m = torch.rand(1, 8, 8, dtype=torch.float64) * 5
    p = RenderParams.plain(["1C"], [7.0])
    torch.testing.assert_close(render(clean.float(), rng_m.float(), p, Stages.physics_only()),
                               render(clean, rng_m, p, Stages.physics_only()).float(), atol=1e-5, rtol=0)


def test_reflectance_mode():
    p = RenderParams.plain(["I"], [5.0])
    stages = Stages(reflectance=True, exposure=False, white_balance=False, noise=False, quantize=False)
    grey = torch.full((1, 3, 2, 2), 0.7, dtype=torch.float64)
    rng_m = torch.full((1, 2, 2), 5.0, dtype=torch.float64)
    torch.testing.assert_close(render(grey, rng_m, p, stages), render(grey, rng_m, p, Stages.physics_only()), atol=1e-6, rtol=0)
    colour = torch.tensor([0.8, 0.2, 0.1], dtype=torch.float64).reshape(1, 3, 1, 1).expand(1, 3, 2, 2)
    at_surface = render(colour, torch.zeros(1, 2, 2, dtype=torch.float64), RenderParams.plain(["I"], [0.0]), stages)
    torch.testing.assert_close(at_surface, colour, atol=1e-6, rtol=0)
    # A red object attenuates about twice as fast as a white one in type I water.
    red = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64).reshape(1, 3, 1, 1)
    nov = Stages(reflectance=True, decode_srgb=False, exposure=False, white_balance=False, noise=False, quantize=False)
    p0 = RenderParams.plain(["I"], [5.0])
    p0.k_veil = torch.zeros(1)
    near = render(red, torch.zeros(1, 1, 1, dtype=torch.float64), p0, nov)[0, 0, 0, 0]
    far = render(red, torch.full((1, 1, 1), 5.0, dtype=torch.float64), p0, nov)[0, 0, 0, 0]
    beta_red = -math.log(float(far / near)) / 5.0
    assert 1.8 < beta_red / wideband("I", 5.0, 5.0).beta_d[0] < 2.5


def test_bad_input_errors():
    img = torch.rand(3, 4, 4)
    with pytest.raises(InvalidParameterError, match="negative"):
        render_one(img, torch.full((4, 4), -1.0), water="I", depth_m=1.0)
    with pytest.raises(InvalidParameterError, match="NaN or Inf"):
        render_one(img, torch.full((4, 4), float("nan")), water="I", depth_m=1.0)
    with pytest.raises(InvalidParameterError, match="depth_m"):
        render_one(img, torch.ones(4, 4), water="I", depth_m=-3.0)
    with pytest.raises(UnknownNameError, match="valid choices"):
        render_one(img, torch.ones(4, 4), water="IV", depth_m=1.0)
    with pytest.raises(InvalidParameterError, match=r"\(3, H, W\)"):
        render_one(torch.rand(4, 4), torch.ones(4, 4), water="I", depth_m=1.0)
    clean, two = torch.zeros(2, 3, 4, 6, dtype=torch.uint8), RenderParams.plain(["I", "I"], [1.0, 2.0])
    for bad in (torch.ones(2, 6, 4), torch.ones(1, 4, 6), torch.ones(2, 4, 5)):  # transposed, one for two, narrower
        with pytest.raises(InvalidParameterError, match=r"range_m must be \(B, H, W\) = \(2, 4, 6\)"):
            render(clean, bad, two)
    with pytest.raises(InvalidParameterError, match="params hold 1 samples, clean 2"):
        render(clean, torch.ones(2, 4, 6), RenderParams.plain(["I"], [1.0]))


def test_uint8_decode_table_equals_kornia():
    from ruig.render import srgb_to_linear

    levels = torch.arange(256, dtype=torch.uint8).reshape(1, 1, 16, 16).expand(1, 3, 16, 16)
    torch.testing.assert_close(srgb_to_linear(levels), lin(levels.float() / 255), atol=3e-7, rtol=0)  # float32 ulps
    clean = torch.randint(0, 256, (1, 3, 8, 8), dtype=torch.uint8, generator=torch.Generator().manual_seed(4))
    params = RenderParams.plain(["II"], [3.0])
    a = render(clean, torch.full((1, 8, 8), 2.0), params, Stages.physics_only())
    b = render(clean.float() / 255, torch.full((1, 8, 8), 2.0), params, Stages.physics_only())
    torch.testing.assert_close(a, b, atol=1e-6, rtol=0)


def test_nonuniform_medium_field_and_stage():
    from ruig.render.functional import medium_field

    seeds = torch.tensor([7, 8])
    f = medium_field((2, 64, 80), torch.tensor([0.3, 0.3]), seeds, dtype=torch.float64)
    assert torch.equal(f, medium_field((2, 64, 80), torch.tensor([0.3, 0.3]), seeds, dtype=torch.float64))
    assert abs(float(f.mean()) - 1.0) < 0.1 and float(f.log().std()) == pytest.approx(0.3, rel=0.05)
    a, b = f[:, 1:].flatten(), f[:, :-1].flatten()
    assert float(torch.corrcoef(torch.stack([a, b]))[0, 1]) > 0.98  # smooth: neighbours almost equal
    assert torch.allclose(medium_field((1, 8, 8), torch.tensor([0.0]), seeds[:1]), torch.ones(1, 8, 8))
    clean = torch.rand(2, 3, 64, 80, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    rng_m = torch.full((2, 64, 80), 2.0, dtype=torch.float64)
    p = RenderParams.plain(["II", "3C"], [4.0, 4.0])
    p.medium_sigma, p.medium_seed = torch.tensor([0.3, 0.3]), seeds
    on = Stages(exposure=False, white_balance=False, noise=False, quantize=False, nonuniform_medium=True)
    expected = render(clean, rng_m * f, p, Stages.physics_only())
    torch.testing.assert_close(render(clean, rng_m, p, on), expected)
    assert not torch.allclose(render(clean, rng_m, p, Stages.physics_only()), expected)


def test_forward_scatter_blurs_far_more_than_near():
    edge = torch.zeros(1, 3, 32, 64, dtype=torch.float64)
    edge[..., :, 32:] = 1.0
    near, far = torch.full((1, 32, 64), 0.5, dtype=torch.float64), torch.full((1, 32, 64), 8.0, dtype=torch.float64)
    from ruig.render.functional import forward_scatter

    px = torch.tensor([0.5])
    sharp_n = forward_scatter(edge, near, px)[0, 0, 16]
    sharp_f = forward_scatter(edge, far, px)[0, 0, 16]
    width = lambda row: int(((row > 0.05) & (row < 0.95)).sum())  # noqa: E731
    assert width(sharp_f) > width(sharp_n) >= 0
    torch.testing.assert_close(forward_scatter(edge, far, torch.tensor([0.0])), edge)
    # the stage changes only the direct signal: a flat image is unchanged by the blur
    flat = torch.full((1, 3, 16, 16), 0.5, dtype=torch.float64)
    p = RenderParams.plain(["II"], [3.0])
    p.forward_scatter_px_per_m = torch.tensor([0.5])
    on = Stages(exposure=False, white_balance=False, noise=False, quantize=False, forward_scatter=True)
    r = torch.full((1, 16, 16), 2.0, dtype=torch.float64)
    torch.testing.assert_close(render(flat, r, p, on), render(flat, r, p, Stages.physics_only()))


def _composed(clean_u8, range_m, params, quantize=True):
    """The stage functions one after another (the reference the one-pass path must equal)."""
    from ruig.render import auto_exposure, linear_to_srgb, quantize_8bit, sensor_noise, srgb_to_linear
    from ruig.render.functional import underwater_linear, white_balance_error
    from ruig.optics import batch_optics

    optics = batch_optics(params.water, params.camera, params.depth_m)
    x = underwater_linear(srgb_to_linear(clean_u8.float() / 255), range_m, optics, params.k_veil)
    x = auto_exposure(x, params.exposure_target)
    x = white_balance_error(x, params.wb_gains)
    x = linear_to_srgb(sensor_noise(x, params.noise_shot, params.noise_read, params.noise_seed))
    return quantize_8bit(x) if quantize else x


def _camera_params():
    from ruig.data import ParameterSampler

    sampler = ParameterSampler()
    items = [sampler.sample(0, 0, i, 2.0) for i in range(3)]
    for it, water in zip(items, ["I", "III", "9C"]):
        it["water"] = water
    return RenderParams.collate(items)


def test_one_pass_render_equals_the_composed_stages():
    gen = torch.Generator().manual_seed(8)
    clean = torch.randint(0, 256, (3, 3, 48, 56), dtype=torch.uint8, generator=gen)
    range_m = torch.rand(3, 48, 56, generator=gen) * 6
    params = _camera_params()
    unq = render(clean, range_m, params, Stages(quantize=False))
    torch.testing.assert_close(unq, _composed(clean, range_m, params, quantize=False), rtol=1e-5, atol=2e-6)
    got, ref = render(clean, range_m, params), _composed(clean, range_m, params)
    assert torch.all((got * 255).round() == got * 255)  # 8-bit levels
    off = (got - ref).abs()
    assert float(off.max()) <= 1 / 255 + 1e-6  # the encode table may land one level off ...
    assert float((off > 0).float().mean()) < 0.01  # ... near level boundaries only
    # each sample uses its own water type: a batch equals its samples rendered alone
    alone = torch.cat([render(clean[i : i + 1], range_m[i : i + 1], RenderParams.collate([d]))
                       for i, d in enumerate(params.to_dicts())])
    torch.testing.assert_close(got, alone, rtol=0, atol=0)


def test_encode_table_equals_encode_then_quantise():
    from ruig.render import linear_to_srgb, quantize_8bit
    from ruig.render.functional import encode_quantize

    x = torch.linspace(-0.1, 1.2, 200_001).reshape(1, 1, 1, -1).expand(1, 3, 1, -1).contiguous()
    ref, got = quantize_8bit(linear_to_srgb(x)), encode_quantize(x.clone())
    off = (got - ref).abs()
    assert float(off.max()) <= 1 / 255 + 1e-7
    assert float((off > 0).float().mean()) < 2e-3
    assert float(got[..., 0].max()) == 0.0 and float(got[..., -1].min()) == 1.0  # clipped ends


def test_standard_normal_windows_are_seeded_and_normal():
    from ruig.render.functional import NOISE_BANK_SIZE, standard_normal

    a, b = standard_normal(300_000, 5), standard_normal(300_000, 6)
    assert torch.equal(a, standard_normal(300_000, 5))
    assert not torch.equal(a, b)
    assert abs(float(a.mean())) < 0.01 and abs(float(a.std()) - 1) < 0.01
    assert abs(float(torch.corrcoef(torch.stack([a[:-1], a[1:]]))[0, 1])) < 0.01  # neighbours independent
    big = standard_normal(NOISE_BANK_SIZE, 5)  # beyond the bank: a seeded generator
    assert big.shape == (NOISE_BANK_SIZE,) and torch.equal(big[:10], standard_normal(NOISE_BANK_SIZE, 5)[:10])
    assert abs(float(big.std()) - 1) < 0.01


def test_retain_freed_memory_applies_on_glibc():
    import platform

    from ruig.memory import retain_freed_memory

    assert retain_freed_memory() is (platform.libc_ver()[0] == "glibc")


@pytest.mark.slow
def test_device_check_script_runs_and_agrees_on_the_cpu():
    import json
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "scripts" / "check_device_render.py"
    res = subprocess.run([sys.executable, str(script), "--device", "cpu", "--batch", "2"], capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    report = json.loads(res.stdout)
    assert report["ok"] and report["eager"]["linear_max_abs"] == 0.0
    # the device side through the torch code, as on a GPU: the C kernel against it on real scenes
    res = subprocess.run([sys.executable, str(script), "--device", "cpu", "--batch", "4", "--torch-on-device"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    report = json.loads(res.stdout)
    assert report["ok"] and 0.0 < report["eager"]["linear_max_abs"] <= 1e-5
    assert report["render_on_device"]["off_fraction"] < 1e-3


def test_a_long_caption_fits_across_its_tile():
    """Figure captions shrink to fit the tile instead of running off its right edge."""
    from ruig.io import label_tile

    tile = torch.full((3, 240, 240), 0.5)
    out = label_tile(tile, "Jerlov IB, depth 5 m, median c(550 nm) r = 1")  # the render preview's caption
    band = out[:, :16]
    assert float(band.max()) > 0.6  # text was drawn
    assert float(band[:, :, -3:].max()) == 0.0  # and none of it in the last columns
    torch.testing.assert_close(out[:, 20:], tile[:, 20:], rtol=0, atol=1 / 255)  # the image below is kept


@pytest.mark.parametrize("shape", [(5, 5), (4,), (2, 4, 4), (4, 5)])
def test_render_one_names_a_range_of_the_wrong_shape(shape):
    """A depth map that does not match the image is one line naming both shapes, not a
    reshape traceback; (H, W) and (1, H, W) are accepted."""
    img = torch.full((3, 4, 4), 0.5)
    with pytest.raises(InvalidParameterError, match=r"range_m must be \(H, W\) = \(4, 4\) as clean \(3, 4, 4\)"):
        render_one(img, torch.zeros(shape), water="I", depth_m=1.0)
    for ok in ((4, 4), (1, 4, 4)):
        assert render_one(img, torch.zeros(ok), water="I", depth_m=1.0).shape == (3, 4, 4)


@pytest.mark.parametrize("backend", ["auto", "torch"])
def test_render_refuses_bad_pixels_and_parameters_alike_on_both_backends(backend):
    # The kernel (auto) and the torch stages give the same one-line error: a NaN pixel, an
    # empty batch, int64 levels (which would read as [0, 1], all white), a negative k_veil
    # (it would subtract backscatter) or negative read noise.
    x = torch.rand(2, 3, 8, 8, generator=torch.Generator().manual_seed(0))
    r = torch.full((2, 8, 8), 3.0)
    params = RenderParams.plain(["I", "3C"], [2.0, 5.0])
    assert torch.isfinite(render(x, r, params, backend=backend)).all()
    nan = x.clone()
    nan[1, 0, 4, 4] = float("nan")
    cases = [((nan, r, params), "clean holds NaN or infinite pixels"),
             ((x[:0], r[:0], RenderParams.plain([], [])), "clean holds no pixels: shape (0, 3, 8, 8)"),
             (((x * 255).long(), r, params), "clean must be float in [0, 1] or uint8 levels 0..255, got torch.int64")]
    for field, value, message in (("k_veil", -0.5, "k_veil must be finite and >= 0"),
                                  ("noise_read", -0.01, "noise_read must be finite and >= 0"),
                                  ("k_veil", float("nan"), "k_veil must be finite and >= 0")):
        bad = RenderParams.plain(["I", "3C"], [2.0, 5.0])
        getattr(bad, field)[1] = value
        cases.append(((x, r, bad), message))
    for args, message in cases:
        with pytest.raises(InvalidParameterError, match=re.escape(message)):
            render(*args, backend=backend)
    assert torch.equal(render((x * 255).round().to(torch.uint8), r, params, backend=backend).isfinite(),
                       torch.ones(2, 3, 8, 8, dtype=torch.bool))  # uint8 levels stay accepted
