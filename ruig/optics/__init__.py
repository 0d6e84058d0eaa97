"""Spectral underwater optics: Jerlov water types, cameras, wideband coefficients, lookup tables."""

from ruig.optics.lut import Optics, OpticsLUT, batch_optics, build_lut, get_lut
from ruig.optics.spectra import (
    CAMERAS,
    COASTAL_TYPES,
    KD_SOURCES,
    OCEAN_TYPES,
    SPECTRAL_SHAPE,
    WATER_TYPES,
    camera_sensitivity,
    illuminant_d65,
    iop_flags,
    mallett_basis,
    wavelengths_nm,
    water_spectra,
)
from ruig.optics.wideband import (
    SpectralModel,
    Wideband,
    backscatter,
    reflectance_matrix,
    spectral_model,
    transmission,
    veiling_light,
    wideband,
)

__all__ = [
    "CAMERAS", "COASTAL_TYPES", "KD_SOURCES", "OCEAN_TYPES", "SPECTRAL_SHAPE", "WATER_TYPES",
    "Optics", "OpticsLUT", "SpectralModel", "Wideband", "backscatter", "batch_optics",
    "build_lut", "camera_sensitivity", "get_lut", "illuminant_d65", "iop_flags",
    "mallett_basis", "reflectance_matrix", "spectral_model", "transmission", "veiling_light",
    "wavelengths_nm", "water_spectra", "wideband",
]
