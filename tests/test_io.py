"""Atomic output files: exclusive temporaries, no link followed, nothing left behind."""

from __future__ import annotations

import errno
import os
import re
import stat
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from ruig.errors import OutputFileError
from ruig.io import atomic_output, write_photo, write_text_atomic


def test_a_planted_link_at_the_temporary_name_is_never_written_through(tmp_path):
    # The name an attacker would predict (the writer's pid) and a few others: links to a
    # victim file outside the output folder. The victim must keep its bytes.
    victim = tmp_path / "victim"
    victim.write_bytes(b"precious")
    out = tmp_path / "out"
    out.mkdir()
    for name in (f".a.png.{os.getpid()}.tmp", f".a.png.{os.getpid()}.x.tmp", ".a.png.tmp"):
        (out / name).symlink_to(victim)
    write_photo(out / "a.png", np.full((4, 5, 3), 0.5))
    assert victim.read_bytes() == b"precious"
    assert (out / "a.png").is_file() and not (out / "a.png").is_symlink()
    with atomic_output(out / "b.txt") as tmp:
        st = os.lstat(tmp)
        assert stat.S_ISREG(st.st_mode) and st.st_size == 0  # a new regular file, created here
        assert not tmp.name.startswith(".b.txt.tmp")


def test_the_output_gets_the_permissions_of_a_plain_open(tmp_path):
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    write_text_atomic(tmp_path / "atomic.txt", "x")
    assert stat.S_IMODE(os.stat(tmp_path / "atomic.txt").st_mode) == stat.S_IMODE(os.stat(plain).st_mode)


def test_a_failed_block_leaves_neither_file_nor_temporary_and_keeps_the_old_file(tmp_path):
    target = tmp_path / "r.json"
    target.write_text("old")
    with pytest.raises(ZeroDivisionError):
        with atomic_output(target) as tmp:
            tmp.write_text("half")
            1 / 0
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]


def test_a_failure_to_remove_the_temporary_does_not_hide_the_first_error(tmp_path):
    # The block fails, then its temporary cannot be removed either (here: it became a
    # folder with a file in it): the caller sees the block's error.
    with pytest.raises(KeyError, match="first"):
        with atomic_output(tmp_path / "x.txt") as tmp:
            tmp.unlink()
            tmp.mkdir()
            (tmp / "f").write_text("y")
            raise KeyError("first")


def test_temporaries_of_a_killed_writer_are_removed_on_the_next_write(tmp_path):
    # A writer killed mid-write leaves its temporary; the next write of the same file removes
    # it, and keeps those of a writer still running (this process) and of other files.
    proc = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead = int(proc.stdout)
    stale = tmp_path / f".a.png.{dead}.k3j2.tmp"
    stale.write_bytes(b"half")
    live = tmp_path / f".a.png.{os.getpid()}.zz.tmp"
    live.write_bytes(b"mine")
    other = tmp_path / f".b.png.{dead}.k3j2.tmp"
    other.write_bytes(b"other")
    write_photo(tmp_path / "a.png", np.zeros((2, 2, 3)))
    assert not stale.exists() and live.exists() and other.exists()
    # a video's temporary keeps the final suffix (FFmpeg picks the container from it)
    stale_video = tmp_path / f".v.mp4.{dead}.k3j2.tmp.mp4"
    stale_video.write_bytes(b"half")
    with atomic_output(tmp_path / "v.mp4", keep_suffix=True) as tmp:
        assert tmp.name.endswith(".tmp.mp4")
        tmp.write_bytes(b"whole")
    assert not stale_video.exists() and (tmp_path / "v.mp4").read_bytes() == b"whole"


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EROFS])
def test_a_full_or_read_only_filesystem_is_one_error_naming_the_file(tmp_path, monkeypatch, code):
    target = tmp_path / "a.png"
    target.write_bytes(b"old")

    def refuse(*args, **kwargs):
        raise OSError(code, os.strerror(code))

    monkeypatch.setattr(os, "replace", refuse)
    with pytest.raises(OutputFileError, match=re.escape(f"{target}: cannot write ({os.strerror(code)})")):
        write_photo(target, np.zeros((2, 2, 3)))
    assert target.read_bytes() == b"old" and sorted(p.name for p in tmp_path.iterdir()) == ["a.png"]


def _refusing(code: int) -> str:
    """Python code that makes every rename into place fail with ``code`` (a full or read-only
    filesystem, as the tools meet it), then runs a command-line program's main()."""
    return (f"import errno, os, sys\ndef refuse(*a, **k): raise OSError({code}, os.strerror({code}))\n"
            "os.replace = refuse\nimport importlib\nmod, sys.argv = importlib.import_module(sys.argv[1]), sys.argv[1:]\n"
            "mod.main()\n")


def _full_disk_case(tmp_path, smoke_ckpt, tool) -> tuple:
    src = tmp_path / "in"
    src.mkdir()
    rgb = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    Image.fromarray(rgb).save(src / "a_rgb.png")
    Image.fromarray(np.full((48, 64), 1500, np.uint16)).save(src / "a_depth_mm.png")
    out = tmp_path / "out"
    if tool == "restore":
        return out, [f"input={src / 'a_rgb.png'}", f"output={out}", f"ckpt_path={smoke_ckpt}"]
    if tool == "evaluate":
        return out, ["ckpt_path=none", "synthetic.enabled=false", f"real.input={src}", "baselines=[]",
                     "real.no_reference_metrics=false", f"output_dir={out}"]
    return out, ["source=folder", f"source_path={src}", "water_types=[I]", "depths_m=[2]", "num_workers=1",
                 f"output_dir={out}", "hydra.run.dir=" + str(tmp_path / "hydra")]


def _check_full_disk(res, out):
    last = res.stderr.strip().splitlines()[-1]
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr[-1500:]
    assert f"cannot write ({os.strerror(errno.ENOSPC)})" in last and str(out) in last
    # nothing half-written left (ruig-generate's journal of finished frames is its resume record)
    assert not [p for p in out.rglob("*") if p.is_file() and p.name != ".manifest.partial.jsonl"]


@pytest.mark.slow
def test_generate_on_a_full_disk_stops_with_one_line(tmp_path):
    # a real process (its worker pool is forked): every rename into place fails
    out, args = _full_disk_case(tmp_path, None, "generate")
    res = subprocess.run([sys.executable, "-c", _refusing(errno.ENOSPC), "ruig.cli.generate", *args],
                         capture_output=True, text=True, timeout=180, cwd=tmp_path)
    _check_full_disk(res, out)


@pytest.mark.parametrize("tool", ["restore", "evaluate"])
def test_tools_on_a_full_disk_stop_with_one_line(tmp_path, smoke_ckpt, tool, monkeypatch):
    from conftest import run_cli

    out, args = _full_disk_case(tmp_path, smoke_ckpt, tool)

    def refuse(*a, **k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "replace", refuse)
    res = run_cli(f"ruig-{tool}", *args, cwd=tmp_path)
    monkeypatch.undo()
    _check_full_disk(res, out)


def test_file_errors_survive_pickling_across_worker_processes():
    import pickle

    from ruig.errors import InputFileError

    for cls in (InputFileError, OutputFileError):
        err = pickle.loads(pickle.dumps(cls("/x/a.png", "cannot write (No space left on device)")))
        assert type(err) is cls and err.path == "/x/a.png" and str(err) == "/x/a.png: cannot write (No space left on device)"
