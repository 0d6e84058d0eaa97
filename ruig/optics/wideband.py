"""Wideband (per camera channel) attenuation of the revised image formation model.

Akkaynak & Treibitz, "A revised underwater image formation model", CVPR 2018 (AT18),
Eqs. 5-8, with the light at vertical depth d given by Kd (RUIG paper, Desai et al. 2021,
Eq. 6/7 with the sign typo fixed: both exponentials decay). For a grey object::

    E(d, l)   = E0(l) exp(-Kd(l) d)
    W_c       = int S_c E0
    T_c(r; d) = int S_c E(d) exp(-c r) / W_c                  direct transmission
    B_c(r; d) = int S_c (b/c) E(d) (1 - exp(-c r)) / W_c      backscatter
    t_vertical_c = T_c(0; d),  b_inf_c = int S_c (b/c) E(d) / W_c
    beta_d_c(r) = -ln(T_c(r; d) / T_c(0; d)) / r,  beta_b_c(r) = -ln(1 - B_c / b_inf_c) / r

Integrals use the trapezoid rule on the 5 nm grid. Sums of exponentials are evaluated in
the log domain so that long ranges in turbid water do not underflow.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.special import logsumexp

from ruig.errors import InvalidParameterError
from ruig.optics.spectra import (
    camera_sensitivity,
    check_camera,
    check_water_type,
    illuminant_d65,
    mallett_basis,
    trapezoid_weights,
    water_spectra,
)


def check_nonnegative(name: str, value, unit: str = "metres") -> np.ndarray:
    """``value`` as a float64 array, or :class:`InvalidParameterError` if any is not a
    number, not finite or < 0."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"{name} must be numbers ({unit}), got {value!r}") from None
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError(f"{name} must be finite, got {value!r}")
    if np.any(arr < 0):
        raise InvalidParameterError(f"{name} must be >= 0 ({unit}), got {value!r}")
    return arr


@dataclass(frozen=True)
class SpectralModel:
    """Everything the integrals need for one (water type, camera), on the 5 nm grid.

    ``weights[c, l] = S_c(l) E0(l) q_l / W_c`` with trapezoid weights ``q`` (each row sums
    to 1), so ``T_c(r; d) = sum_l weights[c, l] exp(-kd_l d - c_l r)``.
    """

    water: str
    camera: str
    weights: np.ndarray  # (3, L)
    c: np.ndarray  # (L,) beam attenuation
    albedo: np.ndarray  # (L,) single-scattering albedo b / c
    kd: np.ndarray  # (L,)


@lru_cache(maxsize=None)
def spectral_model(water: str, camera: str = "nikon_d90", kd_source: str = "jerlov1976") -> SpectralModel:
    """Build (and cache) the :class:`SpectralModel` of a water type seen by a camera."""
    check_water_type(water)
    check_camera(camera)
    w = water_spectra(water, kd_source)
    raw = camera_sensitivity(camera) * illuminant_d65() * trapezoid_weights()
    weights = raw / raw.sum(axis=1, keepdims=True)
    return SpectralModel(water, camera, weights, w.c, w.b / w.c, w.kd)


def _log_integral(model: SpectralModel, spectral_factor: np.ndarray, depth_m, range_m) -> np.ndarray:
    """``ln sum_l weights[c,l] f_l exp(-kd_l d - c_l r)`` broadcast over d and r; (..., 3)."""
    d = np.asarray(depth_m, dtype=np.float64)[..., None, None]
    r = np.asarray(range_m, dtype=np.float64)[..., None, None]
    with np.errstate(divide="ignore"):
        log_w = np.log(model.weights * spectral_factor)  # zero sensitivity -> -inf, fine
    return logsumexp(log_w - model.kd * d - model.c * r, axis=-1)


def transmission(model: SpectralModel, depth_m, range_m) -> np.ndarray:
    """Direct transmission ``T_c(r; d)`` of a grey object, shape ``broadcast(d, r) + (3,)``."""
    return np.exp(_log_integral(model, 1.0, depth_m, range_m))


def veiling_light(model: SpectralModel, depth_m) -> np.ndarray:
    """Veiling light ``b_inf_c(d)`` (backscatter at infinite range), shape ``d.shape + (3,)``."""
    return np.exp(_log_integral(model, model.albedo, depth_m, 0.0))


