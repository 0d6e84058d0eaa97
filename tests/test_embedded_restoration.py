"""scripts/embedded_restoration.py: the embedded Motorcycle scene rendered and restored against
its clean version (the model card's picture with ground truth)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from conftest import load_script

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "embedded_restoration.py"


def test_parse_waters_and_a_bad_item():
    er = load_script("embedded_restoration")
    assert er.parse_waters("II:5, 3C:7.5") == [("II", 5.0), ("3C", 7.5)]
    with pytest.raises(ValueError, match="'XX:5' is not TYPE:DEPTH_M"):
        er.parse_waters("II:5,XX:5")


def test_rendered_scene_loses_its_red_and_the_figure_scores_it(tmp_path):
    er = load_script("embedded_restoration")
    clean, x = er.rendered("II", 5.0)
    assert clean.shape == x.shape and clean.shape[1] == 3
    # the water takes the red away: red over blue falls well below the clean scene's
    ratio, clean_ratio = (float(v[:, 0].mean() / v[:, 2].mean()) for v in (x, clean))
    assert ratio < 0.75 * clean_ratio, (ratio, clean_ratio)
    out = subprocess.run([sys.executable, str(SCRIPT), str(tmp_path / "f.png"), "--waters", "II:5", "--height", "40"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-800:]
    rep = json.loads(out.stdout)
    row = rep["waters"]["II:5"]
    assert set(row) == {"clean", "rendered", "shipped", "gray world"}
    assert row["shipped"]["PSNR"] > row["rendered"]["PSNR"]  # the restorer improves on the render
    assert 0 <= row["clean"]["red_subject"]["hue_deg"] <= 45  # the tank is red
    img = np.asarray(Image.open(tmp_path / "f.png"))
    assert img.shape[0] == 40 and img.shape[2] == 3


def test_bad_height_is_a_usage_error(tmp_path):
    out = subprocess.run([sys.executable, str(SCRIPT), str(tmp_path / "f.png"), "--height", "4"],
                         capture_output=True, text=True)
    assert out.returncode == 2 and "--height must be 16-2048" in out.stderr
    assert not (tmp_path / "f.png").exists()
