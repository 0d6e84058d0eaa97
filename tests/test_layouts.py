"""Every fast path gives the torch path's result for any memory layout and dtype: permuted
HWC photos, slices, flips, channels-last, and uint8 / float16 / float32 / float64 input."""

from __future__ import annotations

import importlib

import pytest
import torch

from ruig.metrics import ccf, uciqe, uiqm
from ruig.render import RenderParams, Stages, render

MODULES = {name: importlib.import_module(f"ruig.metrics.{name}") for name in ("uiqm", "uciqe", "ccf")}
METRICS = {"uiqm": uiqm, "uciqe": uciqe, "ccf": ccf}


def _image(seed: int, h: int = 70, w: int = 90) -> torch.Tensor:
    """A smooth colour image with edges (CCF and UIQM need structure), (3, h, w) in [0, 1]."""
    g = torch.Generator().manual_seed(seed)
    coarse = torch.rand(1, 3, 6, 8, generator=g)
    x = torch.nn.functional.interpolate(coarse, (h, w), mode="bilinear", align_corners=False)[0]
    x[:, h // 3 : h // 2, w // 4 : w // 2] += 0.3
    return x.clamp(0, 1)


def _layouts(x: torch.Tensor, seed: int):
    """(name, tensor) pairs holding the same (1, 3, H, W) values in different memory layouts."""
    hwc = x.permute(1, 2, 0).contiguous()
    yield "from HWC", hwc.permute(2, 0, 1)[None]
    yield "channels_last", x[None].contiguous(memory_format=torch.channels_last)
    big = torch.zeros(1, 5, x.shape[1] + 3, x.shape[2] + 7, dtype=x.dtype)
    big[0, 1:4, 2 : 2 + x.shape[1], 3 : 3 + x.shape[2]] = x
    yield "slice of a larger tensor", big[:, 1:4, 2 : 2 + x.shape[1], 3 : 3 + x.shape[2]]
    yield "transposed twice", x.transpose(1, 2).contiguous().transpose(1, 2)[None]
    flipped = x.flip(-1).contiguous()
    yield "flipped back", flipped[None].flip(-1)
    g = torch.Generator().manual_seed(seed)
    perm = torch.randperm(3, generator=g)
    inv = torch.argsort(perm)
    yield "channel-permuted view", x[perm].contiguous()[inv][None]


DTYPES = {"uint8": None, "float16": torch.float16, "float32": torch.float32, "float64": torch.float64}


def _as(x: torch.Tensor, dtype: str) -> torch.Tensor:
    if dtype == "uint8":
        return (x * 255).round().to(torch.uint8)
    return (x * 255).round().div(255).to(DTYPES[dtype])


@pytest.mark.parametrize("metric", ["uiqm", "uciqe", "ccf"])
@pytest.mark.parametrize("dtype", list(DTYPES))
def test_metric_kernel_equals_torch_path_for_any_layout(monkeypatch, metric, dtype):
    for seed in range(2):
        base = _as(_image(seed), dtype)
        ref = METRICS[metric](base[None].contiguous().double() / (255 if dtype == "uint8" else 1), backend="torch")
        for name, x in _layouts(base, seed):
            got = METRICS[metric](x)
            torch.testing.assert_close(got.double(), ref.double(), rtol=1e-9, atol=1e-9,
                                       msg=f"{metric} on {dtype} {name}")


@pytest.mark.parametrize("dtype", list(DTYPES))
def test_render_equals_torch_path_for_any_layout(monkeypatch, dtype):
    params = RenderParams.plain(["III"], [4.0])
    stages = Stages(noise=False, white_balance=False)
    for seed in range(2):
        base = _as(_image(seed, 48, 64), dtype)
        r = torch.linspace(0.5, 6.0, 48 * 64).reshape(1, 48, 64)
        ref = render(base[None].contiguous(), r, params, stages, backend="torch")
        for name, x in _layouts(base, seed):
            got = render(x, r, params, stages)
            diff = (got.double() - ref.double()).abs()
            # 8-bit output: at most one level off, for rare values (the kernel's documented bound).
            assert float(diff.max()) <= 1 / 255 + 1e-6, f"render on {dtype} {name}"
            assert float((diff > 1e-6).double().mean()) < 0.01, f"render on {dtype} {name}"
