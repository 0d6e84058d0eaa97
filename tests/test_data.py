"""RGB-D sources, parameter sampling and the on-the-fly dataset."""

from __future__ import annotations

import math
import re

import kornia
import numpy as np
import pytest
import torch
from PIL import Image
from torch.utils.data import DataLoader, DistributedSampler

from ruig.data import Augment, EmbeddedScenes, NYUDepthV2, ParameterSampler, RGBDFolder, SamplerConfig, UnderwaterDataset, read_rgb
from ruig.data.dataset import collate, frame_grey_gains, frame_levels, prepare_clean, render_batch, worker_init_fn
from ruig.data.embedded import motorcycle, procedural
from ruig.data.sampling import c_at_550
from ruig.errors import InputFileError, InvalidParameterError, UnknownNameError
from ruig.optics import wideband
from ruig.data.sources import RGBD
from ruig.render import RenderParams, Stages, linear_to_srgb, render, srgb_to_linear


@pytest.fixture(scope="module")
def rgbd_dir(shared_dir):
    return shared_dir / "data" / "rgbd"


# ------------------------------------------------------------------------- sources
def test_nyu_tiny_file_orientation_units_sizes(rgbd_dir):
    nyu = NYUDepthV2(rgbd_dir / "nyu_depth_v2_labeled_TINY_CONSTRUCTED.mat")
    assert len(nyu) == 2
    f0, f1 = nyu[0], nyu[1]
    assert f0.rgb.shape == (480, 640, 3) and f0.rgb.dtype == np.uint8 and f0.depth_m.shape == (480, 640)
    np.testing.assert_array_equal(f0.rgb, np.asarray(Image.open(rgbd_dir / "nyu_icip6_img42_rgb.png").convert("RGB")))
    mm = np.asarray(Image.open(rgbd_dir / "nyu_icip6_img42_depth_mm.png"), dtype=np.float32)
    np.testing.assert_allclose(f0.depth_m, mm / 1000, atol=1e-6)
    mm1 = np.asarray(Image.open(rgbd_dir / "nyu_dac_officialtest_depth_mm.png"), dtype=np.float32)
    valid = mm1 > 0
    np.testing.assert_allclose(f1.depth_m[valid], mm1[valid] / 1000, atol=1e-6)
    assert np.all(f1.depth_m > 0)  # holes filled
    raw = NYUDepthV2(rgbd_dir / "nyu_depth_v2_labeled_TINY_CONSTRUCTED.mat", depth_field="rawDepths")
    assert np.all(np.isfinite(raw[1].depth_m)) and raw[1].depth_m.min() > 0.5


def test_nyu_rejects_a_non_hdf5_file(tmp_path):
    bad = tmp_path / "nyu.mat"
    bad.write_bytes(b"MATLAB 5.0 MAT-file, not hdf5" + bytes(200))
    with pytest.raises(InputFileError, match="nyu.mat: not a MATLAB v7.3"):
        NYUDepthV2(bad)


def test_folder_of_real_nyu_pairs(rgbd_dir):
    folder = RGBDFolder(rgbd_dir)
    assert len(folder) == 4
    medians = {}
    for frame in folder:
        assert frame.rgb.shape == (480, 640, 3) and frame.depth_m.shape == (480, 640)
        assert np.all(frame.depth_m > 0.3) and frame.depth_m.max() < 10.5
        medians[frame.name] = float(np.median(frame.depth_m))
    assert medians["nyu_icip6_img42_rgb"] == pytest.approx(2.43, abs=0.05)  # README: median 2430 mm


def _pair(folder, stem, rgb_hw=(20, 30), depth=None, depth_hw=None):
    Image.fromarray(np.full((*rgb_hw, 3), 128, np.uint8)).save(folder / f"{stem}_rgb.png")
    d = depth if depth is not None else np.full(depth_hw or rgb_hw, 2000, np.uint16)
    if d.dtype == np.uint16:
        Image.fromarray(d).save(folder / f"{stem}_depth_mm.png")
    else:
        np.save(folder / f"{stem}_depth.npy", d)


def test_folder_errors_name_the_files(tmp_path):
    _pair(tmp_path, "a")
    Image.fromarray(np.zeros((20, 30, 3), np.uint8)).save(tmp_path / "b_rgb.png")
    with pytest.raises(InputFileError, match="b_rgb.png: unpaired"):
        RGBDFolder(tmp_path)
    (tmp_path / "b_rgb.png").unlink()
    _pair(tmp_path, "c", depth_hw=(10, 30))
    folder = RGBDFolder(tmp_path)
    with pytest.raises(InputFileError, match=r"c_rgb.png: size 30x20 differs from depth .*c_depth_mm.png \(30x10\)"):
        folder[1]
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputFileError, match="empty: no RGB-D pairs"):
        RGBDFolder(tmp_path / "empty")


