"""The flicker measures of scripts/video_stability.py: what a constant gain does to each."""

import numpy as np
import pytest


@pytest.fixture(scope="module")
def measures():
    from conftest import load_script

    return load_script("video_stability")


def test_a_constant_gain_doubles_flicker_but_not_relative_flicker(measures):
    rng = np.random.default_rng(0)
    # a dark clip whose mean colour wanders: 20 frames around levels 30-40
    clip = [np.clip(30 + 10 * rng.random() + rng.integers(0, 5, (8, 8, 3)), 0, 255).astype(np.uint8) for _ in range(20)]
    brighter = [(f.astype(np.float64) * 2).astype(np.uint8) for f in clip]  # exact: levels under 128
    means = np.array([f.reshape(-1, 3).mean(0) for f in clip])
    assert measures.flicker(clip) == pytest.approx(np.abs(np.diff(means, axis=0)).mean())
    assert measures.flicker(brighter) == pytest.approx(2 * measures.flicker(clip))
    assert measures.relative_flicker(brighter) == pytest.approx(measures.relative_flicker(clip))
    # a still clip has none of either
    still = [clip[0]] * 5
    assert measures.flicker(still) == 0 and measures.relative_flicker(still) == 0
