"""Spectral tables on RUIG's common wavelength grid.

Water optics (Solonenko & Mobley 2015 IOPs, Jerlov 1976 Kd) and camspec camera curves are
package data (see ``data/README.md`` for sources and licences); the D65 illuminant, the
``Nikon 5100 (NPL)`` camera and the Mallett & Yuksel (2019) reflectance basis come from
colour-science. Every table is resampled by colour-science's linear interpolator onto
:data:`SPECTRAL_SHAPE` (400-700 nm, 5 nm), the grid on which all integrals are taken.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

import numpy as np

from ruig.errors import UnknownNameError

#: The 10 Jerlov water types, oceanic then coastal.
WATER_TYPES: tuple[str, ...] = ("I", "IA", "IB", "II", "III", "1C", "3C", "5C", "7C", "9C")
OCEAN_TYPES: tuple[str, ...] = WATER_TYPES[:5]
COASTAL_TYPES: tuple[str, ...] = WATER_TYPES[5:]

#: Camera names. The first three are camspec (CC BY-NC-SA 4.0), the last comes from
#: colour-science under its permissive licence.
CAMERAS: tuple[str, ...] = ("nikon_d90", "canon_5d_mark_ii", "nikon_d5100", "nikon_5100_npl")
_CAMSPEC_FILES = {
    "nikon_d90": "camera_nikon_d90.csv",
    "canon_5d_mark_ii": "camera_canon_5d_mark_ii.csv",
    "nikon_d5100": "camera_nikon_d5100.csv",
}
_COLOUR_CAMERAS = {"nikon_5100_npl": "Nikon 5100 (NPL)"}

#: Kd tables: Jerlov (1976), the default, or Austin & Petzold (1986) for I..1C.
KD_SOURCES: tuple[str, ...] = ("jerlov1976", "austin_petzold1986")
_KD_FILES = {"jerlov1976": "jerlov_kd.csv", "austin_petzold1986": "jerlov_kd_austin_petzold1986.csv"}

#: The integration grid: 400..700 nm every 5 nm (10 nm changes coefficients by < 1 %).
SPECTRAL_START, SPECTRAL_END, SPECTRAL_INTERVAL = 400, 700, 5


def _colour():
    """colour-science, imported on first use: it takes seconds to import, and programs that
    only restore photographs never need it."""
    import colour

    return colour


def __getattr__(name: str):
    if name == "SPECTRAL_SHAPE":  # the grid as a colour.SpectralShape
        return _colour().SpectralShape(SPECTRAL_START, SPECTRAL_END, SPECTRAL_INTERVAL)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def wavelengths_nm() -> np.ndarray:
    """The integration grid in nm, shape (61,)."""
    return np.arange(SPECTRAL_START, SPECTRAL_END + SPECTRAL_INTERVAL / 2, SPECTRAL_INTERVAL, dtype=np.float64)


def check_water_type(name: str) -> str:
    """Return ``name`` if it is a Jerlov type, else raise :class:`UnknownNameError`."""
    if name not in WATER_TYPES:
        raise UnknownNameError("water type", name, WATER_TYPES)
    return name


def check_camera(name: str) -> str:
    """Return ``name`` if it is a known camera, else raise :class:`UnknownNameError`."""
    if name not in CAMERAS:
        raise UnknownNameError("camera", name, CAMERAS)
    return name


def _read_table(filename: str) -> tuple[np.ndarray, dict[str, list[str]]]:
    text = resources.files("ruig.optics").joinpath("data", filename).read_text(encoding="utf-8")
    rows = list(csv.DictReader(text.splitlines()))
    wl = np.array([float(r["wavelength_nm"]) for r in rows])
    columns = {k: [r[k] for r in rows] for k in rows[0] if k != "wavelength_nm"}
    return wl, columns


def _resample(wl: np.ndarray, values: np.ndarray, labels: list[str]) -> np.ndarray:
    """Linear interpolation onto :data:`SPECTRAL_SHAPE` with colour-science; (len(labels), 61)."""
    colour = _colour()
    wl = np.asarray(wl, dtype=np.float64)
    lo, hi = SPECTRAL_START, SPECTRAL_END
    if not (np.isin(lo, wl) and np.isin(hi, wl)):
        raise ValueError(f"table {labels} has no samples at {lo:g} and {hi:g} nm")
    # Rows outside 400..700 nm never enter a linear interpolation on that span; dropping
    # them also leaves colour-science a uniform table (the IOPs have 300, 310, 350 nm).
    keep = (wl >= lo) & (wl <= hi)
    msds = colour.MultiSpectralDistributions(
        dict(zip(wl[keep], np.asarray(values)[keep])), labels=labels, interpolator=colour.LinearInterpolator
    )
    grid = colour.SpectralShape(SPECTRAL_START, SPECTRAL_END, SPECTRAL_INTERVAL)
    msds = msds.copy().interpolate(grid, interpolator=colour.LinearInterpolator)
    return np.ascontiguousarray(msds.values.T, dtype=np.float64)


@dataclass(frozen=True)
class WaterSpectra:
    """Spectral optics of one Jerlov water type on the 5 nm grid (all in 1/m, shape (61,)).

    ``a`` absorption, ``b`` total scattering, ``c = a + b`` beam attenuation (Solonenko &
    Mobley 2015), ``kd`` diffuse downwelling attenuation (Jerlov 1976 by default).
    """

    name: str
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    kd: np.ndarray
    kd_source: str


@lru_cache(maxsize=None)
def water_spectra(name: str, kd_source: str = "jerlov1976") -> WaterSpectra:
    """Load the optics of Jerlov type ``name`` on the integration grid.

    >>> w = water_spectra("I")
    >>> round(float(w.c[30]), 4)  # c at 550 nm
    0.0637
    """
    check_water_type(name)
    if kd_source not in KD_SOURCES:
        raise UnknownNameError("Kd source", kd_source, KD_SOURCES)
    wl, cols = _read_table("jerlov_iop.csv")
    ab = np.array([[float(v) for v in cols[f"{q}_{name}"]] for q in ("a", "b")]).T
    a, b = _resample(wl, ab, ["a", "b"])
    kwl, kcols = _read_table(_KD_FILES[kd_source])
    if f"Kd_{name}" not in kcols:
        have = [k.removeprefix("Kd_") for k in kcols]
        raise UnknownNameError(f"water type for Kd source {kd_source}", name, have)
    (kd,) = _resample(kwl, np.array([[float(v)] for v in kcols[f"Kd_{name}"]]), ["Kd"])
    for arr in (a, b, kd):
        arr.setflags(write=False)
    c = a + b
    c.setflags(write=False)
    return WaterSpectra(name=name, a=a, b=b, c=c, kd=kd, kd_source=kd_source)


def iop_flags(name: str) -> dict[str, dict[float, str]]:
    """Per-wavelength provenance of the ``a`` and ``b`` cells of a water type.

    Values are ``published`` or the rule that filled a missing or defective cell (IA and
    IB are inferred throughout; see ``ruig/optics/data/README.md``).

    >>> iop_flags("IA")["b"][550.0]
    'inferred_from_3band_SM_values'
    >>> iop_flags("I")["a"][550.0]
    'published'
    """
    check_water_type(name)
    wl, cols = _read_table("jerlov_iop_flags.csv")
    return {q: dict(zip(wl.tolist(), cols[f"{q}_{name}"])) for q in ("a", "b")}


@lru_cache(maxsize=None)
def camera_sensitivity(name: str) -> np.ndarray:
    """Spectral sensitivity S_c of a camera, rows R, G, B, shape (3, 61), read-only."""
    colour = _colour()
    check_camera(name)
    if name in _CAMSPEC_FILES:
        wl, cols = _read_table(_CAMSPEC_FILES[name])
        values = np.array([[float(v) for v in cols[k]] for k in ("r", "g", "b")]).T
        out = _resample(wl, values, ["r", "g", "b"])
    else:
        msds = colour.MSDS_CAMERA_SENSITIVITIES[_COLOUR_CAMERAS[name]]
        out = _resample(msds.wavelengths, msds.values, list(msds.labels))
    out.setflags(write=False)
    return out


@lru_cache(maxsize=None)
def illuminant_d65() -> np.ndarray:
    """CIE D65 spectral power (colour-science), shape (61,), read-only."""
    colour = _colour()
    sd = colour.SDS_ILLUMINANTS["D65"]
    (out,) = _resample(sd.wavelengths, sd.values[:, None], ["D65"])
    out.setflags(write=False)
    return out


@lru_cache(maxsize=None)
def mallett_basis() -> np.ndarray:
    """Mallett & Yuksel (2019) reflectance basis of linear sRGB, rows R, G, B, (3, 61).

    The three spectra sum to one at every wavelength, so white (1, 1, 1) is a perfect
    grey reflector.
    """
    colour = _colour()
    msds = colour.recovery.MSDS_BASIS_FUNCTIONS_sRGB_MALLETT2019
    out = _resample(msds.wavelengths, msds.values, list(msds.labels))
    out.setflags(write=False)
    return out


def trapezoid_weights() -> np.ndarray:
    """Trapezoid-rule quadrature weights of the 5 nm grid (nm), shape (61,)."""
    q = np.full(len(wavelengths_nm()), float(SPECTRAL_INTERVAL))
    q[[0, -1]] *= 0.5
    return q
