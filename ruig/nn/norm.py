"""Normalisation layers by name (a closed set, checked; not a registry)."""

from torch import nn

from ruig.errors import UnknownNameError

NORMS = ("batch", "instance", "none")


def norm_layer(kind: str, channels: int) -> nn.Module:
    if kind == "batch":
        return nn.BatchNorm2d(channels)
    if kind == "instance":
        return nn.InstanceNorm2d(channels, affine=False, track_running_stats=False)
    if kind == "none":
        return nn.Identity()
    raise UnknownNameError("norm", kind, NORMS)


def conv_bias(kind: str) -> bool:
    """pix2pix: no conv bias before BatchNorm (it has its own shift)."""
    return kind != "batch"
