"""Lookup tables against the direct integral at random off-grid points."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ruig.optics import WATER_TYPES, backscatter, batch_optics, spectral_model, transmission
from ruig.optics.lut import get_lut
from ruig.optics.wideband import reflectance_matrix
from ruig.optics.lut import backscatter_at, interp_range, transmission_at


@pytest.mark.slow
@pytest.mark.parametrize("water", WATER_TYPES)
def test_lut_matches_direct_integral_off_grid(water):
    rng = np.random.default_rng(WATER_TYPES.index(water))
    n = 600
    depth = rng.uniform(0, 30, n)
    far = min(40.0, 10.0 / spectral_model(water).c.min())  # where T is still above ~1e-6
    rng_m = np.concatenate([rng.uniform(0, 0.3, n // 4), rng.uniform(0, far, n // 2), rng.uniform(0, 40, n // 4)])
    optics = batch_optics([water] * n, ["nikon_d90"] * n, torch.tensor(depth), with_mallett=True, dtype=torch.float64)
    r = torch.tensor(rng_m).reshape(n, 1, 1)
    t = transmission_at(optics, r).reshape(n, 3).numpy()
    b = backscatter_at(optics, r).reshape(n, 3).numpy()
    m = interp_range(optics.reflectance.flatten(1, 2), r, optics.range_step_m).reshape(n, 3, 3).numpy()
    model = spectral_model(water)
    t_ref, b_ref, m_ref = transmission(model, depth, rng_m), backscatter(model, depth, rng_m), reflectance_matrix(model, depth, rng_m)
    # Relative error target 0.1 %, where the value is above 1e-6 of white.
    for got, ref in ((t, t_ref), (b, b_ref), (m, m_ref)):
        mask = ref > 1e-6
        assert mask.mean() > 0.2  # the check covers many points
        assert np.max(np.abs(got[mask] / ref[mask] - 1)) < 1e-3
    # Everything else is tiny in absolute terms too.
    assert np.max(np.abs(t - t_ref)) < 1e-6 + 1e-3 * t_ref.max()


def test_lut_grid_covers_required_span():
    for water in WATER_TYPES:
        lut = get_lut(water)
        assert lut.range_max_m >= 20.0
        assert lut.depth_max_m == pytest.approx(30.0)


def test_beyond_table_takes_the_limit():
    optics = batch_optics(["9C"], ["nikon_d90"], torch.tensor([5.0]), dtype=torch.float64)
    r = torch.full((1, 1, 1), 1e4, dtype=torch.float64)
    np.testing.assert_allclose(backscatter_at(optics, r).flatten(), optics.b_inf.flatten(), rtol=1e-9)
    assert float(transmission_at(optics, r).max()) < 1e-12


def test_mixed_batch_uses_each_samples_tables():
    depth = torch.tensor([2.0, 7.5, 20.0], dtype=torch.float64)
    waters = ["I", "3C", "9C"]
    optics = batch_optics(waters, ["nikon_d90", "canon_5d_mark_ii", "nikon_5100_npl"], depth, dtype=torch.float64)
    r = torch.full((3, 1, 1), 1.7, dtype=torch.float64)
    t = transmission_at(optics, r).reshape(3, 3).numpy()
    for i, (w, cam) in enumerate(zip(waters, ["nikon_d90", "canon_5d_mark_ii", "nikon_5100_npl"])):
        np.testing.assert_allclose(t[i], transmission(spectral_model(w, cam), float(depth[i]), 1.7), rtol=1e-3)
