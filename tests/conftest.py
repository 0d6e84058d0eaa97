"""Shared fixtures: paths to the third-party data beside the repository (never copied in)."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    if not SHARED.is_dir():
        pytest.fail(f"the shared data folder {SHARED} is missing (CI has it beside the clone)")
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
