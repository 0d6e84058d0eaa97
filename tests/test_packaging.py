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
    assert report["configs_missing"] == []  # every config group ships (setup.py finds them)
    assert report["kernels_load"]
    assert report["weights_found"]  # ruig/weights/restorer.safetensors and its model card

