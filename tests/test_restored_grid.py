"""scripts/restored_grid.py: rows, columns, references found beside inputs, their scores, and
one-line errors that leave the photographs alone."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from conftest import load_script
from ruig.errors import InputFileError

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "restored_grid.py"


def _photos(folder: Path) -> Path:
    folder.mkdir()
    rng = np.random.default_rng(0)
    ref = rng.integers(0, 255, (40, 60, 3), dtype=np.uint8)
    Image.fromarray(ref).save(folder / "a_input.png")
    Image.fromarray(ref).save(folder / "a_reference.png")  # the input is its own reference
    Image.fromarray(rng.integers(0, 255, (30, 30, 3), dtype=np.uint8)).save(folder / "b.jpg")
    return folder


def test_references_are_found_beside_inputs_and_left_out_as_rows(tmp_path):
    rg = load_script("restored_grid")
    folder = _photos(tmp_path / "p")
    assert rg.photos_of([folder]) == [folder / "a_input.png", folder / "b.jpg"]
    with pytest.raises(InputFileError, match="no such photograph or folder"):
        rg.photos_of([tmp_path / "missing"])
    with pytest.raises(InputFileError, match="holds no photographs"):
        (tmp_path / "empty").mkdir()
        rg.photos_of([tmp_path / "empty"])


def test_a_row_holds_input_methods_and_reference_scaled_to_the_height(tmp_path):
    rg = load_script("restored_grid")
    folder = _photos(tmp_path / "p")
    methods = {"same": lambda x: x, "dark": lambda x: 0.5 * x}
    strip = rg.row(folder / "a_input.png", methods, 20)
    assert strip.shape == (3, 20, 4 * 30)  # input | same | dark | reference, 30 px wide each
    # below each tile's caption band, "same" is the input and "dark" half of it
    tiles = strip[:, 12:].split(30, dim=2)
    torch.testing.assert_close(tiles[1], tiles[0])
    torch.testing.assert_close(tiles[2], 0.5 * tiles[0], atol=1 / 255, rtol=0)
    torch.testing.assert_close(tiles[3], tiles[0])
    assert rg.row(folder / "b.jpg", methods, 20).shape == (3, 20, 3 * 20)  # no reference: no last tile


def test_the_script_writes_the_grid_and_refuses_to_overwrite_a_photograph(tmp_path):
    folder = _photos(tmp_path / "p")
    out = tmp_path / "grid.png"
    res = subprocess.run([sys.executable, str(SCRIPT), str(out), str(folder), "--height", "32"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-1500:]
    grid = Image.open(out)
    # two rows of 32 px; the widest: input | shipped | gray world | reference, 48 px each
    assert grid.size == (4 * 48, 2 * 32)
    before = (folder / "b.jpg").read_bytes()
    res = subprocess.run([sys.executable, str(SCRIPT), str(folder / "b.jpg"), str(folder)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode != 0 and "b.jpg: is one of the photographs" in res.stderr.strip().splitlines()[-1]
    assert (folder / "b.jpg").read_bytes() == before
    res = subprocess.run([sys.executable, str(SCRIPT), str(out), str(folder), "--height", "4"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode != 0 and "--height must be 16-2048 pixels, got 4" in res.stderr.strip().splitlines()[-1]
