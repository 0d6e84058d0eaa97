"""scripts/subject_colour.py: a constructed red subject on teal, its colour, and a clip's frame."""

import kornia
import numpy as np
import pytest
import torch

from conftest import load_script
from ruig.errors import InputFileError


def _scene():
    """A teal frame (1, 3, 32, 48) with a pure sRGB red square of 8 x 8 pixels."""
    img = torch.empty(1, 3, 32, 48)
    img[:] = torch.tensor([0.1, 0.5, 0.55]).view(1, 3, 1, 1)
    img[..., 4:12, 10:18] = torch.tensor([1.0, 0.0, 0.0]).view(1, 3, 1, 1)
    return img


def test_the_subject_is_the_red_square_and_its_colour_is_srgb_red():
    sc = load_script("subject_colour")
    img = _scene()
    mask = sc.subject_mask(kornia.color.rgb_to_lab(img)[0], 10.0)
    assert int(mask.sum()) == 64 and bool(mask[4:12, 10:18].all())
    got = sc.subject_colour(img, mask)
    # sRGB red in CIELab (D65): L* 53.24, a* 80.09, b* 67.20; C* 104.55, hue 40.0 deg
    assert got["L"] == pytest.approx(53.2, abs=0.15) and got["a"] == pytest.approx(80.1, abs=0.15)
    assert got["b"] == pytest.approx(67.2, abs=0.15)
    assert got["chroma"] == pytest.approx(104.5, abs=0.2) and got["hue_deg"] == pytest.approx(40.0, abs=0.6)
    # drawn halfway towards its grey in sRGB: still red (the hue within 10 deg), lower chroma
    grey = img.mean(1, keepdim=True)
    faded = sc.subject_colour(0.5 * img + 0.5 * grey, mask)
    assert faded["chroma"] < 0.7 * got["chroma"] and abs(faded["hue_deg"] - got["hue_deg"]) < 10
    # a beige output of the subject: hue near yellow
    beige = img.clone()
    beige[..., 4:12, 10:18] = torch.tensor([0.75, 0.66, 0.59]).view(1, 3, 1, 1)
    assert 60 < sc.subject_colour(beige, mask)["hue_deg"] < 80
    lab = kornia.color.rgb_to_lab(img)[0]
    assert sc.subject_colour(img, mask)["frame_L"] == pytest.approx(float(lab[0].mean()), abs=0.06)
    assert not bool(sc.subject_mask(kornia.color.rgb_to_lab(grey.expand_as(img))[0], 10.0).any())


def test_a_clip_gives_the_frame_asked_for_or_one_error_naming_the_file(tmp_path):
    from test_video import make_clip

    sc = load_script("subject_colour")
    frames = [np.full((16, 16, 3), 20 * i, np.uint8) for i in range(5)]
    clip = make_clip(tmp_path / "c.mp4", frames)
    got = sc.video_frame(clip, 3)
    assert got.shape == (1, 3, 16, 16) and float(got.mean()) * 255 == pytest.approx(60, abs=3)
    with pytest.raises(InputFileError, match=r"c\.mp4: has no frame 9 \(it holds 5\)"):
        sc.video_frame(clip, 9)


def test_the_script_names_a_photo_without_a_subject_or_a_missing_checkpoint(tmp_path):
    import subprocess
    import sys

    from PIL import Image

    script = [sys.executable, str(load_script("subject_colour").__file__)]
    grey = tmp_path / "grey.png"
    Image.new("RGB", (40, 30), (90, 120, 125)).save(grey)
    res = subprocess.run(script + ["--photo", str(grey)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 1 and "grey.png: no reddish pixels" in res.stderr and "Traceback" not in res.stderr
    red = tmp_path / "red.png"
    Image.new("RGB", (40, 30), (200, 40, 40)).save(red)
    res = subprocess.run(script + ["--photo", str(red), "--ckpt", f"mine={tmp_path / 'none.ckpt'}"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 1 and "none.ckpt: no such checkpoint file" in res.stderr and "Traceback" not in res.stderr
