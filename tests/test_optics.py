"""Wideband coefficients against an independent integral written here, physics limits, errors."""

from __future__ import annotations

import csv

import colour
import numpy as np
import pytest

from ruig.errors import InvalidParameterError, UnknownNameError
from ruig.optics import (
    CAMERAS,
    WATER_TYPES,
    backscatter,
    camera_sensitivity,
    spectral_model,
    transmission,
    veiling_light,
    wideband,
)
from ruig.optics.spectra import iop_flags
from ruig.optics.wideband import reflectance_matrix

# ---------------------------------------------------------------- independent reference
# Reads the source CSVs of ../shared (not the package copies), resamples with numpy.interp
# and integrates with numpy.trapezoid in the linear domain, as the revised model defines it.
WL = np.arange(400.0, 700.1, 5.0)


def _csv(path):
    rows = list(csv.DictReader(open(path)))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


@pytest.fixture(scope="module")
def reference(shared_dir):
    optics = shared_dir / "data" / "optics"
    iop, kd, cam = _csv(optics / "jerlov_iop.csv"), _csv(optics / "jerlov_kd.csv"), _csv(optics / "camera_nikon_d90.csv")
    d65 = colour.SDS_ILLUMINANTS["D65"]
    e0 = np.interp(WL, d65.wavelengths, d65.values)
    s = np.stack([np.interp(WL, cam["wavelength_nm"], cam[ch]) for ch in "rgb"])

    def coefficients(water, d, r):
        a = np.interp(WL, iop["wavelength_nm"], iop[f"a_{water}"])
        b = np.interp(WL, iop["wavelength_nm"], iop[f"b_{water}"])
        c = a + b
        k = np.interp(WL, kd["wavelength_nm"], kd[f"Kd_{water}"])
        white = np.trapezoid(s * e0, WL, axis=1)
        e = e0 * np.exp(-k * d)
        t0 = np.trapezoid(s * e, WL, axis=1) / white
        t = np.trapezoid(s * e * np.exp(-c * r), WL, axis=1) / white
        b_inf = np.trapezoid(s * (b / c) * e, WL, axis=1) / white
        bs = np.trapezoid(s * (b / c) * e * (1 - np.exp(-c * r)), WL, axis=1) / white
        return {"t_vertical": t0, "beta_d": -np.log(t / t0) / r, "b_inf": b_inf,
                "beta_b": -np.log(1 - bs / b_inf) / r, "T": t, "B": bs}

    return coefficients


@pytest.mark.parametrize("water", WATER_TYPES)
@pytest.mark.parametrize("depth_m,range_m", [(0.0, 0.5), (5.0, 5.0), (12.0, 2.0), (25.0, 9.0)])
def test_wideband_matches_independent_integral(reference, water, depth_m, range_m):
    ref = reference(water, depth_m, range_m)
    wb = wideband(water, depth_m, range_m)
    for name in ("t_vertical", "beta_d", "beta_b", "b_inf"):
        np.testing.assert_allclose(getattr(wb, name), ref[name], rtol=5e-3, err_msg=name)
    model = spectral_model(water)
    np.testing.assert_allclose(transmission(model, depth_m, range_m), ref["T"], rtol=5e-3)
    np.testing.assert_allclose(backscatter(model, depth_m, range_m), ref["B"], rtol=5e-3)


SANITY = {  # sanity values of the revised model for the Nikon D90, d = 5 m, r = 5 m
    "I": {"beta_d": (0.116, 0.049, 0.025), "beta_b": (0.036, 0.034, 0.023), "b_inf": (0.020, 0.049, 0.128)},
    "9C": {"beta_d": (3.04, 3.32, 3.55)},
}


@pytest.mark.parametrize("water", sorted(SANITY))
def test_design_sanity_values(water):
    wb = wideband(water, 5.0, 5.0)
    for name, expected in SANITY[water].items():
        np.testing.assert_allclose(getattr(wb, name), expected, rtol=0.02, atol=5e-4, err_msg=name)


def test_spectral_hardening_and_beta_d_differs_from_beta_b():
    # Expected: type I red beta_d 0.135 at 1 m, 0.116 at 5 m (d = 5 m); beta_b 0.039 at 1 m.
    near, far = wideband("I", 5.0, 1.0), wideband("I", 5.0, 5.0)
    assert near.beta_d[0] == pytest.approx(0.135, rel=0.03)
    assert far.beta_d[0] == pytest.approx(0.116, rel=0.02)
    assert near.beta_b[0] == pytest.approx(0.039, rel=0.05)
    assert near.beta_d[0] > 3 * near.beta_b[0]


