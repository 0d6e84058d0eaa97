"""``nn.Module`` twin of :func:`ruig.render.render`."""

from __future__ import annotations

import torch
from torch import nn

from ruig.render.functional import RenderParams, Stages
from ruig.render.pipeline import check_backend, render


class Renderer(nn.Module):
    """Renders underwater images with fixed stage switches; see :func:`ruig.render.render`.

    >>> import torch
    >>> r = Renderer(Stages.physics_only())
    >>> out = r(torch.rand(2, 3, 8, 8), torch.full((2, 8, 8), 2.0), RenderParams.plain(["I", "9C"], [3.0, 3.0]))
    >>> tuple(out.shape)
    (2, 3, 8, 8)
    """

    def __init__(self, stages: Stages = Stages(), backend: str = "auto"):
        super().__init__()
        self.stages, self.backend = stages, check_backend(backend)

    def forward(self, clean: torch.Tensor, range_m: torch.Tensor, params: RenderParams) -> torch.Tensor:
        return render(clean, range_m, params, self.stages, backend=self.backend)
