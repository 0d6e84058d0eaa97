"""Networks: the pix2pix U-Net generator, the PatchGAN discriminator and the compact
affine restorer."""

from ruig.nn.affine import AffineRestorer
from ruig.nn.discriminator import PatchDiscriminator
from ruig.nn.init import init_weights
from ruig.nn.unet import UNetGenerator

__all__ = ["AffineRestorer", "PatchDiscriminator", "UNetGenerator", "init_weights"]
