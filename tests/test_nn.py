"""Networks: parameter counts of pix2pix, shapes, contracts, initialisation."""

import pytest
import torch

from ruig.errors import InvalidParameterError
from ruig.nn import PatchDiscriminator, UNetGenerator, init_weights


def n_params(m):
    return sum(p.numel() for p in m.parameters())


def test_pix2pix_parameter_counts():
    assert n_params(UNetGenerator()) == 54_413_955
    assert n_params(PatchDiscriminator(6)) == 2_768_705


def test_shapes_and_range():
    g = UNetGenerator(num_downs=5, ngf=8).eval()
    out = g(torch.randn(2, 3, 64, 96))
    assert out.shape == (2, 3, 64, 96) and out.abs().max() <= 1
    d = PatchDiscriminator(6)
    assert d(torch.zeros(1, 3, 256, 256), torch.zeros(1, 3, 256, 256)).shape == (1, 1, 30, 30)
    assert PatchDiscriminator(6, n_layers=2)(torch.zeros(1, 3, 64, 64), torch.zeros(1, 3, 64, 64)).shape == (1, 1, 14, 14)


def test_unet_256_layout():
    g = UNetGenerator()
    assert g.downsample_factor == 256
    assert sum(isinstance(m, torch.nn.Dropout) for m in g.modules()) == 3
    convs = [m for m in g.modules() if isinstance(m, (torch.nn.Conv2d, torch.nn.ConvTranspose2d))]
    with_bias = [m for m in convs if m.bias is not None]
    assert len(with_bias) == 1 and isinstance(with_bias[0], torch.nn.ConvTranspose2d)  # only the Tanh output


def test_inputs_it_cannot_take():
    g = UNetGenerator(num_downs=4, ngf=4)
    with pytest.raises(InvalidParameterError, match="downsample_factor 16"):
        g(torch.zeros(1, 3, 40, 48))


def test_init_statistics():
    g = init_weights(UNetGenerator(num_downs=5, ngf=16))
    w = torch.cat([m.weight.flatten() for m in g.modules() if isinstance(m, torch.nn.Conv2d)])
    bn = torch.cat([m.weight.flatten() for m in g.modules() if isinstance(m, torch.nn.BatchNorm2d)])
    assert abs(float(w.detach().std()) - 0.02) < 0.002 and abs(float(w.detach().mean())) < 0.002
    assert abs(float(bn.mean()) - 1.0) < 0.01 and abs(float(bn.std()) - 0.02) < 0.005
