"""Shared fixtures: paths to the third-party data beside the repository (never copied in)."""

from __future__ import annotations

import os
import subprocess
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


def run_cli(prog: str, *args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """``prog args`` run as its Hydra app runs it, but in this process: the config composed
    from the same files and overrides, then the program's own ``run(cfg)``, with its exit
    status and its stdout and stderr. It saves the few seconds that a new Python process
    spends on imports, for the many error cases; every program keeps real subprocess tests
    (a misspelt key, which fails in Hydra's composition, among them)."""
    import contextlib
    import importlib
    import io

    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    name = prog.removeprefix("ruig-")
    module = importlib.import_module(f"ruig.cli.{name}")  # registers the program's schema
    GlobalHydra.instance().clear()
    with initialize_config_module(config_module="ruig.conf", version_base="1.3"):
        cfg = compose(name, overrides=list(args))
    out, err, code = io.StringIO(), io.StringIO(), 0
    with contextlib.chdir(cwd or Path.cwd()), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            module.run(cfg)
        except SystemExit as stop:
            code = stop.code if isinstance(stop.code, int) else 1
    return subprocess.CompletedProcess([prog, *args], code, out.getvalue(), err.getvalue())


def load_script(name: str):
    """The module of ``scripts/<name>.py``, imported from its file (the scripts are no package)."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "scripts" / f"{name}.py"
    import sys

    spec = importlib.util.spec_from_file_location(f"ruig_script_{name}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module
