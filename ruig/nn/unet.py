"""U-Net generator of pix2pix (Isola et al. 2017), ``unet_256`` by default.

Written as an explicit encoder/decoder (the same layers as pix2pix's recursive skip
blocks): down ``i`` is LeakyReLU -> Conv(4, stride 2) -> norm (the first has neither
activation nor norm, the innermost no norm); up ``i`` is ReLU -> ConvTranspose(4, stride 2)
-> norm (-> dropout 0.5 in the ``n_dropout`` innermost blocks below the bottleneck); the
outermost up ends in Tanh. Skips concatenate encoder features with decoder features.
"""

from __future__ import annotations

import torch
from torch import nn

from ruig.errors import InvalidParameterError
from ruig.nn.norm import conv_bias, norm_layer


class UNetGenerator(nn.Module):
    """(B, in_channels, H, W) in [-1, 1] -> (B, out_channels, H, W) in [-1, 1].

    H and W must be multiples of ``downsample_factor`` = 2 ** num_downs.

    >>> g = UNetGenerator(num_downs=3, ngf=4)
    >>> tuple(g(torch.zeros(1, 3, 16, 24)).shape), g.downsample_factor
    ((1, 3, 16, 24), 8)
    """

    def __init__(self, in_channels: int = 3, out_channels: int = 3, num_downs: int = 8, ngf: int = 64,
                 norm: str = "batch", dropout: float = 0.5, n_dropout: int = 3):
        super().__init__()
        if num_downs < 2:
            raise InvalidParameterError(f"num_downs must be >= 2, got {num_downs}")
        bias = conv_bias(norm)
        widths = [min(ngf * 2**i, ngf * 8) for i in range(num_downs)]  # encoder outputs
        self.num_downs = num_downs

        self.downs = nn.ModuleList()
        for i, w in enumerate(widths):
            c_in = in_channels if i == 0 else widths[i - 1]
            outermost, innermost = i == 0, i == num_downs - 1
            layers = [] if outermost else [nn.LeakyReLU(0.2, True)]
            layers.append(nn.Conv2d(c_in, w, 4, 2, 1, bias=bias))
            if not (outermost or innermost):
                layers.append(norm_layer(norm, w))
            self.downs.append(nn.Sequential(*layers))

        # Decoder, innermost first; block j undoes down (num_downs - 1 - j).
        self.ups = nn.ModuleList()
        n_middle = num_downs - 5 if num_downs >= 5 else 0  # pix2pix's ngf*8 repeat blocks
        for j in range(num_downs):
            i = num_downs - 1 - j
            c_in = widths[i] if j == 0 else widths[i] * 2
            c_out = out_channels if i == 0 else widths[i - 1]
            if i == 0:
                layers = [nn.ReLU(True), nn.ConvTranspose2d(c_in, c_out, 4, 2, 1), nn.Tanh()]
            else:
                layers = [nn.ReLU(True), nn.ConvTranspose2d(c_in, c_out, 4, 2, 1, bias=bias), norm_layer(norm, c_out)]
                if 1 <= j <= min(n_dropout, n_middle) and dropout > 0:
                    layers.append(nn.Dropout(dropout))
            self.ups.append(nn.Sequential(*layers))

    io_range = (-1.0, 1.0)  # pix2pix's Tanh range (ruig.nn.registry.Restorer maps [0, 1] to it)
    whole_image = False  # large images are restored in tiles (ruig.lit.inference)

    @property
    def downsample_factor(self) -> int:
        return 2**self.num_downs

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f = self.downsample_factor
        if x.shape[-1] % f or x.shape[-2] % f:
            raise InvalidParameterError(
                f"input {x.shape[-2]}x{x.shape[-1]} is not a multiple of the generator's downsample_factor {f} "
                "(pad it first, e.g. ruig.lit.restore pads and crops back)")
        skips = []
        for down in self.downs:
            x = down(x)
            skips.append(x)
        x = self.ups[0](skips[-1])
        for j, up in enumerate(self.ups[1:], start=1):
            x = up(torch.cat([skips[-1 - j], x], 1))
        return x