@pytest.mark.parametrize("depth,message", [
    (np.full((20, 30), 2430.0, np.float32), "looks like millimetres read as metres"),
    (np.full((20, 30), -1.0, np.float32), "negative"),
    (np.full((20, 30), np.nan, np.float32), "no valid pixel"),
])
def test_bad_depth_is_an_error(tmp_path, depth, message):
    _pair(tmp_path, "x", depth=depth)
    with pytest.raises(InputFileError, match=f"x_depth.npy: .*{message}"):
        RGBDFolder(tmp_path)[0]


def test_depth_holes_are_filled_from_neighbours(tmp_path):
    d = np.tile(np.arange(1, 31, dtype=np.float32), (20, 1))  # depth = column + 1
    d[5:8, 5:8] = np.nan
    d[0, :] = 0.0
    d[10, 10] = np.inf
    _pair(tmp_path, "h", depth=d)
    out = RGBDFolder(tmp_path)[0].depth_m
    expected = np.tile(np.arange(1, 31, dtype=np.float32), (20, 1))
    np.testing.assert_array_equal(out[0], expected[0])  # the zero row takes the row below it
    assert out[10, 10] in (10.0, 12.0)  # a nearest neighbour, not a global fill value
    assert np.all((out[5:8, 5:8] >= 5) & (out[5:8, 5:8] <= 9))
    untouched = np.isfinite(d) & (d > 0)
    np.testing.assert_array_equal(out[untouched], d[untouched])


