"""Baselines on synthetic images with known answers."""

import pytest
import torch

from ruig.baselines import apply_baseline, clahe, gray_world, invert_revised_model, invert_wideband, udcp
from ruig.errors import UnknownNameError
from ruig.optics import batch_optics, wideband
from ruig.render import RenderParams, Stages, render, srgb_to_linear


def test_oracle_inversion_recovers_the_clean_image():
    gen = torch.Generator().manual_seed(0)
    clean = torch.rand(3, 3, 24, 32, generator=gen, dtype=torch.float64) * 0.9 + 0.05
    rng_m = torch.rand(3, 24, 32, generator=gen, dtype=torch.float64) * 2 + 0.2
    params = RenderParams.plain(["I", "III", "7C"], [2.0, 5.0, 1.0])
    params.k_veil = torch.tensor([1.0, 0.8, 1.0])
    degraded = render(clean, rng_m, params, Stages.physics_only())
    optics = batch_optics(params.water, params.camera, params.depth_m, dtype=torch.float64)
    restored = invert_revised_model(degraded, rng_m, optics, params.k_veil)
    assert float((restored - clean).abs().max()) < 1e-4


def test_wideband_inversion_at_constant_range():
    clean = torch.full((1, 3, 4, 4), 0.6, dtype=torch.float64)
    r = torch.full((1, 4, 4), 3.0, dtype=torch.float64)
    degraded = render(clean, r, RenderParams.plain(["II"], [4.0]), Stages.physics_only())
    wb = wideband("II", 4.0, 3.0)
    restored = invert_wideband(degraded, r, [wb.t_vertical], [wb.beta_d], [wb.beta_b], [wb.b_inf])
    assert float((restored - clean).abs().max()) < 2e-3  # wideband coefficients are exact at this range


def test_gray_world_neutralises_a_cast():
    grey = torch.rand(1, 1, 16, 16, generator=torch.Generator().manual_seed(1)).expand(1, 3, 16, 16) * 0.6 + 0.2
    cast = (srgb_to_linear(grey) * torch.tensor([0.4, 0.9, 1.1]).reshape(1, 3, 1, 1)).clamp(0, 1)
    from ruig.render import linear_to_srgb

    out = srgb_to_linear(gray_world(linear_to_srgb(cast))).mean(dim=(-2, -1))[0]
    assert float(out.max() - out.min()) < 1e-4


def test_clahe_and_udcp_shapes_and_effect():
    gen = torch.Generator().manual_seed(2)
    hazy = 0.5 + 0.1 * torch.rand(2, 3, 64, 64, generator=gen)
    for fn in (clahe, udcp):
        out = fn(hazy)
        assert out.shape == hazy.shape and 0 <= float(out.min()) and float(out.max()) <= 1
        assert float(out.std()) > float(hazy.std())  # more contrast than the hazy input
    with pytest.raises(UnknownNameError, match="gray_world, clahe, udcp"):
        apply_baseline("retinex", hazy)


def test_gray_world_strength_is_a_power_of_the_gains():
    gen = torch.Generator().manual_seed(3)
    x = torch.rand(2, 3, 8, 8, generator=gen, dtype=torch.float64) * 0.5 + 0.1
    lin = srgb_to_linear(x)
    gains = lin.mean(dim=(-2, -1), keepdim=True).mean(dim=1, keepdim=True) / lin.mean(dim=(-2, -1), keepdim=True)
    torch.testing.assert_close(gray_world(x, 0.0), x)  # strength 0: unchanged
    half = srgb_to_linear(gray_world(x, torch.tensor([0.5, 1.0])))
    torch.testing.assert_close(half[0], (lin[0] * gains[0].sqrt()).clamp(0, 1))
    torch.testing.assert_close(half[1], srgb_to_linear(gray_world(x))[1])


def test_gray_world_gains_minkowski_norm_known_values():
    """p=1: plain channel means; p=2: root mean squares (by hand: R sqrt((0.01+0.81)/2) =
    0.6403, G = B = 0.5, their mean 0.5468); large p: each channel's maximum (white patch)."""
    from ruig.baselines import gray_world_gains

    x = torch.tensor([[0.1, 0.9], [0.5, 0.5], [0.5, 0.5]]).reshape(1, 3, 1, 2)
    assert torch.allclose(gray_world_gains(x).flatten(), torch.ones(3), atol=1e-6)
    rms = gray_world_gains(x, 2.0).flatten()
    assert torch.allclose(rms, torch.tensor([0.5468 / 0.6403, 0.5468 / 0.5, 0.5468 / 0.5]), atol=2e-4)
    white_patch = gray_world_gains(x, 64.0).flatten()
    assert abs(float(white_patch[0]) - (0.9 + 0.5 + 0.5) / 3 / 0.9) < 0.02
    with pytest.raises(ValueError, match="norm must be >= 1"):
        gray_world_gains(x, 0.5)