def test_paper_eq7_reproduces_the_integrals():
    for water in ("I", "III", "9C"):
        wb = wideband(water, 5.0, 5.0)
        model = spectral_model(water)
        expected = transmission(model, 5.0, 5.0) * 0.5 + backscatter(model, 5.0, 5.0)
        np.testing.assert_allclose(wb.render_grey(0.5), expected, rtol=1e-9)


@pytest.mark.parametrize("water", WATER_TYPES)
def test_limits(water):
    model = spectral_model(water)
    d = 5.0
    r = np.array([0.0, 1e-6, 0.1, 1, 3, 10, 30, 200])
    t, b = transmission(model, d, r), backscatter(model, d, r)
    b_inf = veiling_light(model, d)
    # r -> 0: no backscatter, T equals the vertical transmission, finite coefficients.
    assert np.all(b[0] == 0)
    np.testing.assert_allclose(t[0], wideband(water, d, 0.0).t_vertical, rtol=1e-12)
    at0, tiny = wideband(water, d, 0.0), wideband(water, d, 1e-6)
    assert np.all(np.isfinite(at0.beta_b)) and np.all(np.isfinite(at0.beta_d))
    np.testing.assert_allclose(at0.beta_b, tiny.beta_b, rtol=1e-4)
    np.testing.assert_allclose(at0.beta_d, tiny.beta_d, rtol=1e-4)
    # monotone in range; r -> infinity gives B -> b_inf.
    assert np.all(np.diff(t, axis=0) <= 0) and np.all(np.diff(b, axis=0) >= 0)
    assert np.all(np.diff(t[:5], axis=0) < 0) and np.all(np.diff(b[:5], axis=0) > 0)
    far = backscatter(model, d, 5000.0)
    np.testing.assert_allclose(far, b_inf, rtol=1e-6)
    # deeper never brightens
    depths = np.linspace(0, 30, 31)
    for f in (transmission(model, depths, 3.0), backscatter(model, depths, 3.0)):
        assert np.all(np.diff(f, axis=0) < 0)
    # d = 0 and r = 0 returns the input: T = 1, B = 0
    np.testing.assert_allclose(transmission(model, 0.0, 0.0), 1.0, rtol=1e-12)


def test_coastal_attenuates_more_than_ocean():
    clear, turbid = wideband("I", 5.0, 5.0), wideband("9C", 5.0, 5.0)
    assert all(t > c for t, c in zip(turbid.beta_d, clear.beta_d))
    assert all(t < c for t, c in zip(turbid.t_vertical, clear.t_vertical))


def test_reflectance_matrix_grey_equals_transmission():
    model = spectral_model("III")
    m = reflectance_matrix(model, 4.0, 2.5)
    np.testing.assert_allclose(m.sum(-1), transmission(model, 4.0, 2.5), rtol=1e-6)


def test_cameras_load_and_npl_is_similar_to_camspec_d5100():
    for cam in CAMERAS:
        s = camera_sensitivity(cam)
        assert s.shape == (3, 61) and np.all(s >= 0) and s.max() > 0.5
    a, b = camera_sensitivity("nikon_d5100"), camera_sensitivity("nikon_5100_npl")
    for ch in range(3):
        assert np.corrcoef(a[ch], b[ch])[0, 1] > 0.95


def test_iop_flags_mark_inferred_types():
    assert set(iop_flags("IB")["a"].values()) == {"inferred_interp_I_II"}
    assert iop_flags("5C")["b"][650.0] == "reconstructed_haltrin_fit"
    assert set(iop_flags("II")["b"].values()) == {"published"}


def test_errors_name_the_valid_choices():
    with pytest.raises(UnknownNameError, match="valid choices: I, IA, IB, II, III, 1C, 3C, 5C, 7C, 9C"):
        wideband("X", 1.0, 1.0)
    with pytest.raises(UnknownNameError, match="unknown camera 'canon'.*nikon_d90"):
        wideband("I", 1.0, 1.0, camera="canon")
    with pytest.raises(InvalidParameterError, match="depth_m must be >= 0"):
        wideband("I", -1.0, 1.0)
    with pytest.raises(InvalidParameterError, match="range_m must be >= 0"):
        wideband("I", 1.0, -0.1)
    with pytest.raises(InvalidParameterError, match="range_m must be finite"):
        wideband("I", 1.0, float("nan"))
