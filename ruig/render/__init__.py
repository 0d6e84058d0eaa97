"""Tensor renderer of underwater images from in-air RGB-D: the stage functions, their
composition :func:`render` (with its CPU fast path, ``backend=``) and its module twin."""

from ruig.render.functional import (
    NYU_INTRINSICS,
    RenderParams,
    Stages,
    auto_exposure,
    camera_gains,
    depth_to_range,
    linear_to_srgb,
    quantize_8bit,
    sensor_noise,
    srgb_to_linear,
    underwater_linear,
    white_balance_error,
)
from ruig.render.module import Renderer
from ruig.render.pipeline import BACKENDS, render, render_one

__all__ = [
    "BACKENDS", "NYU_INTRINSICS", "RenderParams", "Renderer", "Stages", "auto_exposure", "camera_gains",
    "depth_to_range", "linear_to_srgb", "quantize_8bit", "render", "render_one", "sensor_noise", "srgb_to_linear",
    "underwater_linear", "white_balance_error",
]
