"""Restoring images of any size with a trained generator: padding and seamless tiling.

Images are reflect-padded to the generator's ``downsample_factor`` and cropped back. Large
images run as overlapping tiles (a batch of tiles per forward pass) blended with a raised-
cosine window, so memory is bounded by the tile size and tiles leave no seams.

Mode: eval mode by default (BatchNorm running statistics, no dropout), which makes the
result deterministic and independent of tiling. ``train_mode=True`` reproduces pix2pix's
test-time behaviour (batch statistics and dropout on); it varies per tile and per run.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from ruig.errors import InvalidParameterError


def _pad_to(x: torch.Tensor, factor: int) -> tuple[torch.Tensor, int, int]:
    h, w = x.shape[-2:]
    ph, pw = (-h) % factor, (-w) % factor
    if ph or pw:
        mode = "reflect" if ph < h and pw < w else "replicate"
        x = F.pad(x, (0, pw, 0, ph), mode=mode)
    return x, h, w


def _weights_1d(start: int, tile: int, total: int, overlap: int, device) -> torch.Tensor:
    """Blending weights of one tile along one axis: raised-cosine ramps of ``overlap``
    pixels on the sides that overlap a neighbour, 1 elsewhere (so image borders keep full
    weight and the weights of overlapping tiles sum to one)."""
    w = torch.ones(tile, device=device)
    if overlap > 0:
        ramp = 0.5 - 0.5 * torch.cos(math.pi * (torch.arange(overlap, device=device) + 0.5) / overlap)
        if start > 0:
            w[:overlap] = ramp
        if start + tile < total:
            w[-overlap:] = ramp.flip(0)
    return w


def _starts(length: int, tile: int, stride: int) -> list[int]:
    if length <= tile:
        return [0]
    starts = list(range(0, length - tile, stride)) + [length - tile]
    return sorted(set(starts))


def check_tiling(factor: int, tile: int, overlap: int, tiles_per_batch: int) -> int:
    """Validate the tiling settings for a network of ``downsample_factor`` ``factor``;
    returns the tile size rounded down to a multiple of it."""
    if tiles_per_batch < 1:
        raise InvalidParameterError(f"tiles_per_batch must be >= 1, got {tiles_per_batch}")
    tile = max(factor, tile // factor * factor)
    if not 0 <= overlap < tile // 2:
        raise InvalidParameterError(f"overlap must be in [0, tile/2), got {overlap} for tile {tile}")
    return tile


@torch.no_grad()
def restore_tensor(model, image: torch.Tensor, *, tile: int = 512, overlap: int = 64, tiles_per_batch: int = 4,
                   train_mode: bool = False) -> torch.Tensor:
    """Restore one sRGB image (3, H, W) in [0, 1]; returns (3, H, W) in [0, 1] on the input's device.

    ``model`` maps [0, 1] to [0, 1] and has ``downsample_factor``. ``tile`` is rounded down
    to a multiple of the factor; images that fit in one tile run in one pass.
    """
    if image.dim() != 3 or image.shape[0] != 3:
        raise InvalidParameterError(f"image must be (3, H, W), got {tuple(image.shape)}")
    factor = model.downsample_factor
    tile = check_tiling(factor, tile, overlap, tiles_per_batch)
    device = next(model.parameters()).device
    was_training = model.training
    model.train(train_mode)
    try:
        if getattr(model, "whole_image", False):  # sees the whole photograph at its working size
            return model(image.to(device, torch.float32)[None])[0].clamp(0, 1).to(image.device)
        x, h, w = _pad_to(image.to(device, torch.float32)[None], factor)
        H, W = x.shape[-2:]
        if H <= tile and W <= tile:
            return model(x)[0, :, :h, :w].clamp(0, 1).to(image.device)
        # Pad up to at least one tile in each direction.
        if H < tile or W < tile:
            x = F.pad(x, (0, max(0, tile - W), 0, max(0, tile - H)), mode="replicate")
            H, W = x.shape[-2:]
        stride = tile - overlap
        boxes = [(t, l) for t in _starts(H, tile, stride) for l in _starts(W, tile, stride)]
        out = torch.zeros(3, H, W, device=device)
        norm = torch.zeros(1, H, W, device=device)
        for i in range(0, len(boxes), tiles_per_batch):
            chunk = boxes[i : i + tiles_per_batch]
            pred = model(torch.cat([x[..., t : t + tile, l : l + tile] for t, l in chunk]))
            for (t, l), p in zip(chunk, pred):
                w2 = _weights_1d(t, tile, H, overlap, device)[:, None] * _weights_1d(l, tile, W, overlap, device)[None, :]
                out[:, t : t + tile, l : l + tile] += p * w2
                norm[:, t : t + tile, l : l + tile] += w2
        return (out / norm.clamp_min(1e-8))[:, :h, :w].clamp(0, 1).to(image.device)
    finally:
        model.train(was_training)
