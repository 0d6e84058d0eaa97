"""The configs must be found after a plain (non-editable) wheel install."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "check_wheel_install.py"


@pytest.mark.slow
def test_wheel_install_finds_configs():
    res = subprocess.run([sys.executable, str(SCRIPT)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    report = json.loads(res.stdout.strip().splitlines()[-1])
    assert report["configs_found"] and "/site/ruig/" in report["package_dir"]
    assert report["kernels_load"]
    assert report["weights_found"]  # ruig/weights/restorer.safetensors and its model card


def test_every_config_group_is_packaged():
    # a new folder of YAML under conf/ must be listed, or the wheel silently lacks it
    import tomllib

    root = Path(__file__).resolve().parents[1]
    meta = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    groups = {f"ruig.conf.{p.relative_to(root / 'conf').as_posix().replace('/', '.')}"
              for p in (root / "conf").rglob("*") if p.is_dir() and any(p.glob("*.yaml"))}
    assert groups, "no config groups found"
    missing = sorted(g for g in groups if g not in meta["packages"] or "*.yaml" not in meta["package-data"].get(g, []))
    assert not missing, f"config groups not listed in pyproject.toml: {missing}"
