"""``ruig-generate`` writes, resumes without redoing work, and survives a corrupt source."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from PIL import Image

EXE = str(Path(sys.executable).parent / "ruig-generate")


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
    assert not (tmp_path / "outputs").exists()  # the run's .hydra/ and log are in output_dir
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
