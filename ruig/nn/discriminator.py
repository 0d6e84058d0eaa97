"""PatchGAN discriminator of pix2pix, conditioned on (input, output); logits out."""

from __future__ import annotations

import torch
from torch import nn

from ruig.nn.norm import conv_bias, norm_layer


class PatchDiscriminator(nn.Module):
    """``n_layers=3`` gives the 70x70 PatchGAN: 30x30 logits for 256x256 inputs.

    >>> d = PatchDiscriminator()
    >>> tuple(d(torch.zeros(1, 3, 256, 256), torch.zeros(1, 3, 256, 256)).shape)
    (1, 1, 30, 30)
    """

    def __init__(self, in_channels: int = 6, ndf: int = 64, n_layers: int = 3, norm: str = "batch"):
        super().__init__()
        bias = conv_bias(norm)
        layers: list[nn.Module] = [nn.Conv2d(in_channels, ndf, 4, 2, 1), nn.LeakyReLU(0.2, True)]
        width = ndf
        for n in range(1, n_layers + 1):
            out = ndf * min(2**n, 8)
            stride = 2 if n < n_layers else 1
            layers += [nn.Conv2d(width, out, 4, stride, 1, bias=bias), norm_layer(norm, out), nn.LeakyReLU(0.2, True)]
            width = out
        layers.append(nn.Conv2d(width, 1, 4, 1, 1))
        self.net = nn.Sequential(*layers)

    def forward(self, condition: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([condition, image], 1))
