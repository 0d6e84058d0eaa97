"""Real degraded underwater photographs without references, for a loss on the restorer's
outputs alone (``model.losses.real_colour``, :func:`ruig.lit.losses.real_colour`).

Each training sample carries one crop of such a photograph (``real``) with its SUIM class
map (``real_classes``: the class code 0-7 of :data:`ruig.real_colour.SUIM_CODES` per pixel,
-1 without a mask) and the clean photographs' colours per class (``real_reference``): the
loss asks the restored crops of a batch to have, per class, the colourfulness of clean
photographs of that class, and open water their hue. Only the training part of each folder
is read: the fixed fifth that :func:`ruig.real_colour.held_out` names is never used.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from ruig.errors import InputFileError, InvalidParameterError
from ruig.real_colour import SUIM_CODES, class_codes, clean_statistics, degraded_photos, mask_of

#: Class code per SUIM name (the mask's R, G, B bits read as a binary number).
CLASS_INDEX = {name: r * 4 + g * 2 + b for (r, g, b), name in SUIM_CODES.items()}


@lru_cache(maxsize=2048)
def _photo_and_classes(path: str, max_side: int) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) uint8 and (H, W) int8 class codes (-1: no mask), the long side at most ``max_side``."""
    from ruig.data.photos import _photo
    from ruig.data.sources import read_rgb

    rgb = _photo(path, max_side)
    mpath = mask_of(Path(path))
    if mpath is None:
        return rgb, np.full(rgb.shape[:2], -1, np.int8)
    codes = torch.from_numpy(class_codes(read_rgb(mpath)))[None, None].float()
    codes = F.interpolate(codes, rgb.shape[:2], mode="nearest")[0, 0].to(torch.int8).numpy()
    return rgb, codes


@lru_cache(maxsize=8)
def reference_colours(clean_dirs: tuple[str, ...], long_side: int = 256) -> torch.Tensor:
    """(8, 6): per class code, the clean photographs' mean chroma, a* and b*, then the same
    three cast-free (each pixel's a*, b* from its photograph's mean;
    :func:`ruig.real_colour.clean_statistics`), pooled over ``clean_dirs``, weighted by
    photographs; NaN for a class they do not show."""
    out = torch.full((8, 6), float("nan"))
    sums: dict[str, list] = {}
    for d in clean_dirs:
        for name, v in clean_statistics(Path(d), long_side)["classes"].items():
            sums.setdefault(name, []).append((v["n"], v["chroma"], v["a"], v["b"], v["chroma_rel"], v["a_rel"], v["b_rel"]))
    for name, rows in sums.items():
        n = sum(r[0] for r in rows)
        out[CLASS_INDEX[name]] = torch.tensor([sum(r[0] * r[i] for r in rows) / n for i in range(1, 7)])
    return out


class UnpairedPhotos:
    """The training part of folders of real degraded photographs; :meth:`crop` draws one
    square crop (resized to ``load_size`` square first, as the renders' scenes are) with its
    class map."""

    def __init__(self, dirs: Sequence[str | Path], clean_dirs: Sequence[str | Path], max_side: int = 512):
        if not dirs or not clean_dirs:
            raise InvalidParameterError("model.losses.real_colour needs data.unpaired_dirs (real degraded photographs) "
                                        "and data.unpaired_clean_dirs (clean ones with SUIM masks in masks/)")
        self.files = [p for d in dirs for p in degraded_photos(Path(d), "train")]
        self.clean_dirs = tuple(str(Path(d)) for d in clean_dirs)
        self.max_side = int(max_side)

    def __len__(self) -> int:
        return len(self.files)

    def reference(self) -> torch.Tensor:
        return reference_colours(self.clean_dirs)

    def crop(self, gen: torch.Generator, load_size: int | None, crop_size: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(3, c, c) sRGB in [0, 1] and (c, c) int64 class codes of a photograph drawn by ``gen``."""
        path = self.files[int(torch.randint(len(self.files), (), generator=gen))]
        rgb, codes = _photo_and_classes(str(path), self.max_side)
        img = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1)[None].float() / 255.0
        cls = torch.from_numpy(codes)[None, None].float()
        if load_size is not None:
            img = F.interpolate(img, (load_size, load_size), mode="bilinear", antialias=True, align_corners=False)
            cls = F.interpolate(cls, (load_size, load_size), mode="nearest")
        h, w = img.shape[-2:]
        if h < crop_size or w < crop_size:
            raise InputFileError(path, f"is {w}x{h}, smaller than crop_size {crop_size}")
        top = int(torch.randint(h - crop_size + 1, (), generator=gen))
        left = int(torch.randint(w - crop_size + 1, (), generator=gen))
        img = img[0, :, top : top + crop_size, left : left + crop_size].clamp(0, 1)
        cls = cls[0, 0, top : top + crop_size, left : left + crop_size].long()
        if bool(torch.rand((), generator=gen) < 0.5):
            img, cls = img.flip(-1), cls.flip(-1)
        return img.contiguous(), cls.contiguous()
