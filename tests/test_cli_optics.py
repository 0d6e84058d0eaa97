"""``ruig-optics`` as a user runs it: a real subprocess of the installed console script."""

from __future__ import annotations

import csv
import shutil
import subprocess
import sys

import pytest

from conftest import run_cli

EXE = shutil.which("ruig-optics") or str((__import__("pathlib").Path(sys.executable).parent / "ruig-optics"))


def run(*args, cwd):
    return subprocess.run([EXE, *args], cwd=cwd, capture_output=True, text=True, timeout=120)


@pytest.mark.slow
def test_writes_csv_and_png(tmp_path):
    out = tmp_path / "out"
    res = run("water_types=[I,III,9C]", "depth_m=5", "range_m=5", "plot=true", f"output_dir={out}", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "9C" in res.stdout and "beta_d" in res.stdout
    rows = list(csv.DictReader(open(out / "wideband.csv")))
    assert [r["water"] for r in rows] == ["I", "III", "9C"]
    assert float(rows[0]["beta_d_R"]) == pytest.approx(0.116, rel=0.02)
    png = (out / "figure3_beta_d.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no outputs/<date>/<time> left in the working folder
    assert sorted(p.name for p in out.iterdir()) == ["figure3_beta_d.png", "wideband.csv"]  # and no .hydra/ or log


@pytest.mark.parametrize("arg,message", [
    ("water_types=X", "unknown water type 'X'; valid choices"),
    ("camera=foo", "unknown camera 'foo'"),
    ("depth_m=-2", "depth_m must be >= 0"),
])
def test_bad_argument_one_line_error(tmp_path, arg, message):
    res = run_cli("ruig-optics", arg, f"output_dir={tmp_path}", cwd=tmp_path)
    assert res.returncode != 0
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in res.stderr
    assert not (tmp_path / "wideband.csv").exists()


@pytest.mark.slow
def test_misspelt_key_fails_at_composition(tmp_path):
    res = run("depht_m=5", f"output_dir={tmp_path}", cwd=tmp_path)
    assert res.returncode != 0 and "depht_m" in res.stderr


@pytest.mark.slow
def test_help_works(tmp_path):
    res = run("--help", cwd=tmp_path)
    assert res.returncode == 0 and "water_types" in res.stdout