def test_read_rgb_converts_modes_and_rejects_corrupt(tmp_path):
    Image.fromarray(np.full((5, 6), 200, np.uint8)).save(tmp_path / "grey.png")
    Image.fromarray(np.full((5, 6, 4), 90, np.uint8), "RGBA").save(tmp_path / "rgba.png")
    Image.fromarray(np.full((5, 6), 40000, np.uint16)).save(tmp_path / "deep.png")
    Image.fromarray(np.full((5, 6, 3), 50, np.uint8)).convert("P").save(tmp_path / "pal.png")
    for name in ("grey", "rgba", "deep", "pal"):
        arr = read_rgb(tmp_path / f"{name}.png")
        assert arr.shape == (5, 6, 3) and arr.dtype == np.uint8
    assert read_rgb(tmp_path / "deep.png")[0, 0, 0] == round(40000 / 65535 * 255)
    good = (tmp_path / "grey.png").read_bytes()
    (tmp_path / "trunc.png").write_bytes(good[: len(good) // 2])
    (tmp_path / "text.png").write_text("not an image")
    for name in ("trunc.png", "text.png"):
        with pytest.raises(InputFileError, match=f"{name}: not a readable image"):
            read_rgb(tmp_path / name)


def test_read_rgb_respects_exif_orientation(tmp_path):
    arr = np.zeros((4, 8, 3), np.uint8)
    arr[:, :4] = 255  # left half white
    im = Image.fromarray(arr)
    exif = im.getexif()
    exif[0x0112] = 6  # rotate 90 degrees clockwise for display
    im.save(tmp_path / "r.jpg", exif=exif, quality=100)
    out = read_rgb(tmp_path / "r.jpg")
    assert out.shape == (8, 4, 3) and out[:4].mean() > 200 and out[4:].mean() < 50


def test_embedded_scenes():
    real = motorcycle()
    assert real.rgb.shape == (500, 741, 3) and 0.5 < real.depth_m.min() < real.depth_m.max() < 10
    a, b = procedural(5), procedural(5)
    assert np.array_equal(a.rgb, b.rgb) and not np.array_equal(procedural(6).rgb, a.rgb)
    assert a.depth_m.shape == (480, 640) and np.all(np.isfinite(a.depth_m)) and a.depth_m.min() > 0
    assert len(EmbeddedScenes(1000)) == 1000 and EmbeddedScenes(3)[0].name == "motorcycle"


# ------------------------------------------------------------------------- sampling
@pytest.mark.slow
def test_sampler_respects_transmission_floor_and_optical_depth_band():
    cfg = SamplerConfig(optical_depth=(0.2, 3.0), min_t_vertical=0.01, depth_m=(0.5, 20.0))
    s = ParameterSampler(cfg)
    waters = set()
    for i in range(300):
        p = s.sample(0, 0, i, median_range_m=3.0)
        waters.add(p["water"])
        assert wideband(p["water"], p["depth_m"], 1.0).t_vertical[1] >= 0.0099
        tau = c_at_550(p["water"]) * 3.0 * p["range_scale"]
        assert 0.2 - 1e-9 <= tau <= 3.0 + 1e-9
    assert len(waters) == 10  # all types appear (9C only at shallow depth)


def test_sampler_plain_grid_and_errors():
    s = ParameterSampler(SamplerConfig(optical_depth=None, min_t_vertical=None, discrete_depths_m=(1.0, 20.0)))
    ps = [s.sample(1, 0, i, 3.0) for i in range(50)]
    assert {p["depth_m"] for p in ps} == {1.0, 20.0} and all(p["range_scale"] == 1.0 for p in ps)
    with pytest.raises(UnknownNameError, match="valid choices"):
        SamplerConfig(water_types=("I", "XX"))
    with pytest.raises(InvalidParameterError, match="no water type"):
        ParameterSampler(SamplerConfig(water_types=("9C",), depth_m=(25.0, 30.0))).sample(0, 0, 0, 3.0)


# ------------------------------------------------------------------------- dataset
def small_dataset(**kw):
    return UnderwaterDataset(EmbeddedScenes(6, height=120, width=160), augment=Augment(None, 64, True), **kw)


def test_item_contents_and_exact_replay():
    ds = small_dataset()
    item = ds[1]
    assert item["degraded"].shape == item["clean"].shape == (3, 64, 64) and item["range_m"].shape == (64, 64)
    assert 0 <= float(item["degraded"].min()) and float(item["degraded"].max()) <= 1
    levels = (item["clean"] * 255).round().to(torch.uint8)  # the clean image holds 8-bit levels
    torch.testing.assert_close(levels.float() / 255, item["clean"], rtol=0, atol=0)
    replay = render(levels[None], item["range_m"][None], RenderParams.collate([item["params"]]), Stages())
    assert torch.equal(replay[0], item["degraded"])
    ds.set_epoch(1)
    assert ds[1]["params"] != item["params"]


def test_validation_parameters_fixed_across_epochs():
    ds = small_dataset(fixed_params=True)
    a = ds[2]
    ds.set_epoch(5)
    b = ds[2]
    assert a["params"] == b["params"] and torch.equal(a["degraded"], b["degraded"])


@pytest.mark.slow
def test_same_samples_with_0_and_2_workers():
    ds = small_dataset()
    kw = dict(batch_size=3, shuffle=False, collate_fn=collate)
    a = list(DataLoader(ds, num_workers=0, **kw))
    b = list(DataLoader(ds, num_workers=2, worker_init_fn=worker_init_fn, **kw))
    for x, y in zip(a, b):
        assert torch.equal(x["degraded"], y["degraded"]) and x["params"] == y["params"]


def test_distinct_samples_across_ranks_and_rank_count_independence():
    ds = small_dataset()
    per_rank = [list(DistributedSampler(ds, num_replicas=2, rank=r, shuffle=True, seed=0)) for r in (0, 1)]
    assert not set(per_rank[0]) & set(per_rank[1])
    single = {i: ds[i]["params"] for i in range(len(ds))}
    for rank_indices in per_rank:
        for i in rank_indices:
            assert ds[i]["params"] == single[i]  # depends on the index, not on the rank
    seeds = [single[i]["noise_seed"] for i in single]
    assert len(set(seeds)) == len(seeds)


def test_render_later_equals_render_now():
    later = small_dataset(render_now=False)
    now = small_dataset()
    batch = collate([later[i] for i in range(3)])
    torch.testing.assert_close(render_batch(batch), torch.stack([now[i]["degraded"] for i in range(3)]), atol=1e-6, rtol=0)


@pytest.mark.slow
def test_datamodule_splits_and_render_on_device_hook():
    from ruig.data.datamodule import UnderwaterDataModule

    kw = dict(source_kwargs={"n_train": 4, "n_val": 2, "n_test": 2}, load_size=None, crop_size=64, flip=True, batch_size=2)
    cpu = UnderwaterDataModule(**kw)
    dev = UnderwaterDataModule(render_on="device", **kw)
    cpu.setup(), dev.setup()
    a = next(iter(cpu.val_dataloader()))
    b = dev.on_after_batch_transfer(next(iter(dev.val_dataloader())), 0)
    torch.testing.assert_close(a["degraded"], b["degraded"], atol=1e-6, rtol=0)
    assert [p["index"] for p in a["params"]] == [0, 1]
    train_names = {cpu.train_set[i]["name"] for i in range(4)}
    assert not train_names & {cpu.val_set[i]["name"] for i in range(2)}
    # renders without noise for model.noiseless_loss: the same in the workers and after the
    # transfer, for training batches only
    cpu, dev = (UnderwaterDataModule(render_on=where, with_noiseless=True, **kw) for where in ("cpu", "device"))
    cpu.setup(), dev.setup()
    a = next(iter(cpu.train_dataloader()))
    b = dev.on_after_batch_transfer(next(iter(dev.train_dataloader())), 0)
    torch.testing.assert_close(a["noiseless"], b["noiseless"], atol=1e-6, rtol=0)
    assert float((a["degraded"] - a["noiseless"]).abs().max()) > 1 / 255  # the noise is what differs
    assert "noiseless" not in cpu.val_set[0]
    with pytest.raises(UnknownNameError, match="render_on"):
        UnderwaterDataModule(render_on="gpu")


def test_nyu_official_split_is_one_based(tmp_path, rgbd_dir):
    from scipy.io import savemat

    from ruig.data.splits import make_sources

    mat = rgbd_dir / "nyu_depth_v2_labeled_TINY_CONSTRUCTED.mat"
    savemat(tmp_path / "splits.mat", {"trainNdxs": np.array([[2]]), "testNdxs": np.array([[1]])})
    train = NYUDepthV2(mat, "train", tmp_path / "splits.mat")
    test = NYUDepthV2(mat, "test", tmp_path / "splits.mat")
    assert train.indices == [1] and test.indices == [0] and test[0].name == "nyu_00000"
    _, val, held_out = make_sources("nyu", path=str(mat), splits_path=str(tmp_path / "splits.mat"))
    assert len(held_out) == 1 and held_out[0].name == "nyu_00000" and val[0].name == "nyu_00001"
    savemat(tmp_path / "bad.mat", {"trainNdxs": np.array([[7]]), "testNdxs": np.array([[1]])})
    with pytest.raises(InputFileError, match="bad.mat: index 7 beyond the 2 frames"):
        NYUDepthV2(mat, "train", tmp_path / "bad.mat")


def test_grey_balance_neutralises_the_clean_scene_and_is_replayable():
    # A warm scene (linear means 0.5 : 0.35 : 0.2): full balance makes the clean crop's linear
    # channel means equal, within 8-bit rounding; the render still replays from the item.
    warm = np.empty((96, 96, 3), np.float64)
    ramp = np.linspace(0.3, 1.0, 96)[None, :, None]
    warm[:] = ramp * np.array([0.5, 0.35, 0.2])
    rgb = (np.asarray(linear_to_srgb(torch.from_numpy(warm).permute(2, 0, 1)[None]))[0].transpose(1, 2, 0) * 255).round()
    frame = RGBD(rgb.astype(np.uint8), np.full((96, 96), 2.0, np.float32), (80.0, 80.0, 48.0, 48.0), "warm")
    full = UnderwaterDataset([frame], augment=Augment(None, 64, False, grey_balance=(1.0, 1.0)))[0]
    means = srgb_to_linear(full["clean"][None]).mean(dim=(-2, -1))[0]
    assert float(means.max() - means.min()) < 0.01
    plain = UnderwaterDataset([frame], augment=Augment(None, 64, False))[0]
    plain_means = srgb_to_linear(plain["clean"][None]).mean(dim=(-2, -1))[0]
    assert float(plain_means[0] / plain_means[2]) > 2.0  # off by default
    half = UnderwaterDataset([frame], augment=Augment(None, 64, False, grey_balance=(0.5, 0.5)))[0]
    half_means = srgb_to_linear(half["clean"][None]).mean(dim=(-2, -1))[0]
    ratio = float(half_means[0] / half_means[2])
    assert abs(ratio - float(plain_means[0] / plain_means[2]) ** 0.5) < 0.05  # half the cast, in log terms
    levels = (full["clean"] * 255).round().to(torch.uint8)
    replay = render(levels[None], full["range_m"][None], RenderParams.collate([full["params"]]), Stages())
    assert torch.equal(replay[0], full["degraded"])
    with pytest.raises(InvalidParameterError, match="grey_balance"):
        Augment(grey_balance=(0.8, 0.2))


@pytest.mark.slow
def test_persistent_workers_see_each_epoch():
    # The epoch travels with the indices (EpochSampler), so persistent workers render the same
    # samples as the dataset itself at that epoch; with the epoch set on the dataset in the main
    # process, persistent workers kept rendering epoch 0.
    from ruig.data.dataset import EpochSampler

    ds = small_dataset()
    sampler = EpochSampler(len(ds), seed=3)
    loader = DataLoader(ds, batch_size=2, sampler=sampler, num_workers=2, persistent_workers=True,
                        collate_fn=collate, worker_init_fn=worker_init_fn)
    seen = []
    for epoch in (0, 1):
        sampler.set_epoch(epoch)
        params = [p for batch in loader for p in batch["params"]]
        order = [i for _, i in sampler]
        ds.set_epoch(epoch)
        assert params == [ds[i]["params"] for i in order]
        seen.append(params)
    assert sorted(p["index"] for p in seen[0]) == list(range(len(ds)))  # every sample once per epoch
    assert seen[0] != seen[1]
    assert [i for _, i in EpochSampler(len(ds), seed=3)] == [i for _, i in EpochSampler(len(ds), seed=3)]
    assert [i for _, i in EpochSampler(6, shuffle=False)] == list(range(6))


def test_folder_intrinsics_by_prefix_and_sidecar(tmp_path):
    for name in ("nyu_a", "cam_b_1", "cam_b_2", "icl_c"):
        _pair(tmp_path, name)
    folder = RGBDFolder(tmp_path, by_prefix={"cam_b": (500, 501, 10, 11), "icl": [481.2, -480.0, 15, 9]})
    got = {folder[i].name.replace("_rgb", ""): folder[i].intrinsics for i in range(len(folder))}
    assert got["cam_b_1"] == got["cam_b_2"] == (500.0, 501.0, 10.0, 11.0)
    assert got["icl_c"] == (481.2, 480.0, 15.0, 9.0)  # a y-up camera's fy taken as its magnitude
    assert got["nyu_a"] != got["cam_b_1"]  # the default, scaled to this frame's size
    (tmp_path / "intrinsics.csv").write_text("# prefix,fx,fy,cx,cy\ncam_b_2, 300, 300, 1, 2\n")
    folder = RGBDFolder(tmp_path, by_prefix={"cam_b": (500, 501, 10, 11)})
    got = {folder[i].name.replace("_rgb", ""): folder[i].intrinsics for i in range(len(folder))}
    assert got["cam_b_2"] == (300.0, 300.0, 1.0, 2.0) and got["cam_b_1"] == (500.0, 501.0, 10.0, 11.0)  # longest prefix
    (tmp_path / "intrinsics.csv").write_text("cam_b, 300, 0, 1, 2\n")
    with pytest.raises(InputFileError, match="intrinsics.csv: line 1: .*non-zero focal lengths"):
        RGBDFolder(tmp_path)
    (tmp_path / "intrinsics.csv").write_text("cam_b, 300, 300\n")
    with pytest.raises(InputFileError, match="intrinsics.csv: line 1: expected prefix,fx,fy,cx,cy"):
        RGBDFolder(tmp_path)


def test_sampler_config_from_a_physics_group_checks_every_value():
    """Values from a config become floats and tuples; a bad one is one error naming its key."""
    cfg = SamplerConfig.from_mapping({"depth_m": [2, 9], "k_veil": 1, "water_types": "III", "discrete_depths_m": [1, 5],
                                      "optical_depth": None, "stages": {"noise": True}})
    assert cfg.depth_m == (2.0, 9.0) and cfg.k_veil == (1.0, 1.0) and cfg.water_types == ("III",)
    assert cfg.discrete_depths_m == (1.0, 5.0) and cfg.optical_depth is None and cfg.wb_log_sigma == 0.05
    for bad, message in [({"depth_m": "abc"}, "physics.depth_m must be [lo, hi]"),
                         ({"depth_m": [1, 2, 3]}, "physics.depth_m must be [lo, hi]"),
                         ({"noise_shot": [0, "x"]}, "physics.noise_shot must be a finite number >= 0"),
                         ({"exposure_target": [0.3, 0.1]}, "physics.exposure_target must be [lo, hi]"),
                         ({"wb_log_sigma": -1}, "physics.wb_log_sigma must be a finite number >= 0"),
                         ({"water_types": []}, "physics.water_types must name at least one"),
                         ({"noise_rows": [0, 1]}, "physics has no sampled parameter 'noise_rows'")]:
        with pytest.raises(InvalidParameterError, match=re.escape(message)):
            SamplerConfig.from_mapping(bad)


@pytest.mark.parametrize("kw, message", [(dict(crop_size=0), "data.crop_size must be an integer >= 1"),
                                         (dict(load_size=100, crop_size=128), "data.load_size must be null or an integer >= crop_size"),
                                         (dict(load_size="abc"), "data.load_size must be null or an integer"),
                                         (dict(flip="maybe"), "data.flip must be true or false"),
                                         (dict(grey_balance_scope="frame", grey_balance_norm=0.5),
                                          "data.grey_balance_norm must be a number in [1, 64]"),
                                         (dict(grey_balance_norm=6), "needs data.grey_balance_scope=frame")])
def test_augment_refuses_bad_values_in_one_line(kw, message):
    with pytest.raises(InvalidParameterError, match=re.escape(message)):
        Augment(**kw)


def test_frame_scope_grey_balance_keeps_a_red_subject_red():
    # A photograph: a red coral (linear 0.6, 0.08, 0.05) in its middle third, grey-blue reef
    # and water (0.12, 0.2, 0.3) beside it. The centre crop holds the coral alone: balanced by
    # its own mean (scope "crop") it turns grey; balanced by the whole frame's gains (scope
    # "frame") it stays red, and those gains are the frame's gray-world gains.
    lin = np.empty((64, 192, 3))
    lin[:] = [0.12, 0.2, 0.3]
    lin[:, 64:128] = [0.6, 0.08, 0.05]
    rgb = (np.asarray(linear_to_srgb(torch.from_numpy(lin).permute(2, 0, 1)[None]))[0].transpose(1, 2, 0) * 255).round()
    frame = RGBD(rgb.astype(np.uint8), np.full((64, 192), 2.0, np.float32), (150.0, 150.0, 95.5, 31.5), "coral")
    gains = frame_grey_gains(torch.from_numpy(frame.rgb).permute(2, 0, 1)[None])[0, :, 0, 0]
    means = lin.reshape(-1, 3).mean(0)
    assert torch.allclose(gains.double(), torch.from_numpy(means.mean() / means), rtol=0.02)
    for scope, red in (("crop", False), ("frame", True)):
        clean, _ = prepare_clean(frame, Augment(None, 64, False, grey_balance=(1.0, 1.0), grey_balance_scope=scope), None)
        a_star = float(kornia.color.rgb_to_lab(clean[None].float() / 255.0)[0, 1].mean())
        assert (a_star > 30) == red, (scope, a_star)
    with pytest.raises(InvalidParameterError, match="grey_balance_scope must be one of crop, frame"):
        Augment(grey_balance_scope="photo")


def test_stretch_moves_the_frames_percentiles_to_black_and_white_and_keeps_colour():
    # A hazy frame: a horizontal ramp of a brownish colour whose sRGB levels run from 0.3 to
    # 0.7 of full scale (no black, no white). stretch=1 maps its 1st/99th luma percentiles
    # to 0 and 1 (stretch=0.5 halfway), on the lightness alone: L* is that of the stretched
    # image, a* and b* (chroma and hue) those of the original.
    t = np.linspace(0.0, 1.0, 200)
    base = np.array([1.0, 0.8, 0.6])
    rgb = (0.3 + 0.4 * t)[None, :, None] * base[None, None, :] + np.zeros((50, 1, 1))
    frame = RGBD((rgb * 255).round().astype(np.uint8), np.full((50, 200), 2.0, np.float32), (100.0, 100.0, 99.5, 24.5), "ramp")
    levels = torch.from_numpy(frame.rgb).permute(2, 0, 1)[None]
    luma = (0.3 + 0.4 * t) * (0.299 * 1.0 + 0.587 * 0.8 + 0.114 * 0.6)
    p1, p99 = np.quantile(luma, [0.01, 0.99])
    lo, hi = frame_levels(levels, None, 1.0)
    assert abs(lo - p1) < 0.01 and abs(hi - p99) < 0.01
    assert np.allclose(frame_levels(levels, None, 0.5), (0.5 * lo, 1 - 0.5 * (1 - hi)), atol=1e-6)
    same, _ = prepare_clean(frame, Augment(None, 50, False), None)
    half, _ = prepare_clean(frame, Augment(None, 50, False, stretch=0.5), None)
    x, y = same.float() / 255, half.float() / 255
    assert torch.equal(same, levels[0, :, :, 75:125])  # stretch 0: untouched
    lo, hi = frame_levels(levels, None, 0.5)
    lab_x, lab_y = (kornia.color.rgb_to_lab(v[None])[0] for v in (x, y))
    lab_lin = kornia.color.rgb_to_lab(((x - lo) / (hi - lo)).clamp(0, 1)[None])[0]
    assert float((lab_y[0] - lab_lin[0]).abs().max()) < 1.0  # L*: the stretched image's
    assert float((lab_y[1:] - lab_x[1:]).abs().max()) < 1.5  # a*, b*: the original's
    assert float(lab_y[0].std()) > 1.3 * float(lab_x[0].std())  # more contrast (x1.48 here)
    flat = RGBD(np.full((50, 200, 3), 120, np.uint8), frame.depth_m, frame.intrinsics, "flat")
    assert frame_levels(torch.from_numpy(flat.rgb).permute(2, 0, 1)[None], None, 1.0) == (0.0, 1.0)
    for bad in (1.5, -0.1, "abc", True):
        with pytest.raises(InvalidParameterError, match=re.escape("data.stretch must be a number in [0, 1]")):
            Augment(stretch=bad)
    # the black point's own strength: the white point keeps stretch's
    assert np.allclose(frame_levels(levels, None, 0.5, black=1.0), (lo / 0.5 * 1.0, hi), atol=1e-6)
    deeper, _ = prepare_clean(frame, Augment(None, 50, False, stretch=0.5, stretch_black=1.0), None)
    lab_d = kornia.color.rgb_to_lab((deeper.float() / 255)[None])[0]
    assert float(lab_d[0].min()) < float(lab_y[0].min()) - 3.0  # darker blacks
    assert float((lab_d[1:] - lab_x[1:]).abs().max()) < 1.5  # a*, b*: still the original's
    black_only, _ = prepare_clean(frame, Augment(None, 50, False, stretch_black=1.0), None)
    assert not torch.equal(black_only, same)  # stretch 0 with a black point still moves it
    for bad in (1.5, -0.1, "abc", True):
        with pytest.raises(InvalidParameterError, match=re.escape("data.stretch_black must be null or a number in [0, 1]")):
            Augment(stretch_black=bad)


def test_saturation_scales_the_targets_chroma_and_keeps_lightness_and_hue():
    # A muted red coral (sRGB 0.55, 0.35, 0.3) beside grey-blue reef: saturation (1.5, 1.5)
    # gives its CIELab chroma x1.5, the same L* and hue; (1, 1) leaves the crop untouched, and
    # a range draws a factor per crop (centre crops: its middle).
    rgb = np.empty((40, 120, 3))
    rgb[:] = [0.35, 0.4, 0.45]
    rgb[:, 40:80] = [0.55, 0.35, 0.3]
    frame = RGBD((rgb * 255).round().astype(np.uint8), np.full((40, 120), 2.0, np.float32), (80.0, 80.0, 59.5, 19.5), "coral")
    same, _ = prepare_clean(frame, Augment(None, 40, False), None)
    more, _ = prepare_clean(frame, Augment(None, 40, False, saturation=(1.5, 1.5)), None)
    middle, _ = prepare_clean(frame, Augment(None, 40, False, saturation=(1.0, 2.0)), None)
    assert torch.equal(same, torch.from_numpy(frame.rgb).permute(2, 0, 1)[:, :, 40:80])
    assert torch.equal(middle, more)
    lab0, lab1 = (kornia.color.rgb_to_lab((v.float() / 255)[None])[0].flatten(1).mean(1) for v in (same, more))
    c0, c1 = float(lab0[1:].norm()), float(lab1[1:].norm())
    assert c0 > 15 and abs(c1 / c0 - 1.5) < 0.05  # chroma x1.5 (within 8-bit rounding)
    assert abs(float(lab1[0] - lab0[0])) < 0.5  # lightness kept
    assert abs(math.atan2(float(lab1[2]), float(lab1[1])) - math.atan2(float(lab0[2]), float(lab0[1]))) < 0.02  # hue kept
    # with the lightness stretch, in the same CIELab pass: the stretched L*, the chroma x1.5
    # (the coral's top half in shade, so that the frame has levels to stretch)
    shaded = rgb * np.where(np.arange(40) < 20, 0.5, 1.0)[:, None, None]
    frame2 = RGBD((shaded * 255).round().astype(np.uint8), frame.depth_m, frame.intrinsics, "shaded coral")
    plain, _ = prepare_clean(frame2, Augment(None, 40, False), None)
    stretched, _ = prepare_clean(frame2, Augment(None, 40, False, stretch=0.5), None)
    both, _ = prepare_clean(frame2, Augment(None, 40, False, stretch=0.5, saturation=(1.5, 1.5)), None)
    assert not torch.equal(stretched, plain)  # the stretch did move the levels
    lab_s, lab_b = (kornia.color.rgb_to_lab((v.float() / 255)[None])[0] for v in (stretched, both))
    assert float((lab_b[0] - lab_s[0]).abs().max()) < 1.0  # the stretched L*
    ratio = lab_b[1:, 20:].flatten(1).mean(1).norm() / lab_s[1:, 20:].flatten(1).mean(1).norm()  # the lit coral
    assert abs(float(ratio) - 1.5) < 0.05
    draws = {prepare_clean(frame, Augment(None, 40, False, saturation=(0.5, 2.0)), torch.Generator().manual_seed(k))[0]
             .float().std().item() for k in range(4)}
    assert len(draws) == 4  # a factor per draw
    for bad in ((1.5, 1.0), (-0.1, 1.0), "abc", (1.0, 5.0)):
        with pytest.raises(InvalidParameterError, match=re.escape("data.saturation must be [low, high] with 0 <= low <= high <= 4")):
            Augment(saturation=bad)


def test_optional_parameters_are_emitted_only_when_switched_on():
    from ruig.data import ParameterSampler, SamplerConfig

    off = ParameterSampler().sample(0, 0, 5, 2.0)
    # a subset: a parameter added later as optional is omitted too (docs/extending.md)
    assert {"medium_sigma", "medium_seed", "forward_scatter_px_per_m"} <= SamplerConfig().omitted_keys
    assert not SamplerConfig().omitted_keys & {"noise_shot", "wb_gains", "water"}
    on = ParameterSampler(SamplerConfig(medium_sigma=(0.1, 0.3))).sample(0, 0, 5, 2.0)
    assert 0.1 <= on["medium_sigma"] <= 0.3 and isinstance(on["medium_seed"], int)  # the seed goes with it
    assert "forward_scatter_px_per_m" not in on
    assert {k: v for k, v in on.items() if k not in ("medium_sigma", "medium_seed")} == off  # no other draw moved


def test_relative_exposure_keeps_each_scenes_brightness():
    # exposure_relative: the render's mean linear grey is the factor times its clean crop's,
    # so a dark scene stays dark and a bright one bright; the fixed target makes them equal
    def grey(x):
        m = srgb_to_linear(x).mean(dim=(1, 2))
        return float(0.299 * m[0] + 0.587 * m[1] + 0.114 * m[2])

    stages = Stages(noise=False, white_balance=False)
    frames = EmbeddedScenes(2, height=120, width=160)
    dark = RGBD((frames[0].rgb * 0.35).astype(np.uint8), frames[0].depth_m, frames[0].intrinsics, "dark")
    scenes = [dark, frames[1]]
    fixed = SamplerConfig(exposure_target=(0.15, 0.15), wb_log_sigma=0.0)
    relative = SamplerConfig(exposure_target=(1.3, 1.3), exposure_relative=True, wb_log_sigma=0.0)
    for cfg, want in ((fixed, lambda clean: 0.15), (relative, lambda clean: 1.3 * grey(clean))):
        ds = UnderwaterDataset(scenes, ParameterSampler(cfg), augment=Augment(None, 96, False), stages=stages,
                               fixed_params=True)
        for item in (ds[0], ds[1]):
            # the crop's grey from every 4th pixel; 8-bit levels: a few percent
            assert grey(item["degraded"]) == pytest.approx(want(item["clean"]), rel=0.05)
    items = [UnderwaterDataset(scenes, ParameterSampler(relative), augment=Augment(None, 96, False), stages=stages,
                               fixed_params=True)[i] for i in (0, 1)]
    assert grey(items[0]["degraded"]) < 0.5 * grey(items[1]["degraded"])


def test_mild_water_draws_shallow_clear_samples_and_changes_nothing_when_off():
    from ruig.data.sampling import ParameterSampler, SamplerConfig, c_at_550

    base = ParameterSampler(SamplerConfig())
    off = ParameterSampler(SamplerConfig(mild_prob=0.0))
    assert all(base.sample(3, 1, i, 2.5) == off.sample(3, 1, i, 2.5) for i in range(20))
    mild = ParameterSampler(SamplerConfig(mild_prob=1.0, mild_depth_m=(0.5, 2.0), mild_optical_depth=(0.02, 0.1)))
    for i in range(50):
        p = mild.sample(0, 0, i, 2.5)
        tau = p["range_scale"] * c_at_550(p["water"]) * 2.5  # the optical depth c(550) r of the median range
        assert 0.5 <= p["depth_m"] <= 2.0 and 0.02 - 1e-9 <= tau <= 0.1 + 1e-9, p
    share = ParameterSampler(SamplerConfig(mild_prob=0.3))
    n = sum(share.sample(0, 0, i, 2.5)["depth_m"] != base.sample(0, 0, i, 2.5)["depth_m"] for i in range(400))
    assert 80 <= n <= 160  # about 30 %
    with pytest.raises(Exception, match="mild_prob must be a probability"):
        SamplerConfig(mild_prob=1.5)
