"""The networks a config or a checkpoint may name, and the restorer that inference runs.

A network is given as plain settings, ``{"_target_": "ruig.nn.AffineRestorer", "width": 32}``
(Hydra's ``_target_`` convention), in ``conf/model/*.yaml``, in a training checkpoint's
hyperparameters and in the header of exported weights. :func:`build_network` builds it
only from this allow-list, with its integer settings bounded, so that a file cannot name an
arbitrary callable or make the loader build a network of gigabytes. Adding a network: its
class in ``ruig/nn/`` and one entry in :data:`NETWORKS`.

Each network declares the value range it reads and writes (``io_range``): the pix2pix U-Net
works in [-1, 1], the affine restorer in [0, 1]. :class:`Restorer` maps [0, 1] images to
and from it, so everything outside ``ruig.nn`` sees [0, 1] only.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from dataclasses import dataclass, field

import torch
from torch import nn

from ruig.errors import InvalidParameterError
from ruig.nn.affine import AffineRestorer
from ruig.nn.discriminator import PatchDiscriminator
from ruig.nn.init import init_weights
from ruig.nn.unet import UNetGenerator


@dataclass(frozen=True)
class NetworkEntry:
    """A network class, the bounds of its integer settings when read from a file, and
    whether it takes pix2pix's initialisation (:func:`~ruig.nn.init_weights`)."""

    cls: type
    bounds: dict[str, tuple[int, int]] = field(default_factory=dict)
    pix2pix_init: bool = False


#: ``_target_`` -> entry. The bounds are far beyond any trained network.
NETWORKS: dict[str, NetworkEntry] = {
    "ruig.nn.AffineRestorer": NetworkEntry(AffineRestorer, {"width": (1, 512), "work_size": (16, 4096)}),
    "ruig.nn.UNetGenerator": NetworkEntry(UNetGenerator, {"in_channels": (1, 16), "out_channels": (1, 16),
                                                          "num_downs": (2, 12), "ngf": (1, 1024),
                                                          "n_dropout": (0, 12)}, pix2pix_init=True),
    "ruig.nn.PatchDiscriminator": NetworkEntry(PatchDiscriminator, {"in_channels": (1, 32), "ndf": (1, 1024),
                                                                    "n_layers": (0, 8)}, pix2pix_init=True),
}


def check_spec(spec: Mapping, what: str = "model.net") -> tuple[NetworkEntry, dict]:
    """The entry and keyword settings of a network spec, or a one-line error naming ``what``
    (the config key or the file): an unknown ``_target_``, an unknown setting, or an
    integer setting outside its bounds."""
    if not isinstance(spec, Mapping) or "_target_" not in spec:
        raise InvalidParameterError(f"{what} must be a mapping with a _target_ (one of {', '.join(NETWORKS)}), "
                                    f"got {spec!r}")
    target = spec["_target_"]
    if target not in NETWORKS:
        raise InvalidParameterError(f"{what}: unknown network {target!r}; valid choices: {', '.join(NETWORKS)}")
    entry = NETWORKS[target]
    kwargs = {k: v for k, v in spec.items() if k != "_target_"}
    accepted = set(inspect.signature(entry.cls.__init__).parameters) - {"self"}
    unknown = sorted(set(kwargs) - accepted)
    if unknown:
        raise InvalidParameterError(f"{what}: settings not understood by {target}: {unknown} "
                                    f"(it takes {sorted(accepted)})")
    for key, (low, high) in entry.bounds.items():
        v = kwargs.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or not low <= v <= high):
            raise InvalidParameterError(f"{what}: {key}={v!r} is outside [{low}, {high}]")
    return entry, kwargs


def build_network(spec: Mapping, what: str = "model.net") -> nn.Module:
    """The network that ``spec`` names (see :func:`check_spec`), freshly initialised."""
    entry, kwargs = check_spec(spec, what)
    net = entry.cls(**kwargs)
    return init_weights(net) if entry.pix2pix_init else net


def plain_spec(spec: Mapping) -> dict:
    """``spec`` as plain Python values (an OmegaConf node becomes dicts and lists)."""
    from omegaconf import DictConfig, OmegaConf

    return OmegaConf.to_container(spec, resolve=True) if isinstance(spec, DictConfig) else dict(spec)


def to_network_range(net: nn.Module, x: torch.Tensor) -> torch.Tensor:
    """[0, 1] images into the range the network reads (its ``io_range``)."""
    lo, hi = getattr(net, "io_range", (0.0, 1.0))
    return x if (lo, hi) == (0.0, 1.0) else x * (hi - lo) + lo


def from_network_range(net: nn.Module, y: torch.Tensor) -> torch.Tensor:
    """The network's output back to [0, 1]."""
    lo, hi = getattr(net, "io_range", (0.0, 1.0))
    return y if (lo, hi) == (0.0, 1.0) else (y - lo) / (hi - lo)


class RangedNet:
    """What a holder of a network (``self.net``) is for inference: [0, 1] images in and out
    whatever range the network works in, with its size rules. Shared by :class:`Restorer`
    and the training module."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """[0, 1] in, [0, 1] out; (B, 3, H, W) with H, W multiples of ``downsample_factor``."""
        return from_network_range(self.net, self.net(to_network_range(self.net, x)))

    @property
    def downsample_factor(self) -> int:
        """Input sizes must be multiples of this (1: any size)."""
        return int(getattr(self.net, "downsample_factor", 1))

    @property
    def whole_image(self) -> bool:
        """True when the network restores any image size in one pass (no tiling)."""
        return bool(getattr(self.net, "whole_image", False))


class Restorer(RangedNet, nn.Module):
    """A restoration network for inference: [0, 1] sRGB in, [0, 1] sRGB out, whatever range
    the network works in. What :func:`ruig.lit.load_restorer` returns.

    ``net``: the network; ``spec``: its plain settings (what exported weights store).

    >>> r = Restorer(build_network({"_target_": "ruig.nn.AffineRestorer", "width": 4, "work_size": 32}))
    >>> tuple(r(torch.rand(1, 3, 20, 30)).shape), r.whole_image
    ((1, 3, 20, 30), True)
    """

    def __init__(self, net: nn.Module, spec: Mapping | None = None):
        super().__init__()
        self.net = net
        self.spec = dict(spec) if spec is not None else None
