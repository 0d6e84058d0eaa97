"""Real colour without references (ruig.real_colour, scripts/real_colour.py), the good-inputs
split of ruig-evaluate, and the subject-balanced targets."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from ruig.real_colour import (
    class_masks,
    clean_statistics,
    colour_report,
    dark_channel,
    degraded_photos,
    held_out,
    water_kind,
)

REPO = Path(__file__).resolve().parents[1]


def test_class_masks_decode_suim_colours_and_threshold_at_128():
    colours = [(0, 0, 0), (0, 0, 255), (0, 255, 0), (0, 255, 255), (255, 0, 0), (255, 0, 255), (255, 255, 0),
               (255, 255, 255)]
    names = ["BW", "HD", "PF", "WR", "RO", "RI", "FV", "SR"]
    mask = np.array([colours], np.uint8)  # (1, 8, 3)
    masks = class_masks(mask)
    for i, name in enumerate(names):
        assert masks[name].sum() == 1 and masks[name][0, i], name
    near = class_masks(np.array([[[127, 128, 20]]], np.uint8))  # a blurred edge pixel: green
    assert near["PF"][0, 0] and not near["BW"][0, 0]


def test_held_out_is_a_fixed_fifth_by_name():
    names = [f"suim_f_r_{i}.jpg" for i in range(2000)]
    share = np.mean([held_out(n) for n in names])
    assert 0.17 < share < 0.23
    assert [held_out(n) for n in names[:50]] == [held_out(n.replace(".jpg", ".png")) for n in names[:50]]
    assert held_out("a/b/x.jpg") == held_out("x.jpg")


def test_dark_channel_and_water_kind():
    x = torch.full((3, 40, 40), 0.6)
    x[0, 20, 20] = 0.0  # one dark pixel darkens its 15 px patch and nothing beyond
    d = dark_channel(x)
    assert float(d[20, 20]) == 0.0 and float(d[13, 13]) == 0.0 and float(d[12, 20]) == pytest.approx(0.6)
    import kornia

    def kind(rgb):
        return water_kind(kornia.color.rgb_to_lab(torch.tensor(rgb).view(1, 3, 1, 1).expand(1, 3, 4, 4))[0])

    assert kind([0.2, 0.6, 0.3]) == "green"
    assert kind([0.1, 0.3, 0.8]) == "blue"
    assert kind([0.1, 0.6, 0.6]) == "teal"
    assert kind([0.8, 0.3, 0.2]) == "warm"


def _scene(subject, water, size=(48, 64), noise=0.0, seed=0):
    """A photograph: the left half ``subject`` (fish, FV), the right half ``water`` (BW), and its mask."""
    h, w = size
    img = np.zeros((h, w, 3), np.float32)
    img[:, : w // 2] = subject
    img[:, w // 2 :] = water
    if noise:
        img = img + np.random.default_rng(seed).normal(0, noise, img.shape).astype(np.float32)
    mask = np.zeros((h, w, 3), np.uint8)
    mask[:, : w // 2] = (255, 255, 0)  # FV
    return (np.clip(img, 0, 1) * 255).round().astype(np.uint8), mask


def _folder(root: Path, scenes) -> Path:
    (root / "masks").mkdir(parents=True)
    for i, (img, mask) in enumerate(scenes):
        Image.fromarray(img).save(root / f"p{i}.png")
        Image.fromarray(mask).save(root / "masks" / f"p{i}.png")
    return root


def test_colour_report_scores_identity_against_grey_and_lifts_haze(tmp_path):
    red, blue = (0.8, 0.2, 0.15), (0.05, 0.3, 0.7)
    clean = clean_statistics(_folder(tmp_path / "clean", [_scene(red, blue), _scene(red, blue)]))
    assert clean["photos"] == 2 and set(clean["classes"]) == {"FV", "BW"}
    assert 230 < clean["classes"]["BW"]["hue_deg"] < 300  # blue water
    hazy = _scene((0.55, 0.5, 0.45), (0.45, 0.55, 0.6), noise=0.03)
    photos = sorted((_folder(tmp_path / "deg", [_scene(red, blue), hazy])).glob("*.png"))

    def grey(x):  # every colour to its own grey: chroma 0
        return x.mean(1, keepdim=True).expand_as(x)

    def dehaze(x):  # a levels stretch: darker darks, more spread
        return ((x - 0.3) / 0.5).clamp(0, 1)

    rep = colour_report({"grey": grey, "dehaze": dehaze}, photos, clean)
    assert rep["photos"] == 2 and rep["with_masks"] == 2 and rep["hazy"] == 1
    ident, g, dh = (rep["methods"][m] for m in ("input", "grey", "dehaze"))
    # the input's fish: the clean red on one photograph, a pale brown on the other
    assert 0.3 < ident["classes"]["FV"]["chroma_ratio"] < 0.85 and not ident["subjects_pass"]
    assert g["classes"]["FV"]["chroma_ratio"] < 0.05 and not g["subjects_pass"]
    assert g["open_water"]["chroma_ratio"] < 0.05 and not g["open_water"]["pass"]
    assert abs(ident["open_water"]["hue_diff_deg"]) < 40
    assert ident["hazy"]["dark_lower_share"] == 0 and not ident["hazy"]["pass"]
    assert dh["hazy"]["dark_lower_share"] == 1 and dh["hazy"]["spread_higher_share"] == 1 and dh["hazy"]["pass"]
    assert dh["median_darkest_channel"] < ident["median_darkest_channel"]


def test_colour_report_passes_a_restorer_that_gives_clean_colours(tmp_path):
    red, blue = (0.8, 0.2, 0.15), (0.05, 0.3, 0.7)
    clean = clean_statistics(_folder(tmp_path / "clean", [_scene(red, blue)]))
    photos = degraded_photos(_folder(tmp_path / "deg", [_scene(red, blue)]), "all")
    rep = colour_report({}, photos, clean)
    row = rep["methods"]["input"]
    assert row["classes"]["FV"]["chroma_ratio"] == pytest.approx(1.0, abs=1e-3) and row["subjects_pass"]
    assert row["open_water"]["chroma_ratio"] == pytest.approx(1.0, abs=1e-3) and row["open_water"]["pass"]


def test_real_colour_script_one_line_for_a_missing_folder(tmp_path):
    out = subprocess.run([sys.executable, str(REPO / "scripts" / "real_colour.py"), "--degraded", str(tmp_path / "no"),
                          "--ckpt", "none"], capture_output=True, text=True)
    assert out.returncode != 0
    assert out.stderr.strip().count("\n") == 0 and "no such folder" in out.stderr and str(tmp_path / "no") in out.stderr


def test_held_out_fifth_of_real_degraded_is_disjoint_from_training(shared_dir):
    folder = shared_dir / "data" / "real_degraded"
    held, train = degraded_photos(folder, "held_out"), degraded_photos(folder, "train")
    assert not {p.name for p in held} & {p.name for p in train}
    assert 0.15 < len(held) / (len(held) + len(train)) < 0.25
    assert all(held_out(p.name) for p in held)


def test_gain_vs_input_good_inputs_split():
    from ruig.evaluate import gain_vs_input

    def row(inp, out):
        return {"methods": {"input": {"PSNR": inp}, "net": {"PSNR": out}}}

    rows = [row(15, 18), row(16, 20), row(22, 21), row(25, 25.5), row(18, 17), {"methods": {"input": {}, "net": {}}}]
    g = gain_vs_input(rows)["net"]
    assert g["all"]["n"] == 5 and g["all"]["mean_gain_db"] == pytest.approx((3 + 4 - 1 + 0.5 - 1) / 5)
    assert g["all"]["below_input_share"] == pytest.approx(0.4) and g["all"]["worst_gain_db"] == -1
    assert g["good_inputs"]["n"] == 2 and g["good_inputs"]["mean_gain_db"] == pytest.approx(-0.25)
    assert g["good_inputs"]["below_input_share"] == pytest.approx(0.5)
    assert g["all"]["p10_gain_db"] == pytest.approx(-1.0)


def test_subject_balance_keeps_open_water_blue():
    from ruig.data.dataset import Augment, prepare_clean
    from ruig.data.sources import RGBD

    rgb = np.zeros((64, 64, 3), np.uint8)
    rgb[:, :32] = (150, 120, 100)  # a warm subject
    rgb[:, 32:] = (20, 90, 200)  # blue open water
    water = np.zeros((64, 64), np.float32)
    water[:, 32:] = 1
    depth = np.full((64, 64), 2.0, np.float32)

    def target(scope, w):
        frame = RGBD(rgb, depth, (50.0, 50.0, 31.5, 31.5), "t", depth_is_range=True, water=w)
        aug = Augment(load_size=None, crop_size=64, flip=False, grey_balance=(1.0, 1.0), grey_balance_scope=scope)
        return prepare_clean(frame, aug, None)[0].float()

    frame, subject = target("frame", water), target("subject", water)
    # the frame's balance greys the water; the subject's keeps it far bluer than red
    blue_subject = float(subject[2, :, 40:].mean() - subject[0, :, 40:].mean())
    blue_frame = float(frame[2, :, 40:].mean() - frame[0, :, 40:].mean())
    assert blue_subject > 170 and blue_frame < 140, (blue_subject, blue_frame)
    sub = subject[:, :, :24].mean(dim=(1, 2))  # the subject itself balanced to grey
    assert float(sub.max() - sub.min()) < 3
    assert torch.equal(target("subject", None), frame)  # no water mask: the frame's balance


def test_suim_water_mask_beside_a_photograph(tmp_path):
    from ruig.data.photos import PhotoScenes, suim_water_mask

    img, mask = _scene((0.8, 0.2, 0.1), (0.1, 0.3, 0.7), size=(40, 60))
    _folder(tmp_path, [(img, mask)])
    water = suim_water_mask(tmp_path / "p0.png", (20, 30))
    assert water.shape == (20, 30) and water[:, :15].max() == 0 and water[:, 15:].min() == 1
    assert suim_water_mask(tmp_path / "other.png", (20, 30)) is None
    frame = PhotoScenes(files=[tmp_path / "p0.png"], variants=1, max_side=64, underwater=True)[0]
    assert frame.water.shape == (40, 60) and frame.water[:, 30:].min() == 1
    assert PhotoScenes(files=[tmp_path / "p0.png"], variants=1, max_side=64)[0].water is None


def test_the_affine_kernel_does_not_import_the_network():
    """One direction: ruig.nn.affine imports the kernel and the transforms; neither imports it."""
    for name in ("affine_kernel", "transforms"):
        tree = ast.parse((REPO / "ruig" / "nn" / f"{name}.py").read_text())
        imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
        imported |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        assert "ruig.nn.affine" not in imported and "ruig.nn" not in imported, name


def test_real_colour_loss_is_zero_at_the_clean_colours_and_charges_grey():
    import kornia

    from ruig.lit.losses import real_colour

    red, blue = (0.8, 0.2, 0.15), (0.05, 0.3, 0.7)
    img = torch.zeros(2, 3, 16, 16)
    img[:, :, :, :8] = torch.tensor(red).view(1, 3, 1, 1)
    img[:, :, :, 8:] = torch.tensor(blue).view(1, 3, 1, 1)
    classes = torch.zeros(2, 16, 16, dtype=torch.long)
    classes[:, :, :8] = 6  # FV
    lab = kornia.color.rgb_to_lab(img[:1])[0]
    ref = torch.full((8, 3), float("nan"))
    ref[6] = torch.tensor([float(lab[1:, 0, 0].norm()), float(lab[1, 0, 0]), float(lab[2, 0, 0])])
    ref[0] = torch.tensor([float(lab[1:, 0, 15].norm()), float(lab[1, 0, 15]), float(lab[2, 0, 15])])
    assert float(real_colour(img, classes, ref)) < 1e-4
    grey = img.mean(1, keepdim=True).expand_as(img).clone().requires_grad_(True)
    loss = real_colour(grey, classes, ref)
    grey_lab = kornia.color.rgb_to_lab(grey.detach()[:1])[0]  # a grey's a*, b* are ~0
    fish = float(ref[6, 0]) + abs(float(ref[6, 1] - grey_lab[1, 0, 0])) + abs(float(ref[6, 2] - grey_lab[2, 0, 0]))
    expected = (fish + abs(float(ref[0, 1])) + abs(float(ref[0, 2]))) / 2 / 100
    assert float(loss.detach()) == pytest.approx(expected, rel=0.02)
    loss.backward()
    assert grey.grad is not None and float(grey.grad.abs().sum()) > 0
    ref[6] = float("nan")  # a class the clean photographs do not show is not scored
    assert float(real_colour(grey.detach(), classes, ref)) == pytest.approx(
        (abs(float(ref[0, 1])) + abs(float(ref[0, 2]))) / 100, rel=0.02)
    assert float(real_colour(img, torch.full_like(classes, -1), ref)) == 0.0  # nothing labelled


def test_cast_free_real_colour_ignores_a_global_cast_and_charges_grey(tmp_path):
    """real_cast_free scores each subject's colour against its own photograph's mean: the
    clean photographs' reference (measured by clean_statistics) is met by the same scene, a
    cast over the whole image costs it far less than it costs the absolute form, and grey
    costs it in full."""
    from ruig.data.unpaired import reference_colours
    from ruig.lit.losses import real_cast_free, real_colour

    red, blue = (0.7, 0.35, 0.3), (0.25, 0.45, 0.6)  # within the sRGB gamut after the cast below
    clean = _folder(tmp_path / "clean", [_scene(red, blue, size=(16, 16))])
    ref = reference_colours((str(clean),))
    assert ref.shape == (8, 6) and torch.isfinite(ref[6]).all() and torch.isfinite(ref[0, :3]).all()
    img = torch.zeros(2, 3, 16, 16)
    img[:, :, :, :8] = torch.tensor(red).view(1, 3, 1, 1)
    img[:, :, :, 8:] = torch.tensor(blue).view(1, 3, 1, 1)
    fish = torch.full((2, 16, 16), -1, dtype=torch.long)
    fish[:, :, :8] = 6  # only the fish labelled: the subjects' term alone
    assert float(real_cast_free(img, fish, ref)) < 0.01
    import kornia

    lab = kornia.color.rgb_to_lab(img)
    lab[:, 1] -= 6.0  # a teal cast: every pixel's a*, b* shifted alike
    lab[:, 2] -= 4.0
    cast = kornia.color.lab_to_rgb(lab, clip=False)
    assert float(cast.min()) >= 0 and float(cast.max()) <= 1  # in gamut: the shift is exact
    free, absolute = float(real_cast_free(cast, fish, ref)), float(real_colour(cast, fish, ref[:, :3]))
    assert absolute > 0.05 and free < 0.01
    grey = img.mean(1, keepdim=True).expand_as(img).clone().requires_grad_(True)
    loss = real_cast_free(grey, fish, ref)
    expected = (float(ref[6, 3]) + abs(float(ref[6, 4])) + abs(float(ref[6, 5]))) / 100  # grey: every a*, b* near 0
    assert float(loss.detach()) == pytest.approx(expected, rel=0.05)
    loss.backward()
    assert float(grey.grad.abs().sum()) > 0
    water = torch.full((2, 16, 16), -1, dtype=torch.long)
    water[:, :, 8:] = 0  # open water keeps the absolute a*, b*: a grey sea costs
    assert float(real_cast_free(grey.detach(), water, ref)) == pytest.approx(
        float(real_colour(grey.detach(), water, ref[:, :3])), rel=1e-5)


def test_cast_free_open_water_keeps_its_own_hue():
    """With the crops' inputs, open water is scored against its own input: kept as it is, or
    paler down to 0.6 of its chroma, costs nothing; grey costs 0.6 of its chroma; a teal sea
    turned clean photographs' deep blue costs its departure across the teal hue."""
    import kornia

    from ruig.lit.losses import real_cast_free

    def flat(rgb):
        return torch.tensor(rgb).view(1, 3, 1, 1).expand(1, 3, 16, 16).clone()

    teal = flat((0.1, 0.45, 0.42))
    water = torch.zeros(1, 16, 16, dtype=torch.long)  # all open water
    ref = torch.full((8, 6), float("nan"))
    ab = kornia.color.rgb_to_lab(teal)[0, 1:, 0, 0]
    assert float(real_cast_free(teal, water, ref, degraded=teal)) < 1e-4
    lab = kornia.color.rgb_to_lab(teal)
    lab[:, 1:] *= 0.7  # paler along the same hue: allowed
    assert float(real_cast_free(kornia.color.lab_to_rgb(lab), water, ref, degraded=teal)) < 1e-3
    grey = teal.mean(1, keepdim=True).expand_as(teal)
    assert float(real_cast_free(grey, water, ref, degraded=teal)) == pytest.approx(0.6 * float(ab.norm()) / 100, rel=0.05)
    blue = flat((0.1, 0.25, 0.6))
    bab = kornia.color.rgb_to_lab(blue)[0, 1:, 0, 0]
    d = ab / ab.norm()
    across = abs(float(bab[0] * d[1] - bab[1] * d[0]))
    assert across > 10 and float(real_cast_free(blue, water, ref, degraded=teal)) >= across / 100 * 0.99
    assert float(real_cast_free(grey, water, ref, degraded=grey)) == 0.0  # grey input water: no hue to keep


