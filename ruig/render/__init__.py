"""Tensor renderer of underwater images from in-air RGB-D (functions and module twins)."""

from ruig.render.functional import (
    NYU_INTRINSICS,
    RenderParams,
    Stages,
    auto_exposure,
    depth_to_range,
    linear_to_srgb,
    quantize_8bit,
    render,
    render_one,
    sensor_noise,
    srgb_to_linear,
    underwater_linear,
    white_balance_error,
)
from ruig.render.module import Renderer

__all__ = [
    "NYU_INTRINSICS", "RenderParams", "Renderer", "Stages", "auto_exposure", "depth_to_range",
    "linear_to_srgb", "quantize_8bit", "render", "render_one", "sensor_noise", "srgb_to_linear",
    "underwater_linear", "white_balance_error",
]
