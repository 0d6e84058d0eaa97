"""Shared fixtures: paths to the third-party data beside the repository (never copied in)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: The third-party data (photographs, RGB-D frames, metric references) that some tests use:
#: never copied into the repository. One setting: RUIG_SHARED, default ../shared.
SHARED = Path(os.environ.get("RUIG_SHARED", REPO.parent / "shared"))


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The shared data folder; outside CI a test that needs it is skipped when it is
    missing, under CI (CI=true) that is an error, so that CI never skips silently."""
    if not (SHARED / "data").is_dir():
        message = (f"third-party test data not found at {SHARED} (set RUIG_SHARED to the folder holding "
                   "data/ and metrics/)")
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(message)
        pytest.skip(message)
    return SHARED


@pytest.fixture(scope="session")
def smoke_ckpt(tmp_path_factory) -> Path:
    """A real checkpoint of the smoke experiment (trained once per test process)."""
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    from ruig.lit.train import train

    out = tmp_path_factory.mktemp("smoke_run")
    GlobalHydra.instance().clear()
    with initialize_config_module(config_module="ruig.conf", version_base="1.3"):
        cfg = compose("train", overrides=[f"paths.output_dir={out}", "experiment=smoke", "train_steps=2",
                                          "callbacks.progress_bar=null", "logger=none"])
    train(cfg)
    return out / "checkpoints" / "last.ckpt"
