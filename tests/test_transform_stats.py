"""The transform statistics of scripts/transform_stats.py: known matrices and exact fits."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "transform_stats.py"


@pytest.fixture(scope="module")
def stats():
    from conftest import load_script

    return load_script("transform_stats")


def test_mixing_of_the_identity_a_gain_per_channel_and_a_desaturation(stats):
    eye = torch.eye(3)[None]
    assert stats.mixing(eye) == pytest.approx((0.0, 1.0))
    assert stats.mixing(2.5 * eye) == pytest.approx((0.0, 1.0))  # a grey gain changes neither
    # (1 - s) I + s/3 (all ones) keeps grey and scales colour differences by 1 - s
    s = 0.6
    desat = ((1 - s) * torch.eye(3) + s / 3 * torch.ones(3, 3))[None]
    cross, ratio = stats.mixing(desat)
    assert ratio == pytest.approx(1 - s)
    assert cross == pytest.approx(6 * s / 3 / (3 * (1 - s) + 9 * s / 3))
    # unequal gains per channel stretch colour differences more than grey
    assert stats.mixing(torch.diag(torch.tensor([2.0, 1.0, 0.5]))[None])[1] > 1.0


def test_fits_recover_a_known_transform(stats):
    g = torch.Generator().manual_seed(0)
    x = torch.rand(3, 500, generator=g, dtype=torch.float64)
    t = torch.tensor([[1.4, 0.3, -0.1, 0.02], [0.2, 0.9, 0.1, -0.01], [0.0, 0.4, 0.7, 0.03]], dtype=torch.float64)
    y = t[:, :3] @ x + t[:, 3:]
    torch.testing.assert_close(stats.fit(x, y), t)
    diag = torch.tensor([[1.3, 0, 0, 0.01], [0, 0.8, 0, 0.02], [0, 0, 1.1, -0.03]], dtype=torch.float64)
    torch.testing.assert_close(stats.fit(x, diag[:, :3] @ x + diag[:, 3:], per_channel=True), diag)


def test_the_script_on_pairs_that_a_global_transform_makes(tmp_path):
    # references made from the inputs by one 3x4 transform in linear RGB: the best global fit
    # reaches them (far above the restorer), and the report names every section
    from ruig.render.functional import linear_to_srgb, srgb_to_linear

    g = torch.Generator().manual_seed(1)
    t = torch.tensor([[1.3, 0.2, 0.0, 0.01], [0.1, 0.9, 0.1, 0.0], [0.0, 0.2, 0.8, 0.02]])
    for i in range(2):
        x = torch.nn.functional.interpolate(torch.rand(1, 3, 8, 8, generator=g), (64, 64), mode="bilinear")[0] * 0.7
        y = linear_to_srgb((torch.einsum("ij,jhw->ihw", t[:, :3], srgb_to_linear(x)) + t[:, 3, None, None]).clamp(0, 1))
        for name, img in (("input", x), ("reference", y)):
            Image.fromarray((img.permute(1, 2, 0).numpy() * 255 + 0.5).astype(np.uint8)).save(tmp_path / f"p{i}_{name}.png")
    res = subprocess.run([sys.executable, str(SCRIPT), "--pairs", str(tmp_path), "--size", "64", "--smooth", "2"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["pairs"] == 2 and set(out["smooth"]) == {"0.0", "2.0", "global"}
    assert out["references"]["psnr_best_global_3x4"] > 40  # 8-bit rounding only
    assert out["references"]["psnr_best_global_3x4"] > out["output_to_reference"]["psnr"]
    assert 0 < out["restorer_transforms"]["cross_share"] < 1
    # a folder without pairs is a one-line error naming it
    empty = tmp_path / "empty"
    empty.mkdir()
    res = subprocess.run([sys.executable, str(SCRIPT), "--pairs", str(empty)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 1 and str(empty) in res.stderr and "no *_input.*" in res.stderr
    # a missing checkpoint and a bad --smooth are one line each, no traceback
    for extra, message in ((["--ckpt", str(tmp_path / "none.ckpt")], "none.ckpt: no such checkpoint file"),
                           (["--smooth", "a,b"], "--smooth must be comma-separated numbers")):
        res = subprocess.run([sys.executable, str(SCRIPT), "--pairs", str(tmp_path), *extra], capture_output=True,
                             text=True, timeout=120)
        assert res.returncode == 1 and message in res.stderr and "Traceback" not in res.stderr, res.stderr
