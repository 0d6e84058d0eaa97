"""Networks: the pix2pix U-Net generator, the PatchGAN discriminator and the compact
affine restorer, the allow-list that configs and checkpoints name them from
(:data:`NETWORKS`), and :class:`Restorer`, what inference runs."""

from ruig.nn.affine import AffineRestorer
from ruig.nn.discriminator import PatchDiscriminator
from ruig.nn.init import init_weights
from ruig.nn.registry import NETWORKS, Restorer, build_network, check_spec
from ruig.nn.unet import UNetGenerator

__all__ = ["NETWORKS", "AffineRestorer", "PatchDiscriminator", "Restorer", "UNetGenerator", "build_network",
           "check_spec", "init_weights"]
