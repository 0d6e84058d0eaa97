"""A lamp at the camera (Stages.artificial_light): physics limits, the daylight share, the
open water it leaves dark, the sampler's draws and the errors."""

from __future__ import annotations

import pytest
import torch

from ruig.data import ParameterSampler, SamplerConfig
from ruig.data.dataset import veil_of
from ruig.errors import InvalidParameterError
from ruig.optics import wideband
from ruig.render import RenderParams, Stages, render
from ruig.render.functional import LAMP_NEAR_M, srgb_to_linear

LIT = Stages(artificial_light=True, exposure=False, white_balance=False, noise=False, quantize=False,
             decode_srgb=False)


def params(water: str, share: float, b: int = 1, depth_m: float = 8.0) -> RenderParams:
    p = RenderParams.plain([water] * b, [depth_m] * b)
    p.lamp_share = torch.full((b,), float(share))
    return p


def test_a_lamp_alone_at_close_range_gives_the_scene_its_own_colours():
    # share 1 at ranges inside LAMP_NEAR_M: the light has crossed almost no water, so every
    # pixel keeps the clean image's channel ratios, at 8 m depth in green coastal water
    # (whose daylight render is green: red loses most)
    clean = torch.rand(1, 3, 6, 8, generator=torch.Generator().manual_seed(1), dtype=torch.float64) * 0.8 + 0.1
    r = torch.full((1, 6, 8), 1e-4, dtype=torch.float64)
    lit = render(clean, r, params("3C", 1.0), LIT)
    ratio = lit / clean
    torch.testing.assert_close(ratio, ratio.flatten()[0].expand_as(ratio), rtol=1e-4, atol=0)
    daylight = render(clean, r, params("3C", 0.0), LIT)
    red_over_green = (daylight[:, 0] / daylight[:, 1]) / (clean[:, 0] / clean[:, 1])
    assert float(red_over_green.max()) < 0.5  # the daylight at 8 m has lost red


def test_lamp_light_crosses_the_range_twice_and_falls_off_with_its_square():
    # a grey wall at 2 m (left) and 4 m (right), lamp only: each channel's ratio is
    # T(8 m; 0) / T(4 m; 0) / 4, the surface daylight's transmissions over 2r
    water = "II"
    clean = torch.full((1, 3, 2, 4), 0.5, dtype=torch.float64)
    r = torch.tensor([2.0, 2.0, 4.0, 4.0], dtype=torch.float64).expand(1, 2, 4)
    lit = render(clean, r, params(water, 1.0), LIT)

    def t(d):  # T_c(d; 0): the surface daylight's wideband transmission over d metres
        wb = wideband(water, 0.0, d)
        return torch.tensor(wb.t_vertical, dtype=torch.float64) * torch.exp(-torch.tensor(wb.beta_d, dtype=torch.float64) * d)

    torch.testing.assert_close(lit[0, :, 0, 2] / lit[0, :, 0, 0], t(8.0) / t(4.0) / 4.0, rtol=2e-3, atol=0)
    # closer than LAMP_NEAR_M the lamp's light no longer grows: the water alone makes the ratio
    near = torch.tensor([LAMP_NEAR_M / 4, LAMP_NEAR_M / 4, LAMP_NEAR_M, LAMP_NEAR_M], dtype=torch.float64)
    lit = render(clean, near.expand(1, 2, 4), params(water, 1.0), LIT)
    torch.testing.assert_close(lit[0, :, 0, 2] / lit[0, :, 0, 0], t(2 * LAMP_NEAR_M) / t(LAMP_NEAR_M / 2),
                               rtol=2e-3, atol=0)


@pytest.mark.parametrize("share", [0.25, 0.8])
def test_the_lamp_takes_its_share_of_the_mean_and_keeps_the_daylight_mean(share):
    # dim enough that no pixel of the three renders clips at 1
    clean = torch.rand(1, 3, 16, 16, generator=torch.Generator().manual_seed(3), dtype=torch.float64) * 0.2
    r = torch.rand(1, 16, 16, generator=torch.Generator().manual_seed(4), dtype=torch.float64) * 2 + 1.0

    def grey(x):
        m = x.mean(dim=(2, 3))[0]
        return float(0.299 * m[0] + 0.587 * m[1] + 0.114 * m[2])

    day, lamp = (render(clean, r, params("IB", s), LIT) for s in (0.0, 1.0))
    mixed = render(clean, r, params("IB", share), LIT)
    assert float(torch.cat([day, lamp, mixed]).max()) < 1.0
    assert grey(mixed) == pytest.approx(grey(day), rel=1e-9) == pytest.approx(grey(lamp), rel=1e-9)
    # (lamp_share is float32: 0.8 carries a rounding of 1e-8)
    torch.testing.assert_close(mixed, (1 - share) * day + share * lamp, rtol=1e-6, atol=1e-12)


def test_share_zero_or_the_stage_off_is_the_daylight_render_on_the_kernel():
    sampler = ParameterSampler(SamplerConfig(lamp_share=(0.5, 1.0), lamp_prob=0.5))
    draws = [sampler.sample(0, 0, i, 2.0) for i in range(40)]
    off = [d for d in draws if d["lamp_share"] == 0.0][:2]
    on = [d for d in draws if d["lamp_share"] > 0.0][:2]
    levels = (torch.rand(2, 3, 16, 16, generator=torch.Generator().manual_seed(5)) * 255).to(torch.uint8)
    r = torch.full((2, 16, 16), 2.0)
    stages = Stages(artificial_light=True)
    kernel = render(levels, r, RenderParams.collate(off), stages, backend="kernel")  # the kernel serves share 0
    torch.testing.assert_close(kernel, render(levels, r, RenderParams.collate(off), Stages(), backend="torch"),
                               atol=1.5 / 255, rtol=0)
    with pytest.raises(InvalidParameterError, match="daylight only.*artificial_light"):
        render(levels, r, RenderParams.collate(on), stages, backend="kernel")
    # the stage off: the lamp's share is ignored, the kernel renders daylight
    torch.testing.assert_close(render(levels, r, RenderParams.collate(on), Stages(), backend="kernel"),
                               render(levels, r, RenderParams.collate([{**d, "lamp_share": 0.0} for d in on]),
                                      Stages(), backend="kernel"), rtol=0, atol=0)
    lit = render(levels, r, RenderParams.collate(on), stages)  # auto: the torch stages, no error
    assert float((lit - kernel).abs().max()) > 0.05


