"""Lightning parts: the restoration GAN, callbacks, checkpoint loading and ``train(cfg)``."""

from ruig.lit.checkpoint import load_restorer, read_checkpoint
from ruig.lit.module import RestorationGAN

__all__ = ["RestorationGAN", "load_restorer", "read_checkpoint"]
