"""pix2pix weight initialisation."""

from torch import nn


def init_weights(module: nn.Module, gain: float = 0.02) -> nn.Module:
    """Convolutions N(0, gain), norm weights N(1, gain), biases 0 (pix2pix ``init_type=normal``)."""
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)):
            nn.init.normal_(m.weight, 0.0, gain)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, (nn.BatchNorm2d, nn.InstanceNorm2d)) and m.weight is not None:
            nn.init.normal_(m.weight, 1.0, gain)
            nn.init.zeros_(m.bias)
    return module
