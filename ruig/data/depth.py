"""Checks and hole filling of metric depth maps, shared by every RGB-D source."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from ruig.errors import InputFileError

#: A median above this many metres means the map is almost surely in millimetres.
MILLIMETRE_SUSPECT_M = 100.0


def clean_depth(depth_m: np.ndarray, source: object) -> np.ndarray:
    """Validate a metric depth map (H, W) and fill its holes; returns float32 metres.

    Holes are 0, NaN or +Inf (Kinect convention: 0 = missing). Rule: each hole takes the
    depth of the nearest valid pixel (Euclidean distance transform), which continues
    surfaces across small gaps and borders. Errors name ``source``: negative depth, no
    valid pixel, or values that look like millimetres read as metres.
    """
    d = np.asarray(depth_m, dtype=np.float32)
    if d.ndim != 2:
        raise InputFileError(source, f"depth must be a single-channel (H, W) map, got shape {d.shape}")
    if np.any(d == -np.inf) or np.any(d[np.isfinite(d)] < 0):
        raise InputFileError(source, "depth has negative values")
    valid = np.isfinite(d) & (d > 0)
    if not valid.any():
        raise InputFileError(source, "depth has no valid pixel (all 0, NaN or Inf)")
    median = float(np.median(d[valid]))
    if median > MILLIMETRE_SUSPECT_M:
        raise InputFileError(
            source, f"depth median is {median:.0f} m: this looks like millimetres read as metres "
                    "(16-bit PNG depth is in mm, .npy depth in m)")
    if valid.all():
        return d
    _, (iy, ix) = ndimage.distance_transform_edt(~valid, return_indices=True)
    return d[iy, ix]
