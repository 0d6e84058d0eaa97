"""torchmetrics ``Metric`` wrappers: mean of the per-image scores over all updates."""

from __future__ import annotations

import torch
from torchmetrics import Metric

from ruig.errors import UnknownNameError
from ruig.metrics.ccf import ccf
from ruig.metrics.common import BACKENDS
from ruig.metrics.uciqe import uciqe
from ruig.metrics.uiqm import uiqm


class _MeanOfImages(Metric):
    full_state_update = False
    higher_is_better = True
    is_differentiable = False

    def __init__(self, convention: str, backend: str = "auto", **kwargs):
        super().__init__(**kwargs)
        if backend not in BACKENDS:  # a typo fails here, not at the first update
            raise UnknownNameError("metric backend", backend, BACKENDS)
        self.convention, self.backend = convention, backend
        self.add_state("total", torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")

    def _score(self, images: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def update(self, images: torch.Tensor) -> None:
        scores = self._score(images)
        self.total += scores.sum()
        self.count += scores.numel()

    def compute(self) -> torch.Tensor:
        return self.total / self.count


class UIQM(_MeanOfImages):
    """Mean UIQM of (B, 3, H, W) sRGB images; convention ``paper`` by default."""

    def __init__(self, convention: str = "paper", backend: str = "auto", **kwargs):
        super().__init__(convention, backend, **kwargs)

    def _score(self, images):
        return uiqm(images, self.convention, backend=self.backend)


class UCIQE(_MeanOfImages):
    """Mean UCIQE of (B, 3, H, W) sRGB images; convention ``matlab`` by default."""

    def __init__(self, convention: str = "matlab", backend: str = "auto", **kwargs):
        super().__init__(convention, backend, **kwargs)

    def _score(self, images):
        return uciqe(images, self.convention, backend=self.backend)


class CCF(_MeanOfImages):
    """Mean CCF of (B, 3, H, W) sRGB images; convention ``matlab`` with Octave's Canny
    (``canny="octave"``) by default, or ``canny="matlab"``."""

    def __init__(self, convention: str = "matlab", canny: str = "octave", backend: str = "auto", **kwargs):
        super().__init__(convention, backend, **kwargs)
        self.canny = canny

    def _score(self, images):
        return ccf(images, self.convention, canny=self.canny, backend=self.backend)
