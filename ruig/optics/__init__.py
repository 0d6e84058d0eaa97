"""Spectral underwater optics: Jerlov water types, cameras, wideband coefficients, and the
per-batch range tables the renderer reads (:func:`batch_optics`). The lookup tables,
spectra and basis details live in :mod:`ruig.optics.lut`, :mod:`ruig.optics.spectra` and
:mod:`ruig.optics.wideband`."""

from ruig.optics.lut import batch_optics
from ruig.optics.spectra import CAMERAS, COASTAL_TYPES, OCEAN_TYPES, WATER_TYPES, camera_sensitivity, water_spectra
from ruig.optics.wideband import Wideband, backscatter, spectral_model, transmission, veiling_light, wideband

__all__ = [
    "CAMERAS", "COASTAL_TYPES", "OCEAN_TYPES", "WATER_TYPES", "Wideband", "backscatter", "batch_optics",
    "camera_sensitivity", "spectral_model", "transmission", "veiling_light", "water_spectra", "wideband",
]