def test_unpaired_photos_crop_with_classes_and_never_the_held_out_fifth(tmp_path):
    from ruig.data.unpaired import UnpairedPhotos, reference_colours

    red, blue = (0.8, 0.2, 0.15), (0.05, 0.3, 0.7)
    deg = _folder(tmp_path / "deg", [_scene(red, blue, size=(40, 60)) for _ in range(12)])
    clean = _folder(tmp_path / "clean", [_scene(red, blue)])
    held = [p.name for p in sorted(deg.glob("*.png")) if held_out(p.name)]
    assert held  # p0..p11: some names fall in the held-out fifth
    photos = UnpairedPhotos([deg], [clean], max_side=64)
    assert len(photos) == 12 - len(held) and not {p.name for p in photos.files} & set(held)
    ref = reference_colours((str(clean),))
    assert torch.isfinite(ref[6]).all() and torch.isfinite(ref[0]).all() and torch.isnan(ref[1]).all()
    assert 230 < float(np.degrees(np.arctan2(float(ref[0, 2]), float(ref[0, 1])))) % 360 < 300
    img, cls = photos.crop(torch.Generator().manual_seed(3), 32, 24)
    assert img.shape == (3, 24, 24) and cls.shape == (24, 24)
    assert set(cls.unique().tolist()) <= {0, 6}
    # the class map follows the pixels: fish pixels are the red ones
    fish = cls == 6
    assert fish.any() and (~fish).any()
    assert float(img[0][fish].mean()) > 0.6 and float(img[0][~fish].mean()) < 0.2


