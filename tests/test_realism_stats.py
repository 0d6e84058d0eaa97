"""scripts/realism_stats.py's per-image statistics on images whose answer is known."""

import torch

from conftest import load_script


def test_chroma_noise_separates_colour_noise_from_lightness_noise():
    realism = load_script("realism_stats")
    gen = torch.Generator().manual_seed(0)
    grey = torch.full((1, 3, 64, 64), 0.5)
    colour = grey + 0.02 * torch.randn(1, 3, 64, 64, generator=gen)  # independent per channel
    light = grey + 0.02 * torch.randn(1, 1, 64, 64, generator=gen).expand(1, 3, 64, 64)  # the same in all three
    ramp = torch.linspace(0.2, 0.8, 64).view(1, 1, 1, 64).expand(1, 3, 64, 64)  # smooth: no fine detail at all
    stats = realism.image_stats(torch.cat([colour, light, ramp + 0.02 * torch.randn(1, 1, 64, 64, generator=gen)]))
    noisy, lightness, ramp_lightness = stats["chroma_noise"]
    assert lightness < 1e-3 and ramp_lightness < 1e-3  # grey noise has no chroma detail
    # independent channels, std sigma each: Y = .299 R + .587 G + .114 B has std 0.669 sigma,
    # Cb = .564 (B - Y) 0.623 sigma, Cr = .713 (R - Y) 0.657 sigma (BT.601), so the ratio of
    # the mean detail is (0.623 + 0.657) / 2 / 0.669 = 0.96 (a camera's output measures 0.2-0.3)
    assert abs(noisy - 0.96) < 0.05
