"""A missing or empty required value is a one-line error naming the key, for every CLI."""

from __future__ import annotations

import pytest

from conftest import run_cli


@pytest.mark.parametrize("prog,args,key,what", [
    ("ruig-restore", ["output=out"], "input", "missing required value"),
    ("ruig-restore", ["input=in"], "output", "missing required value"),
    ("ruig-restore", ["input=in", "output="], "output", "empty value"),
    ("ruig-restore", ["input=", "output=out"], "input", "empty value"),
    ("ruig-export", ["output=a.onnx"], "ckpt_path", "missing required value"),
    ("ruig-export", ["ckpt_path=a.ckpt"], "output", "missing required value"),
    ("ruig-export", ["ckpt_path=", "output=a.onnx"], "ckpt_path", "empty value"),
    ("ruig-optics", ["output_dir="], "output_dir", "empty value"),
    ("ruig-generate", ["output_dir="], "output_dir", "empty value"),
    ("ruig-evaluate", ["output_dir="], "output_dir", "empty value"),
])
def test_missing_or_empty_required_value(tmp_path, prog, args, key, what):
    res = run_cli(prog, *args, cwd=tmp_path)  # in-process: the check runs before anything is read
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1, res.stderr[-1500:]
    assert lines[0] == f"{prog}: error: {what} for {key}: pass {key}=..."
    # Nothing written, but Hydra's own run folder for the apps whose default output is it.
    assert [p.name for p in tmp_path.iterdir()] in ([], ["outputs"])
    assert not [p for p in tmp_path.rglob("*") if p.is_file() and ".hydra" not in p.parts and p.suffix != ".log"]
