"""``ruig-generate`` writes, resumes without redoing work, and survives a corrupt source."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from conftest import run_cli

EXE = str(Path(sys.executable).parent / "ruig-generate")


@pytest.mark.slow
def test_generate_resume_and_corrupt_source(tmp_path):
    src = tmp_path / "pairs"
    src.mkdir()
    for stem in ("a", "b", "c"):
        Image.fromarray(np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)).save(src / f"{stem}_rgb.png")
        Image.fromarray(np.full((48, 64), 1500, np.uint16)).save(src / f"{stem}_depth_mm.png")
    (src / "b_rgb.png").write_bytes(b"\x89PNG\r\n\x1a\n broken")
    out = tmp_path / "out"
    args = [EXE, "source=folder", f"source_path={src}", "limit=null", "water_types=[I,3C]", "depths_m=[2,8]",
            "num_workers=2", f"output_dir={out}"]
    first = subprocess.run(args, capture_output=True, text=True, timeout=180, cwd=tmp_path)
    assert first.returncode == 1, first.stderr
    assert not (tmp_path / "outputs").exists() and not (out / ".hydra").exists()  # Hydra leaves nothing
    assert "b_rgb.png: not a readable image" in first.stderr and "1 source(s) failed" in first.stderr
    rows = [json.loads(line) for line in (out / "manifest.jsonl").read_text().splitlines()]
    assert len(rows) == 2 * 2 * 2 and {r["water"] for r in rows} == {"I", "3C"}
    files = sorted((out / "underwater").rglob("*.png"))
    assert len(files) == 8 and not list(out.rglob("*.tmp"))
    img = np.asarray(Image.open(out / rows[0]["file"]))
    assert img.shape == (48, 64, 3)
    stamps = {f: f.stat().st_mtime_ns for f in files}
    (files[0]).unlink()  # one output lost: only it is redone
    second = subprocess.run(args, capture_output=True, text=True, timeout=180)
    assert "(1 rendered now, 7 already there)" in second.stdout
    assert all(f.stat().st_mtime_ns == stamps[f] for f in files[1:])


def _pairs(src, stems, hw=(48, 64)):
    src.mkdir(exist_ok=True)
    for stem in stems:
        Image.fromarray(np.random.default_rng(0).integers(0, 255, (*hw, 3), dtype=np.uint8)).save(src / f"{stem}_rgb.png")
        Image.fromarray(np.full(hw, 1500, np.uint16)).save(src / f"{stem}_depth_mm.png")


def _manifest(out):
    return [json.loads(line) for line in (out / "manifest.jsonl").read_text().splitlines()]


@pytest.mark.slow
def test_rerun_with_other_settings_renders_anew_and_the_manifest_describes_the_disk(tmp_path):
    src, out = tmp_path / "pairs", tmp_path / "out"
    _pairs(src, ["a", "b"])
    base = [EXE, "source=folder", f"source_path={src}", "limit=null", "depths_m=[2]", "num_workers=1",
            f"output_dir={out}"]
    assert subprocess.run([*base, "water_types=[I,3C]"], capture_output=True, timeout=180).returncode == 0
    files = sorted((out / "underwater").rglob("*.png"))
    before = {f: f.read_bytes() for f in files}
    # another k_veil: every image is rendered anew (a stronger veil: other pixels), and listed so
    res = subprocess.run([*base, "water_types=[I,3C]", "k_veil=2.0"], capture_output=True, text=True, timeout=180)
    assert res.returncode == 0 and "(4 rendered now, 0 already there)" in res.stdout, res.stdout
    assert all(f.read_bytes() != before[f] for f in files)
    assert {r["k_veil"] for r in _manifest(out)} == {2.0}
    # fewer water types: the 3C files stay on disk, so their rows stay in the manifest
    res = subprocess.run([*base, "water_types=[I]", "k_veil=2.0"], capture_output=True, text=True, timeout=180)
    assert "(0 rendered now, 2 already there)" in res.stdout, res.stdout
    rows = _manifest(out)
    assert sorted(r["file"] for r in rows) == sorted(str(f.relative_to(out)) for f in files)
    # a file outside this run's grid that was deleted is no longer listed
    (out / next(r["file"] for r in rows if r["water"] == "3C")).unlink()
    subprocess.run([*base, "water_types=[I]", "k_veil=2.0"], capture_output=True, timeout=180)
    assert len(_manifest(out)) == 3 and not (out / ".manifest.partial.jsonl").exists()


def test_a_lamp_at_the_camera_keeps_the_reds_that_daylight_at_depth_loses(tmp_path):
    # a grey wall at 1.5 m, 8 m down in green coastal water: daylight leaves little red, a lamp
    # at the camera (its light crosses 3 m of water, none from above) brings it back
    src, out = tmp_path / "pairs", tmp_path / "out"
    _pairs(src, ["a"])
    base = [EXE, "source=folder", f"source_path={src}", "limit=null", "depths_m=[8]", "water_types=[3C]",
            "num_workers=1"]
    runs = {}
    for name, extra in (("day", []), ("lamp", ["lamp_share=0.8"])):
        res = subprocess.run([*base, f"output_dir={out / name}", *extra], capture_output=True, text=True, timeout=180)
        assert res.returncode == 0, res.stderr
        rows = _manifest(out / name)
        assert len(rows) == 1 and rows[0].get("lamp_share") == (0.8 if extra else None)
        img = np.asarray(Image.open(out / name / rows[0]["file"])).astype(float)
        runs[name] = img.mean(axis=(0, 1))
    red_green = {k: v[0] / v[1] for k, v in runs.items()}
    # (sRGB levels of a noise image whose red and green means are equal)
    assert red_green["day"] < 0.75 and red_green["lamp"] > 0.9, red_green


#: ruig-generate as its entry point runs it, in a process that sends itself SIGINT (what Ctrl-C
#: sends) as soon as the journal holds its first frame: the interrupt lands mid-run on any
#: machine, where a test polling the journal from outside could be too late on a fast one.
#: A process started in the background inherits SIGINT ignored (and Python then installs no
#: KeyboardInterrupt handler), so the wrapper restores the handler a terminal's process has.
_INTERRUPT_AFTER_FIRST_FRAME = (
    "import os, signal, sys\n"
    "signal.signal(signal.SIGINT, signal.default_int_handler)\n"  # as in a terminal, even if started in the background
    "import ruig.cli.generate as g\n"
    "add = g._Journal.add\n"
    "def add_then_interrupt(self, rows):\n"
    "    add(self, rows)\n"
    "    os.kill(os.getpid(), signal.SIGINT)\n"
    "g._Journal.add = add_then_interrupt\n"
    "sys.argv = ['ruig-generate', *sys.argv[1:]]\n"
    "g.main()\n")


@pytest.mark.slow
def test_ctrl_c_writes_the_manifest_of_the_frames_done_and_the_rerun_goes_on(tmp_path):
    src, out = tmp_path / "pairs", tmp_path / "out"
    _pairs(src, [f"f{i:02d}" for i in range(6)])
    args = ["source=folder", f"source_path={src}", "limit=null", "water_types=[I,3C,9C]", "depths_m=[1,5,10]",
            "num_workers=1", f"output_dir={out}"]
    res = subprocess.run([sys.executable, "-c", _INTERRUPT_AFTER_FIRST_FRAME, *args], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 130, res.stderr[-2000:]
    assert "interrupted:" in res.stderr.strip().splitlines()[-1] and "Traceback" not in res.stderr
    rows = _manifest(out)
    assert len(rows) == 9 and all((out / r["file"]).is_file() for r in rows)  # the first frame's 3 x 3 images
    assert not (out / ".manifest.partial.jsonl").exists()
    res = subprocess.run([EXE, *args], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0 and "(45 rendered now, 9 already there)" in res.stdout, res.stdout
    assert len(_manifest(out)) == 54


@pytest.mark.parametrize("arg,message", [("depths_m=[abc]", "depths_m must be numbers (metres), got 'abc'"),
                                         ("limit=-5", "limit must be null (all) or an integer >= 1, got -5"),
                                         ("k_veil=-1", "k_veil must be >= 0 (a factor), got -1.0"),
                                         ("noise_read=-0.1", "noise_read must be >= 0 (linear units), got -0.1"),
                                         ("lamp_share=1.5", "lamp_share must be a number in [0, 1] (the lamp's "
                                                            "share of the light), got 1.5")])
def test_bad_settings_are_one_line_and_write_nothing(tmp_path, arg, message):
    out = tmp_path / "out"
    res = run_cli("ruig-generate", arg, f"output_dir={out}", cwd=tmp_path)
    assert res.returncode == 2 and res.stderr.strip().splitlines()[-1] == f"ruig-generate: error: {message}"
    assert not (out / "manifest.jsonl").exists() and not (out / "underwater").exists()
