"""Networks: the pix2pix U-Net generator and the PatchGAN discriminator."""

from ruig.nn.discriminator import PatchDiscriminator
from ruig.nn.init import init_weights
from ruig.nn.unet import UNetGenerator

__all__ = ["PatchDiscriminator", "UNetGenerator", "init_weights"]
