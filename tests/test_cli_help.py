"""Every console script answers --help (Hydra apps) and exits 0."""

import subprocess
import sys
from pathlib import Path

import pytest


SLOW = pytest.mark.slow  # a new Python process each: one stays in make test-fast


@pytest.mark.parametrize("script,needle", [("ruig-restore", "ckpt_path"),
                                           *(pytest.param(*case, marks=SLOW) for case in (
                                               ("ruig-train", "experiment"), ("ruig-evaluate", "synthetic"),
                                               ("ruig-generate", "depths_m"), ("ruig-optics", "water_types"),
                                               ("ruig-export", "opset"), ("ruig-app", "max_upload_mb")))])
def test_help(script, needle):
    res = subprocess.run([str(Path(sys.executable).parent / script), "--help"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and needle in res.stdout