def backscatter(model: SpectralModel, depth_m, range_m) -> np.ndarray:
    """Backscatter ``B_c(r; d)``, shape ``broadcast(d, r) + (3,)``; 0 at r = 0."""
    d = np.asarray(depth_m, dtype=np.float64)[..., None, None]
    r = np.asarray(range_m, dtype=np.float64)[..., None, None]
    terms = model.weights * model.albedo * np.exp(-model.kd * d) * -np.expm1(-model.c * r)
    return terms.sum(axis=-1)


def reflectance_matrix(model: SpectralModel, depth_m, range_m) -> np.ndarray:
    """Direct signal matrix ``M_ck(r; d) = int S_c rho_k E(d) exp(-c r) / W_c``, (..., 3, 3).

    ``rho_k`` is the Mallett & Yuksel (2019) sRGB basis; because the basis sums to one,
    ``M @ (1, 1, 1) = T``.
    """
    d = np.asarray(depth_m, dtype=np.float64)[..., None, None, None]
    r = np.asarray(range_m, dtype=np.float64)[..., None, None, None]
    w = model.weights[:, None, :] * mallett_basis()[None, :, :]  # (3, 3, L)
    return (w * np.exp(-model.kd * d - model.c * r)).sum(axis=-1)


def beta_d(model: SpectralModel, depth_m, range_m) -> np.ndarray:
    """Effective direct-signal coefficient; at r = 0 its limit, the weighted mean of c."""
    d, r = np.broadcast_arrays(np.asarray(depth_m, float), np.asarray(range_m, float))
    log_t0 = _log_integral(model, 1.0, d, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        finite = (log_t0 - _log_integral(model, 1.0, d, r)) / r[..., None]
    limit = np.exp(_log_integral(model, model.c, d, 0.0) - log_t0)
    return np.where(r[..., None] > 0, finite, limit)


def beta_b(model: SpectralModel, depth_m, range_m) -> np.ndarray:
    """Effective backscatter coefficient; at r = 0 its limit ``int S b E / int S (b/c) E``."""
    d, r = np.broadcast_arrays(np.asarray(depth_m, float), np.asarray(range_m, float))
    log_binf = _log_integral(model, model.albedo, d, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        # 1 - B / b_inf = int S (b/c) E exp(-c r) / int S (b/c) E: no cancellation.
        finite = (log_binf - _log_integral(model, model.albedo, d, r)) / r[..., None]
    limit = np.exp(_log_integral(model, model.albedo * model.c, d, 0.0) - log_binf)
    return np.where(r[..., None] > 0, finite, limit)


@dataclass(frozen=True)
class Wideband:
    """Wideband coefficients of one (water, camera, vertical depth, range); each (R, G, B)."""

    water: str
    camera: str
    depth_m: float
    range_m: float
    t_vertical: tuple[float, float, float]
    beta_d: tuple[float, float, float]
    beta_b: tuple[float, float, float]
    b_inf: tuple[float, float, float]

    def render_grey(self, albedo: float = 1.0) -> tuple[float, float, float]:
        """Paper Eq. 7 for a grey object: ``J t_v exp(-beta_d r) + b_inf (1 - exp(-beta_b r))``."""
        r = self.range_m
        return tuple(
            albedo * t * np.exp(-bd * r) + bi * (1 - np.exp(-bb * r))
            for t, bd, bb, bi in zip(self.t_vertical, self.beta_d, self.beta_b, self.b_inf)
        )


def wideband(water: str, depth_m: float, range_m: float, camera: str = "nikon_d90",
             kd_source: str = "jerlov1976") -> Wideband:
    """Wideband coefficients of the revised model (paper Eq. 7, AT18 Eqs. 5-8).

    >>> wb = wideband("I", depth_m=5, range_m=5)
    >>> [round(v, 3) for v in wb.beta_d]
    [0.115, 0.049, 0.025]
    >>> wideband("X", 5, 5)
    Traceback (most recent call last):
    ...
    ruig.errors.UnknownNameError: unknown water type 'X'; valid choices: I, IA, IB, II, III, 1C, 3C, 5C, 7C, 9C
    """
    d = float(check_nonnegative("depth_m", depth_m))
    r = float(check_nonnegative("range_m", range_m))
    model = spectral_model(water, camera, kd_source)

    def as3(x: np.ndarray) -> tuple[float, float, float]:
        return tuple(float(v) for v in np.asarray(x).reshape(3))

    return Wideband(
        water=water, camera=camera, depth_m=d, range_m=r,
        t_vertical=as3(transmission(model, d, 0.0)),
        beta_d=as3(beta_d(model, d, r)),
        beta_b=as3(beta_b(model, d, r)),
        b_inf=as3(veiling_light(model, d)),
    )