def test_a_training_batch_carries_real_crops_for_the_real_colour_term(tmp_path):
    from ruig.data.dataset import Augment, UnderwaterDataset, collate
    from ruig.data.embedded import EmbeddedScenes
    from ruig.data.unpaired import UnpairedPhotos
    from ruig.lit.module import RestorerModule

    red, blue = (0.8, 0.2, 0.15), (0.05, 0.3, 0.7)
    deg = _folder(tmp_path / "deg", [_scene(red, blue, size=(40, 60)) for _ in range(6)])
    clean = _folder(tmp_path / "clean", [_scene(red, blue)])
    ds = UnderwaterDataset(EmbeddedScenes(2, height=64, width=64), augment=Augment(load_size=40, crop_size=32),
                           unpaired=UnpairedPhotos([deg], [clean], max_side=64))
    batch = collate([ds[0], ds[1]])
    assert batch["real"].shape == (2, 3, 32, 32) and batch["real_classes"].shape == (2, 32, 32)
    assert "real_reference" not in batch  # added once per batch by the data module
    from ruig.data.datamodule import UnderwaterDataModule

    dm = UnderwaterDataModule()
    dm.unpaired = ds.unpaired
    batch = dm.on_after_batch_transfer(batch, 0)
    assert batch["real_reference"].shape == (8, 6) and torch.isfinite(batch["real_reference"][6]).all()
    module = RestorerModule(net={"_target_": "ruig.nn.AffineRestorer", "width": 4, "work_size": 32},
                            losses={"l1": 1.0, "real_colour": 1.0})
    assert module.wants_real
    loss, parts = module.generator_loss(batch)
    assert "loss_real_colour" in parts and float(parts["loss_real_colour"]) > 0  # the identity keeps the water's cast
    with pytest.raises(Exception, match="real_colour needs data.unpaired_dirs"):
        UnpairedPhotos([], [clean])
    with pytest.raises(Exception, match="real_colour needs a regression restorer"):
        RestorerModule(net={"_target_": "ruig.nn.AffineRestorer", "width": 4, "work_size": 32},
                       discriminator={"_target_": "ruig.nn.PatchDiscriminator", "ndf": 8, "n_layers": 1},
                       losses={"l1": 1.0, "real_colour": 1.0, "gan": 0.1})
