"""scripts/chart_neutrality.py: the grey patches of a constructed chart, with and without a cast."""

import kornia
import pytest
import torch

from conftest import load_script
from ruig.errors import InputFileError


def _chart(cast=(1.0, 1.0, 1.0), size=(684, 1024)):
    """A cyan frame with the script's six grey patches (sRGB 0.9 ... 0.15) painted where the
    CSV puts them, then a gain per channel (the cast) on everything."""
    chart = load_script("chart_neutrality")
    img = torch.empty(1, 3, 684, 1024)
    img[:] = torch.tensor([0.1, 0.5, 0.55]).view(1, 3, 1, 1)
    for (x, y, half), level in zip(chart.read_patches(chart.PATCHES), (0.9, 0.75, 0.6, 0.45, 0.3, 0.15)):
        img[..., y - half - 3:y + half + 4, x - half - 3:x + half + 4] = level
    img = (img * torch.tensor(cast).view(1, 3, 1, 1)).clamp(0, 1)
    if size != (684, 1024):
        img = torch.nn.functional.interpolate(img, size, mode="nearest")
    return chart, img


def test_neutral_patches_read_as_neutral_and_a_cast_as_its_chroma():
    chart, img = _chart()
    patches = chart.read_patches(chart.PATCHES)
    assert len(patches) == 6
    got = chart.neutrality(chart.patch_lab(img, patches))
    assert got["chroma"] < 0.5 and abs(got["a"]) < 0.5 and abs(got["b"]) < 0.5
    lightness = [p[0] for p in got["patches_lab"]]
    assert lightness == sorted(lightness, reverse=True)  # white to black
    _, cast = _chart((0.6, 1.0, 1.1))  # a cyan cast: a* and b* negative
    tinted = chart.neutrality(chart.patch_lab(cast, patches))
    want = kornia.color.rgb_to_lab(torch.tensor([0.75 * 0.6, 0.75, 0.75 * 1.1]).view(1, 3, 1, 1))[0, :, 0, 0]
    assert abs(tinted["patches_lab"][1][1] - float(want[1])) < 0.2 and abs(tinted["patches_lab"][1][2] - float(want[2])) < 0.2
    assert tinted["a"] < -10 and tinted["chroma"] > 10
    _, half = _chart((0.6, 1.0, 1.1), size=(342, 512))  # the coordinates follow the image's size
    assert chart.neutrality(chart.patch_lab(half, patches))["chroma"] == pytest.approx(tinted["chroma"], abs=0.3)


def test_a_bad_patch_table_is_one_error_naming_the_file(tmp_path):
    chart = load_script("chart_neutrality")
    bad = tmp_path / "p.csv"
    bad.write_text("# comment\npatch,x,y,half\n1,385,abc,5\n")
    with pytest.raises(InputFileError, match="p.csv: expected patch,x,y,half rows of integers"):
        chart.read_patches(bad)


def test_the_script_names_a_missing_photo_or_checkpoint_in_one_line(tmp_path):
    import subprocess
    import sys

    from PIL import Image

    script = [sys.executable, str(load_script("chart_neutrality").__file__)]
    res = subprocess.run(script + ["--photo", str(tmp_path / "none.jpg")], capture_output=True, text=True, timeout=120)
    assert res.returncode == 1 and "none.jpg: not found" in res.stderr and "Traceback" not in res.stderr
    photo = tmp_path / "chart.png"
    Image.new("RGB", (1024, 684), (40, 120, 130)).save(photo)
    res = subprocess.run(script + ["--photo", str(photo), "--ckpt", f"mine={tmp_path / 'none.ckpt'}"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 1 and "none.ckpt: no such checkpoint file" in res.stderr and "Traceback" not in res.stderr
