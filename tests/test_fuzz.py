"""The bounded, seeded fuzzing run (scripts/fuzz.py): every target that takes a user's bytes
or values holds its property for a fixed set of examples; and the harness itself catches a
reader that lets a stray exception out, or one that leaves a partial output behind."""

from __future__ import annotations

import subprocess
import sys

import pytest

from conftest import REPO, load_script

fuzz = load_script("fuzz")


@pytest.mark.slow
@pytest.mark.parametrize("target", sorted(fuzz.TARGETS))
def test_bounded_fuzzing_finds_nothing(target, tmp_path):
    outcome = fuzz.bounded([target], root=tmp_path)[target]
    assert outcome.failures == []
    assert outcome.examples >= fuzz.TARGETS[target].bounded_examples  # every example ran (shrinking adds none here)


def test_the_harness_reports_a_stray_exception(tmp_path, monkeypatch):
    import ruig.io

    real = ruig.io.read_photo

    def leaky(path):
        if path.read_bytes()[:1] == b"\x89":  # PNG signature: a reader bug on some inputs
            raise KeyError("IHDR")
        return real(path)

    monkeypatch.setattr(ruig.io, "read_photo", leaky)
    outcome = fuzz.bounded(["photo"], root=tmp_path)["photo"]
    assert len(outcome.failures) == 1 and outcome.failures[0].startswith("photo: KeyError: 'IHDR'")


def test_the_harness_reports_a_partial_output(tmp_path, monkeypatch):
    from ruig.cli import restore as restore_cli
    from ruig.errors import InputFileError

    def half_written(model, src, dst, cfg):
        dst.write_bytes(b"\x89PNG half")  # under the final name, then a failure
        raise InputFileError(src, "not a readable image")

    monkeypatch.setattr(restore_cli, "restore_photo", half_written)
    outcome = fuzz.bounded(["photo"], root=tmp_path)["photo"]
    assert len(outcome.failures) == 1 and "files left: ['out/upload" in outcome.failures[0]


def test_a_two_line_error_is_a_finding():
    with pytest.raises(fuzz.Finding, match="not one line"):
        fuzz.one_line(RuntimeError("a.png: bad\nTraceback"), "a.png")
    with pytest.raises(fuzz.Finding, match="does not name"):
        fuzz.one_line(RuntimeError("bad file"), "a.png")
    fuzz.one_line(RuntimeError("a.png: not a readable image"), "a.png")


def test_the_long_run_refuses_an_unknown_target():
    out = subprocess.run([sys.executable, str(REPO / "scripts" / "fuzz.py"), "--targets", "nope"],
                         capture_output=True, text=True)
    assert out.returncode != 0 and out.stderr.strip() == \
        f"fuzz: error: unknown target 'nope' (known: {', '.join(fuzz.TARGETS)})"


def test_found_by_fuzzing_weights_with_nan_are_refused(tmp_path):
    import torch

    from ruig.errors import RUIGError
    from ruig.lit.checkpoint import load_restorer, save_weights
    from ruig.nn.registry import Restorer, build_network

    spec = {"_target_": "ruig.nn.AffineRestorer", "width": 4, "work_size": 32}
    net = build_network(spec, "net")
    with torch.no_grad():
        next(iter(net.parameters())).view(-1)[0] = float("nan")
    save_weights(Restorer(net, spec), tmp_path / "nan.safetensors")
    with pytest.raises(RUIGError, match=r"nan.safetensors: weights hold NaN or infinite values \("):
        load_restorer(tmp_path / "nan.safetensors")


def test_found_by_fuzzing_an_unresolvable_setting_is_one_line(tmp_path):
    from conftest import run_cli

    out = run_cli("ruig-optics", "depth_m=${nope}", f"output_dir={tmp_path / 'o'}")
    assert out.returncode == 2 and out.stderr.strip() == "ruig-optics: error: setting depth_m: Interpolation key 'nope' not found"
    assert not (tmp_path / "o").exists()


def test_found_by_fuzzing_more_cases_stay_one_line(tmp_path):
    from ruig.data.sources import RGBDFolder
    from ruig.errors import RUIGError
    from ruig.optics.report import parse_water_types

    (tmp_path / "intrinsics.csv").write_bytes(b"\x89PNG\r\n")
    with pytest.raises(RUIGError, match=r"intrinsics.csv: not a text file"):
        RGBDFolder(tmp_path)
    with pytest.raises(RUIGError, match="unknown water type '0'"):
        parse_water_types(0)
