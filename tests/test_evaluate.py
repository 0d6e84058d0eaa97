"""``ruig-evaluate`` writes its report on a tiny configuration, deterministically."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import run_cli

EXE = str(Path(sys.executable).parent / "ruig-evaluate")


@pytest.mark.slow
def test_evaluate_tiny_report(tmp_path, smoke_ckpt, shared_dir):
    args = [EXE, f"ckpt_path={smoke_ckpt}", "synthetic.water_types=[I,9C]", "synthetic.depths_m=[3]",
            "synthetic.source_kwargs.n_test=1", "synthetic.source_kwargs.scene_height=96",
            "synthetic.source_kwargs.scene_width=128", "synthetic.crop_size=64",
            f"real.input={shared_dir / 'data' / 'real_underwater'}", "real.limit=2", "real.eval_size=128"]
    first = subprocess.run([*args, f"output_dir={tmp_path / 'a'}"], capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr[-2000:]
    report = (tmp_path / "a" / "report.md").read_text()
    assert "| I |" in report and "| 9C |" in report and "128x128 (bicubic)" in report and "UIQM[paper]" in report
    results = json.loads((tmp_path / "a" / "results.json").read_text())
    syn = results["synthetic"]
    assert set(syn) == {"I", "9C"} and {"input", "model", "oracle", "udcp"} <= set(syn["I"])
    assert syn["I"]["oracle"]["psnr"] > syn["I"]["input"]["psnr"]  # the oracle inversion restores
    assert len(results["real"]["images"]) == 2
    for png in ("synthetic_psnr_per_type.png", "synthetic_grid.png"):
        assert (tmp_path / "a" / png).stat().st_size > 1000
    second = subprocess.run([*args, f"output_dir={tmp_path / 'b'}"], capture_output=True, text=True, timeout=300)
    assert second.returncode == 0
    assert json.loads((tmp_path / "b" / "results.json").read_text())["synthetic"] == syn  # deterministic


def test_evaluate_bad_input(tmp_path):
    res = run_cli("ruig-evaluate", "synthetic.enabled=false", f"real.input={tmp_path / 'nope'}", f"output_dir={tmp_path}")
    assert res.returncode == 2 and "real.input must be a folder" in res.stderr.strip().splitlines()[-1]


@pytest.mark.slow
def test_evaluate_real_with_matlab_canny_and_a_bad_variant(tmp_path, shared_dir):
    base = [EXE, "synthetic.enabled=false", f"real.input={shared_dir / 'data' / 'real_underwater'}", "real.limit=1",
            "real.eval_size=128", "baselines=[]"]
    res = subprocess.run([*base, "real.canny=matlab", f"output_dir={tmp_path / 'm'}"], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    real = json.loads((tmp_path / "m" / "results.json").read_text())["real"]
    assert real["canny"] == "matlab" and "CCF[matlab, MATLAB Canny]" in real["mean"]["input"]
    assert "(MATLAB Canny)" in (tmp_path / "m" / "report.md").read_text()
    bad = run_cli("ruig-evaluate", *base[1:], "real.canny=sobel", f"output_dir={tmp_path / 'x'}")
    assert bad.returncode == 2 and "sobel" in bad.stderr.strip().splitlines()[-1]
    assert not (tmp_path / "x").exists()  # failed before writing anything


@pytest.mark.slow
def test_evaluate_reports_unreadable_photographs_and_missing_method_folders(tmp_path, shared_dir):
    import shutil

    photos = tmp_path / "photos"
    photos.mkdir()
    shutil.copy(shared_dir / "data" / "real_underwater" / "berman_shipwreck_input.jpg", photos / "good.jpg")
    (photos / "broken.jpg").write_bytes(b"not a jpeg")
    other = tmp_path / "other"
    other.mkdir()
    shutil.copy(photos / "good.jpg", other / "good.jpg")
    base = [EXE, "synthetic.enabled=false", f"real.input={photos}", "real.eval_size=96", "baselines=[]"]
    res = subprocess.run([*base, f"+real.methods.other={other}", f"output_dir={tmp_path / 'out'}"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 1, res.stderr[-2000:]
    assert "broken.jpg: not a readable image" in res.stderr.strip().splitlines()[-1]
    real = json.loads((tmp_path / "out" / "results.json").read_text())["real"]
    assert [r["file"] for r in real["images"]] == ["good.jpg"] and len(real["failed"]) == 1
    scores = real["images"][0]["methods"]
    # the other method's output (a copy of the input) is scored alike: equal up to the last bits
    # that vectorised float64 sums may change with the buffers' memory alignment
    assert scores["other"].keys() == scores["input"].keys()
    assert scores["other"] == {k: pytest.approx(v, rel=1e-9) for k, v in scores["input"].items()}
    missing = run_cli("ruig-evaluate", *base[1:], f"+real.methods.other={tmp_path / 'nowhere'}",
                      f"output_dir={tmp_path / 'x'}")
    assert missing.returncode == 2 and "real.methods.other must be a folder" in missing.stderr.strip().splitlines()[-1]


@pytest.mark.slow
def test_evaluate_scores_the_shipped_restorer_unless_told_none(tmp_path, shared_dir):
    # As ruig-restore: no ckpt_path means the shipped restorer; ckpt_path=none scores no model.
    base = [EXE, "synthetic.enabled=false", f"real.input={shared_dir / 'data' / 'real_underwater'}", "real.limit=1",
            "real.eval_size=96", "baselines=[gray_world]", "real.no_reference_metrics=false"]
    shipped = subprocess.run([*base, f"output_dir={tmp_path / 's'}"], capture_output=True, text=True, timeout=300)
    assert shipped.returncode == 0, shipped.stderr[-2000:]
    results = json.loads((tmp_path / "s" / "results.json").read_text())
    assert results["ckpt_path"].startswith("shipped restorer (") and results["ckpt_path"].endswith("restorer.safetensors)")
    assert "model" in results["real"]["mean"]
    assert "Model: `shipped restorer" in (tmp_path / "s" / "report.md").read_text()
    none = run_cli("ruig-evaluate", *base[1:], "ckpt_path=none", f"output_dir={tmp_path / 'n'}")
    assert none.returncode == 0, none.stderr[-2000:]
    results = json.loads((tmp_path / "n" / "results.json").read_text())
    assert results["ckpt_path"] is None and set(results["real"]["mean"]) == {"input", "gray_world"}
    assert "Model: none (ckpt_path=none)" in (tmp_path / "n" / "report.md").read_text()


def test_compare_real_pairs_leave_one_scene_out(tmp_path):
    # Two runs over three scenes; b is better than a on two scenes and worse on one.
    def results(psnr, de):
        scenes = {s: {"n": 1, "methods": {"input": {"PSNR": 10.0, "CIEDE2000": 30.0},
                                          "model": {"PSNR": p, "CIEDE2000": d}}}
                  for s, p, d in zip("xyz", psnr, de)}
        return {"real": {"mean": {"model": {"PSNR": sum(psnr) / 3, "CIEDE2000": sum(de) / 3}},
                         "scenes": {"per_scene": scenes}}}

    (tmp_path / "a.json").write_text(json.dumps(results([20.0, 20.0, 20.0], [10.0, 10.0, 10.0])))
    (tmp_path / "b.json").write_text(json.dumps(results([23.0, 21.0, 9.0], [8.0, 9.0, 16.0])))
    script = Path(__file__).resolve().parents[1] / "scripts" / "compare_real_pairs.py"
    res = subprocess.run([sys.executable, str(script), f"a={tmp_path / 'a.json'}", f"b={tmp_path / 'b.json'}"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    b = out["b"]
    assert b["worst_scene_vs_input"] == {"scene": "z", "psnr_gain_db": pytest.approx(-1.0)}
    # leaving out x: (21 + 9) / 2 = 15; y: 16; z: 22. CIEDE2000: 12.5, 12, 8.5
    assert b["loso_range"]["PSNR"] == [pytest.approx(15.0), pytest.approx(22.0)]
    assert b["loso_range"]["CIEDE2000"] == [pytest.approx(8.5), pytest.approx(12.5)]
    assert b["loso_wins_vs_first"] == {"PSNR": 1, "CIEDE2000": 1, "splits": 3}
    assert b["per_scene_mean"]["PSNR"] == pytest.approx(53 / 3) and "loso_wins_vs_first" not in out["a"]
    (tmp_path / "bad.json").write_text('{"real": {}}')
    bad = subprocess.run([sys.executable, str(script), f"a={tmp_path / 'bad.json'}"], capture_output=True, text=True,
                         timeout=60)
    assert bad.returncode == 1 and "bad.json: not a ruig-evaluate results.json" in bad.stderr.strip().splitlines()[-1]


def _png(path, arr):
    from PIL import Image

    Image.fromarray(arr).save(path)


def test_evaluate_matches_names_literally_refuses_odd_pairs_and_writes_strict_json(tmp_path):
    # x[12]_input.png has its own reference (the input, slightly changed); a stem used as a
    # glob pattern would match x1_reference.png (noise) instead. y's reference has another
    # size: refused, naming both. z is 8 px: too small to score natively, skipped alone.
    # A grey reference makes the chroma ratio undefined: null in strict JSON, not NaN.
    import numpy as np

    rng = np.random.default_rng(0)
    photos = tmp_path / "photos"
    photos.mkdir()
    x = rng.integers(40, 200, (40, 48, 3), dtype=np.uint8)
    _png(photos / "x[12]_input.png", x)
    _png(photos / "x[12]_reference.png", (x.astype(int) + rng.integers(-2, 3, x.shape)).astype(np.uint8))
    _png(photos / "x1_reference.png", rng.integers(0, 255, x.shape, dtype=np.uint8))
    _png(photos / "y_input.png", x)
    _png(photos / "y_reference.png", x[:, :40])
    _png(photos / "z_input.png", x[:8, :8])
    _png(photos / "g_input.png", x)
    _png(photos / "g_reference.png", np.full_like(x, 128))
    out = tmp_path / "out"
    res = run_cli("ruig-evaluate", "ckpt_path=none", "synthetic.enabled=false", f"real.input={photos}",
                  "real.eval_size=null", "baselines=[]", "real.no_reference_metrics=false", f"output_dir={out}")
    assert res.returncode == 1, res.stderr[-2000:]
    text = (out / "results.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    real = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))["real"]
    scores = {r["file"]: r["methods"]["input"] for r in real["images"]}
    assert sorted(scores) == ["g_input.png", "x[12]_input.png"]
    assert scores["x[12]_input.png"]["PSNR"] > 40  # its own reference, not x1_reference.png (about 10 dB)
    assert scores["g_input.png"]["chroma_vs_reference"] is None and "`null` in results.json" in (out / "report.md").read_text()
    failed = " ".join(real["failed"])
    assert "y_reference.png: the reference is 40x40 but its photograph y_input.png is 48x40" in failed
    assert "z_input.png: 8x8 is too small to score natively" in failed


@pytest.mark.parametrize("arg,message", [("real.eval_size=0", "real.eval_size must be null (native) or an integer >= 16"),
                                         ("real.eval_size=-5", "real.eval_size must be null (native) or an integer >= 16"),
                                         ("real.limit=-5", "real.limit must be null (all) or an integer >= 1")])
def test_evaluate_bad_real_settings_one_line(tmp_path, arg, message):
    (tmp_path / "p").mkdir()
    res = run_cli("ruig-evaluate", "ckpt_path=none", "synthetic.enabled=false", f"real.input={tmp_path / 'p'}", arg,
                  f"output_dir={tmp_path / 'out'}")
    assert res.returncode == 2 and message in res.stderr.strip().splitlines()[-1] and "Traceback" not in res.stderr


def test_reference_of_replaces_the_last_input_in_the_stem_literally(tmp_path):
    from ruig.evaluate import reference_of

    for name in ("a_input.png", "a_reference.jpg", "x[1]_input_2.png", "x[1]_reference_2.png", "x1_reference_2.png",
                 "b_input.png", "b_reference.txt", "c.png"):
        (tmp_path / name).write_bytes(b"")
    assert reference_of(tmp_path / "a_input.png") == tmp_path / "a_reference.jpg"  # any photo suffix
    assert reference_of(tmp_path / "x[1]_input_2.png") == tmp_path / "x[1]_reference_2.png"  # not a pattern
    assert reference_of(tmp_path / "b_input.png") is None  # a .txt is no photograph
    assert reference_of(tmp_path / "c.png") is None  # no _input in the name