def test_open_water_gets_only_the_daylights_veil():
    # the far half is open water: none of the lamp's light comes back from it, so its colour
    # in the render (through exposure and white balance) is the veil colour of veil_of, the
    # daylight's veil times the daylight's share of the mixed light; a lamp alone leaves it black
    sampler = ParameterSampler(SamplerConfig(wb_log_sigma=0.3, lamp_share=(0.3, 0.9)))
    colours = (torch.rand(3, 3, 1, 1, generator=torch.Generator().manual_seed(2)) * 255).to(torch.uint8)
    levels = colours.expand(3, 3, 32, 32).contiguous()
    rng = torch.full((3, 32, 32), 1.5)
    rng[:, :, 16:] = 5000.0
    draws = [sampler.sample(0, 0, i, 1.5) for i in range(3)]
    stages = Stages(noise=False, quantize=False, artificial_light=True)
    out = render(levels, rng, RenderParams.collate(draws), stages, backend="torch")
    veil = veil_of(levels, rng, draws, stages)
    torch.testing.assert_close(veil, out[..., 16:].mean(dim=(2, 3)), rtol=0, atol=1e-5)
    daylight_veil = veil_of(levels, rng, [{**d, "lamp_share": 0.0} for d in draws], stages)
    assert bool((veil < daylight_veil).all())  # the lamp raised the mean: the exposure darkens the water
    alone = veil_of(levels, rng, [{**d, "lamp_share": 1.0} for d in draws], stages)
    assert float(alone.abs().max()) == 0.0


def test_the_reflectance_mode_lamp_also_keeps_colours_at_close_range():
    clean = torch.rand(1, 3, 4, 4, generator=torch.Generator().manual_seed(6), dtype=torch.float64) * 0.8 + 0.1
    r = torch.full((1, 4, 4), 1e-4, dtype=torch.float64)
    stages = Stages(artificial_light=True, reflectance=True, exposure=False, white_balance=False, noise=False,
                    quantize=False, decode_srgb=False)
    lit = render(clean, r, params("1C", 1.0), stages)
    ratio = lit / clean
    torch.testing.assert_close(ratio, ratio.flatten()[0].expand_as(ratio), rtol=1e-3, atol=0)


def test_the_sampler_lights_about_lamp_prob_of_the_samples_and_changes_nothing_else():
    base = ParameterSampler(SamplerConfig())
    lit = ParameterSampler(SamplerConfig(lamp_share=(0.4, 0.7), lamp_prob=0.25))
    a = [base.sample(3, 1, i, 2.0) for i in range(400)]
    b = [lit.sample(3, 1, i, 2.0) for i in range(400)]
    assert all("lamp_share" not in d for d in a)  # off: no key, the renders are as before
    assert [{k: v for k, v in d.items() if k != "lamp_share"} for d in b] == a
    shares = torch.tensor([d["lamp_share"] for d in b])
    on = shares > 0
    assert 0.18 < float(on.double().mean()) < 0.32
    assert float(shares[on].min()) >= 0.4 and float(shares[on].max()) <= 0.7


@pytest.mark.parametrize("values, message", [
    ({"lamp_share": (0.5, 1.5)}, "lamp_share must be \\[lo, hi\\] within \\[0, 1\\]"),
    ({"lamp_prob": 2.0}, "lamp_prob must be a probability in \\[0, 1\\], got 2.0"),
    ({"lamp_share": (0.8, 0.2)}, "lamp_share must be \\[lo, hi\\] with 0 <= lo <= hi"),
])
def test_sampler_refuses_shares_and_probabilities_out_of_range(values, message):
    with pytest.raises(InvalidParameterError, match=message):
        SamplerConfig.from_mapping(values)


def test_render_refuses_a_share_outside_zero_to_one():
    with pytest.raises(InvalidParameterError, match=r"lamp_share must be in \[0, 1\].*got 1.5"):
        render(torch.rand(1, 3, 4, 4), torch.ones(1, 4, 4), params("I", 1.5), LIT)


def test_the_lamp_uses_the_surface_tables_of_each_sample():
    # two samples, two waters, one batch: each equals its render alone
    clean = srgb_to_linear(torch.rand(2, 3, 8, 8, generator=torch.Generator().manual_seed(7), dtype=torch.float64))
    r = torch.rand(2, 8, 8, generator=torch.Generator().manual_seed(8), dtype=torch.float64) * 4 + 0.2
    p = RenderParams.plain(["I", "5C"], [4.0, 12.0])
    p.lamp_share = torch.tensor([0.6, 0.9])
    both = render(clean, r, p, LIT)
    for i, (w, d, s) in enumerate((("I", 4.0, 0.6), ("5C", 12.0, 0.9))):
        torch.testing.assert_close(both[i:i + 1], render(clean[i:i + 1], r[i:i + 1], params(w, s, depth_m=d), LIT))
