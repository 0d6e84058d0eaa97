"""The compact restorer: its colour-transform network, photo sources with depth priors, the
classic model of the ablation, shipped safetensors weights and the real-pair benchmark."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from ruig.errors import InputFileError, InvalidParameterError
from ruig.lit import load_restorer
from ruig.lit.checkpoint import save_weights, shipped_weights
from ruig.lit.inference import restore_tensor
from ruig.nn import AffineRestorer
from ruig.nn.affine import work_shape
from ruig.render import render
from ruig.render.functional import RenderParams, Stages, constant_coefficient_model, linear_to_srgb, srgb_to_linear

BIN = Path(sys.executable).parent


def test_affine_restorer_starts_as_identity_and_applies_gains_in_linear_rgb():
    net = AffineRestorer(width=4, work_size=32)
    x = torch.rand(2, 3, 45, 77, generator=torch.Generator().manual_seed(0))
    assert torch.allclose(net(x), x, atol=1e-5)
    # A head that outputs log 2 on the red diagonal and 0.01 on the green offset everywhere.
    with torch.no_grad():
        net.head.bias[0] = math.log(2.0)  # channel 0 = row R, column R
        net.head.bias[7] = 0.01  # row G (4..7), column 3 = offset
    want = linear_to_srgb(srgb_to_linear(x) * torch.tensor([2.0, 1.0, 1.0]).view(1, 3, 1, 1)
                          + torch.tensor([0.0, 0.01, 0.0]).view(1, 3, 1, 1))
    assert torch.allclose(net(x), want, atol=1e-5)


def test_affine_restorer_cross_limit_bounds_or_removes_the_channel_mixing(tmp_path):
    from ruig.nn.registry import Restorer

    x = torch.rand(1, 3, 40, 48, generator=torch.Generator().manual_seed(3))
    nets = [AffineRestorer(width=4, work_size=32, cross_limit=c) for c in (None, 0.0, 0.1)]
    for net in nets[1:]:
        net.load_state_dict(nets[0].state_dict())  # the same weights and parameters
    with torch.no_grad():
        for net in nets:
            net.head.bias[0] = math.log(2.0)  # red gain 2
            net.head.bias[1] = 0.3  # red from green: a cross term
            net.head.bias[11] = 0.02  # blue offset
    lin = srgb_to_linear(x)
    base = lin * torch.tensor([2.0, 1.0, 1.0]).view(1, 3, 1, 1) + torch.tensor([0.0, 0.0, 0.02]).view(1, 3, 1, 1)
    mixed = base + torch.tensor([0.3, 0.0, 0.0]).view(1, 3, 1, 1) * lin[:, 1:2]
    torch.testing.assert_close(nets[0](x), linear_to_srgb(mixed.clamp(0, 1)), atol=1e-5, rtol=0)
    torch.testing.assert_close(nets[1](x), linear_to_srgb(base.clamp(0, 1)), atol=1e-5, rtol=0)
    c = nets[1].coefficients(x)[0, :, :3, 0, 0]
    assert torch.equal(c - torch.diag(torch.diagonal(c)), torch.zeros(3, 3))
    # bounded: 0.1 tanh(0.3 / 0.1) = 0.0995 for the red-from-green term, the rest unchanged
    bounded = base + 0.1 * math.tanh(3.0) * torch.tensor([1.0, 0.0, 0.0]).view(1, 3, 1, 1) * lin[:, 1:2]
    torch.testing.assert_close(nets[2](x), linear_to_srgb(bounded.clamp(0, 1)), atol=1e-5, rtol=0)
    assert "cross_limit=0," in repr(nets[1]) and "cross_limit=0.1" in repr(nets[2]) and "cross_limit" not in repr(nets[0])
    with pytest.raises(InvalidParameterError, match="cross_limit must be null or a number >= 0, got -1"):
        AffineRestorer(width=4, work_size=32, cross_limit=-1)
    # the setting travels with the weights
    spec = {"_target_": "ruig.nn.AffineRestorer", "width": 4, "work_size": 32, "cross_limit": 0.0}
    save_weights(Restorer(nets[1], spec=spec), tmp_path / "w.safetensors")
    back = load_restorer(tmp_path / "w.safetensors")
    assert back.net.cross_limit == 0.0
    torch.testing.assert_close(back(x), nets[1](x), atol=1e-6, rtol=0)


def test_affine_restorer_smooth_blurs_the_transforms_over_the_grid():
    x = torch.rand(1, 3, 64, 96, generator=torch.Generator().manual_seed(4))
    nets = [AffineRestorer(width=4, work_size=64, smooth=s) for s in (0.0, 2.0)]
    nets[1].load_state_dict(nets[0].state_dict())
    with torch.no_grad():  # a constant transform is left as it is
        for net in nets:
            net.head.bias[0] = math.log(1.5)
            net.head.bias[3] = 0.02
    torch.testing.assert_close(nets[1](x), nets[0](x), atol=1e-6, rtol=0)
    for net in nets:  # a transform that varies over the grid is smoothed, its mean kept
        torch.nn.init.normal_(net.head.weight, std=0.05, generator=torch.Generator().manual_seed(7))
    raw, smooth = (net.coefficients(x).detach() for net in nets)
    assert raw.shape == smooth.shape == (1, 3, 4, 16, 24)

    def roughness(c):
        return float((c[..., 1:, :] - c[..., :-1, :]).abs().mean() + (c[..., 1:] - c[..., :-1]).abs().mean())

    assert roughness(smooth) < 0.6 * roughness(raw)  # 0.46 here; 1 unsmoothed
    torch.testing.assert_close(smooth.mean((-2, -1)), raw.mean((-2, -1)), atol=0.01, rtol=0)
    assert "smooth=2" in repr(nets[1]) and "smooth" not in repr(nets[0])
    with pytest.raises(InvalidParameterError, match="smooth must be a number >= 0"):
        AffineRestorer(width=4, work_size=32, smooth=-1)


def test_affine_restorer_global_mixing_is_one_colour_transform_after_per_cell_gains(tmp_path):
    from ruig.nn.registry import Restorer

    x = torch.rand(2, 3, 40, 48, generator=torch.Generator().manual_seed(5))
    net = AffineRestorer(width=4, work_size=32, mixing="global")
    torch.testing.assert_close(net(x), x, atol=1e-5, rtol=0)  # starts as the identity
    with torch.no_grad():
        torch.nn.init.normal_(net.head.weight, std=0.05, generator=torch.Generator().manual_seed(8))
        net.head.bias[1] = 0.3  # a local cross term (red from green): ignored
        net.head.bias[0] = math.log(2.0)  # red gain 2
        net.head.bias[7] = 0.01  # green offset
        net.mix_head.bias.copy_(torch.tensor([0.1, 0.2, 0.0, 0.0, 0.0, -0.1, 0.05, 0.02, 0.0, 0.0, 0.0, -0.01]))
        torch.nn.init.normal_(net.mix_head.weight, std=0.01, generator=torch.Generator().manual_seed(9))
    seen = {}
    net.head.register_forward_hook(lambda mod, args, out: seen.update(d=out.detach().view(2, 3, 4, 8, 8)))
    with torch.no_grad():
        _, g = net.coefficients(x, with_global=True)
        t = net.mix_head(g).view(2, 3, 4)  # the image's 3x4: M = I + t[:, :, :3], m = t[:, :, 3]
        out = net(x)
    d = seen["d"]  # the head's raw output: gains exp(d_ii), offsets d_i3, cross terms d_ij unused
    gains = torch.stack([d[:, i, i] for i in range(3)], 1).exp()
    gains, offsets = (_upsampled(v[:, :, None, None], x.shape[-2:])[:, :, 0, 0] for v in (gains, d[:, :, 3]))
    step = gains * srgb_to_linear(x) + offsets  # per cell: a gain and an offset per channel
    assert float(gains[:, 0].mean()) > 1.8  # the red gain of 2 is there (with the weights' noise)
    mat = torch.eye(3) + t[:, :, :3]
    want = torch.einsum("bij,bjhw->bihw", mat, step) + t[:, :, 3, None, None]
    torch.testing.assert_close(out, linear_to_srgb(want.clamp(0, 1)), atol=2e-4, rtol=0)
    assert "mixing=global" in repr(net) and "mixing" not in repr(AffineRestorer(width=4, work_size=32))
    with pytest.raises(InvalidParameterError, match="mixing must be one of local, global, physics, got 'pixel'"):
        AffineRestorer(width=4, work_size=32, mixing="pixel")
    spec = {"_target_": "ruig.nn.AffineRestorer", "width": 4, "work_size": 32, "mixing": "global"}
    save_weights(Restorer(net, spec=spec), tmp_path / "w.safetensors")
    back = load_restorer(tmp_path / "w.safetensors")
    assert back.net.mixing == "global"
    torch.testing.assert_close(back(x), net(x), atol=1e-6, rtol=0)



def _softplus_inv(y):
    return torch.log(torch.expm1(torch.as_tensor(y, dtype=torch.float32)))


def test_affine_restorer_physics_mixing_inverts_the_revised_model_and_keeps_one_water_curve(tmp_path):
    from ruig.nn.registry import Restorer

    g = torch.Generator().manual_seed(3)
    x = torch.rand(2, 3, 40, 48, generator=g)
    torch.manual_seed(3)  # the network's own initial weights
    net = AffineRestorer(width=4, work_size=32, mixing="physics")
    torch.testing.assert_close(net(x), x, atol=1e-5, rtol=0)  # starts as the identity
    # The inverse with known water and ranges gives back the scene of a revised-model render.
    beta_d, b_inf, beta_b = torch.tensor([0.9, 0.25, 0.12]), torch.tensor([0.02, 0.15, 0.3]), torch.tensor([0.6, 0.4, 0.3])
    r = torch.rand(1, 1, 6, 6, generator=g) * 3
    scene = torch.rand(1, 3, 6, 6, generator=g)
    img = scene * torch.exp(-beta_d.view(1, 3, 1, 1) * r) + b_inf.view(1, 3, 1, 1) * (1 - torch.exp(-beta_b.view(1, 3, 1, 1) * r))
    d = torch.cat([_softplus_inv(r), torch.zeros_like(r)], 1)
    water = torch.cat([beta_d, b_inf, _softplus_inv(beta_b)])[None]
    t = AffineRestorer._water_inverse(d, water)  # (1, 3, 4, 6, 6)
    back = (t[:, :, :3] * img[:, None]).sum(2) + t[:, :, 3]
    torch.testing.assert_close(back, scene, atol=1e-4, rtol=1e-4)
    assert not t[:, :, :3].masked_select(~torch.eye(3, dtype=torch.bool)[None, :, :, None, None]).any()  # no cross terms
    # Whatever the head predicts, every cell's log-gains lie on the one line the water draws:
    # log g_c = beta_c r + s, so (log g_R - log g_G) / (log g_G - log g_B) is the same in all cells.
    with torch.no_grad():
        torch.nn.init.normal_(net.head.weight, std=0.5, generator=g)
        net.head.bias[0] = 0.5  # ranges near softplus(0.5) = 0.97, varying with the weights
        net.water_head.bias.copy_(water[0])
        coeffs = net.coefficients(x)
    logs = torch.stack([coeffs[:, c, c] for c in range(3)], 1).log()
    ratio = (logs[:, 0] - logs[:, 1]) / (logs[:, 1] - logs[:, 2])
    want = (beta_d[0] - beta_d[1]) / (beta_d[1] - beta_d[2])
    assert float(logs[:, 0].std()) > 0.01 and float(logs[:, 1].std()) > 0.002  # the cells do differ
    torch.testing.assert_close(ratio, torch.full_like(ratio, float(want)), atol=2e-3, rtol=2e-3)
    assert "mixing=physics" in repr(net)
    wb = AffineRestorer(width=4, work_size=32, mixing="physics", cross_limit=0.0)  # the image's 3x4: a white balance
    with torch.no_grad():
        torch.nn.init.normal_(wb.mix_head.weight, std=0.2, generator=g)
        wb.mix_head.bias.normal_(0, 0.2, generator=g)
        c = wb.coefficients(x)
    assert not c[:, :, :3].masked_select(~torch.eye(3, dtype=torch.bool)[None, :, :, None, None]).any()
    assert float(c[:, :, :3].diagonal(0, 1, 2).std()) > 0.05
    spec = {"_target_": "ruig.nn.AffineRestorer", "width": 4, "work_size": 32, "mixing": "physics"}
    save_weights(Restorer(net, spec=spec), tmp_path / "w.safetensors")
    restored = load_restorer(tmp_path / "w.safetensors")
    assert restored.net.mixing == "physics"
    torch.testing.assert_close(restored(x), net(x), atol=1e-6, rtol=0)


def test_affine_restorer_prebalance_starts_as_gray_world_and_composes_the_balance_into_its_transforms():
    from ruig.baselines import gray_world, gray_world_gains

    yy, xx = torch.meshgrid(torch.linspace(0, 1, 64), torch.linspace(0, 1, 96), indexing="ij")
    x = torch.stack([0.15 + 0.1 * xx, 0.4 + 0.3 * yy, 0.6 + 0.2 * xx * yy])[None]  # smooth, blue-green
    net = AffineRestorer(width=4, work_size=32, mixing="physics", prebalance=True)
    torch.testing.assert_close(net(x), gray_world(x), atol=3e-3, rtol=0)  # predicts nothing: gray world
    assert float((net(x) - x).abs().max()) > 0.1
    # With trained-looking heads, the transforms equal the plain network's on the balanced copy,
    # with the balance's gains in their columns.
    plain = AffineRestorer(width=4, work_size=32, mixing="physics")
    with torch.no_grad():
        for m in (net, plain):
            torch.manual_seed(1)
            for head in (m.head, m.mix_head, m.water_head):
                torch.nn.init.normal_(head.weight, std=0.05)
        plain.load_state_dict(net.state_dict())
        small = torch.nn.functional.interpolate(x, work_shape(64, 96, 32), mode="bilinear", antialias=True, align_corners=False)
        gains = gray_world_gains(srgb_to_linear(small))
        balanced = linear_to_srgb(srgb_to_linear(small) * gains)
        want = plain.coefficients(balanced)
        want[:, :, :3] *= gains.view(1, 1, 3, 1, 1)
        torch.testing.assert_close(net.coefficients(x), want, atol=1e-5, rtol=1e-5)
    assert "prebalance=1" in repr(net) and "prebalance" not in repr(plain)
    half = AffineRestorer(width=4, work_size=32, mixing="physics", prebalance=0.5)  # the gains' square roots
    torch.testing.assert_close(half(x), gray_world(x, 0.5), atol=3e-3, rtol=0)
    with pytest.raises(InvalidParameterError, match="prebalance must be a strength"):
        AffineRestorer(width=4, work_size=32, prebalance=1.5)
    with pytest.raises(InvalidParameterError, match=r"prebalance must be a strength in \[0, 1\] \(or true / false\), got 'yes'"):
        AffineRestorer(width=4, work_size=32, prebalance="yes")

def _upsampled(planes, size):
    """(B, C, 1, 1, h, w) planes upsampled bilinearly to ``size`` as the restorer upsamples its transforms."""
    b, c = planes.shape[:2]
    up = torch.nn.functional.interpolate(planes.flatten(1, 3), size=size, mode="bilinear", align_corners=False)
    return up.view(b, c, 1, 1, *size)


def test_affine_restorer_output_is_smooth_on_a_flat_image():
    """No checkerboard by construction: a flat image stays flat away from its border, for
    random weights (a transposed-convolution U-Net does not)."""
    torch.manual_seed(0)
    net = AffineRestorer(width=8, work_size=64)
    torch.nn.init.normal_(net.head.weight, 0, 0.05)
    flat = torch.full((1, 3, 256, 256), 0.4)
    with torch.no_grad():
        y = net(flat)[0, :, 32:-32, 32:-32]
    second_difference = (y[:, :, 2:] - 2 * y[:, :, 1:-1] + y[:, :, :-2]).abs().max()
    assert float(second_difference) < 2e-3
    assert float((y - 0.4).abs().max()) > 1e-3  # the weights do change the colour


def test_work_shape_keeps_aspect_and_multiples():
    assert work_shape(720, 1280, 128) == (128, 224)
    assert work_shape(512, 512, 128) == (128, 128)
    h, w = work_shape(10, 5000, 128)
    assert h % 16 == 0 and w == 512  # at most 4:1


def _photos(folder: Path, n: int = 6, size=(90, 120)) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(1)
    for i in range(n):
        Image.fromarray(rng.integers(0, 255, (*size, 3), dtype=np.uint8)).save(folder / f"p{i}.png")
    return folder


def test_photo_scenes_priors_are_deterministic_and_plausible(tmp_path):
    from ruig.data.photos import PhotoScenes, prior_range

    src = PhotoScenes([_photos(tmp_path / "ph")], variants=3, max_side=100)
    assert len(src) == 18
    a, b = src[4], src[4]
    assert a.depth_is_range and a.rgb.shape[:2] == a.depth_m.shape == (75, 100)
    assert np.array_equal(a.depth_m, b.depth_m) and a.name == "p1_v1"
    assert not np.array_equal(src[3].depth_m, src[4].depth_m)  # variants differ
    rng = np.random.default_rng(0)
    r, _ = prior_range(rng, (120, 160), "seabed")
    assert np.isfinite(r).all() and r.min() > 0.2
    # Looking down at a bottom: the lower rows are nearer than the upper ones.
    assert np.median(r[-10:]) < np.median(r[:10])
    r_full, _ = prior_range(np.random.default_rng(3), (120, 160), "wall", step=1)
    r_fast, _ = prior_range(np.random.default_rng(3), (120, 160), "wall")
    assert np.abs(r_fast - r_full).max() / r_full.max() < 0.02  # the coarse grid is a fair approximation
    with pytest.raises(InputFileError, match="no photographs"):
        PhotoScenes([tmp_path])


def test_mix_source_holds_out_every_tenth_frame(tmp_path):
    from ruig.data.splits import make_sources

    train, val, test = make_sources("mix", photo_dirs=[str(_photos(tmp_path / "ph", n=12))], variants=2)
    assert len(train) == 10 * 2 and len(val) == 2 and len(test) == 2
    held = {val[i].name.split("_")[0] for i in range(len(val))}
    names = sorted(f"p{i}" for i in range(12))  # p0, p1, p10, p11, p2, ...: sorted as strings
    assert held == {names[11], names[1]}  # every 10th, counted from the last
    assert not held & {train[i].name.split("_")[0] for i in range(len(train))}


def test_open_water_goes_to_the_far_range_of_underwater_photographs(tmp_path):
    from ruig.data.splits import make_sources
    from ruig.data.photos import PhotoScenes, open_water_mask

    # Smooth blue water above, a textured reddish reef below.
    rng = np.random.default_rng(4)
    rgb = np.empty((96, 128, 3), np.uint8)
    rgb[:48] = (20, 90, 170)
    rgb[48:] = np.clip(rng.normal((150, 90, 60), 45, (48, 128, 3)), 0, 255).astype(np.uint8)
    mask = open_water_mask(rgb)
    assert mask.shape == (96, 128) and float(mask[:36].min()) > 0.9 and float(mask[60:].max()) < 0.1
    # a smooth grey wall is no open water, nor is a smooth red one
    assert float(open_water_mask(np.full((64, 64, 3), 128, np.uint8)).max()) < 0.1
    assert float(open_water_mask(np.full((64, 64, 3), (180, 40, 30), np.uint8)).max()) < 0.1
    folder = tmp_path / "uw"
    folder.mkdir()
    Image.fromarray(rgb).save(folder / "reef.png")
    Image.fromarray(rgb[::-1].copy()).save(folder / "upside_down.png")  # held out for validation
    plain = PhotoScenes(files=[folder / "reef.png"], variants=4, max_side=128)
    water = PhotoScenes(files=[folder / "reef.png"], variants=4, max_side=128, open_water=True)
    for i in range(4):
        r0, r1 = plain[i].depth_m, water[i].depth_m
        far = max(float(r0.max()), 3.0 * float(np.median(r0)))
        np.testing.assert_allclose(r1[:30], far, rtol=0.02)  # the water: at the far range
        np.testing.assert_allclose(r1[66:], r0[66:], rtol=0.02)  # the reef: the prior's range
    train, val, _ = make_sources("mix", underwater_dirs=[str(folder)], open_water=True)
    assert train.datasets[0].open_water and val.datasets[0].open_water
    no_water, _, _ = make_sources("mix", underwater_dirs=[str(folder)])  # off by default
    assert not no_water.datasets[0].open_water


def test_classic_model_has_one_coefficient_for_both_terms():
    from ruig.optics import batch_optics, wideband

    clean = torch.full((1, 3, 4, 4), 0.5)
    params = RenderParams.plain(["III"], [5.0])
    w = wideband("III", 5.0, 5.0)  # spectral integration, independent of the lookup tables
    stages = Stages(classic=True, exposure=False, white_balance=False, noise=False, quantize=False, decode_srgb=False)
    for r in (0.0, 0.5, 2.0, 8.0, 40.0):
        out = render(clean, torch.full((1, 4, 4), r), params, stages)[0, :, 0, 0]
        t = torch.exp(-torch.tensor(w.beta_d) * r)
        want = 0.5 * torch.tensor(w.t_vertical) * t + torch.tensor(w.b_inf) * (1 - t)
        torch.testing.assert_close(out, want.float(), rtol=2e-3, atol=1e-5)  # the tables' accuracy
    optics = batch_optics(["III"], ["nikon_d90"], torch.tensor([5.0]))
    far = constant_coefficient_model(clean, torch.full((1, 4, 4), 1e3), optics, 0.0)
    assert float(far.abs().max()) < 1e-6  # no veil, and the direct signal is gone
    # In clear water the revised model's backscatter differs (beta_b != beta_d there).
    clear = RenderParams.plain(["I"], [5.0])
    r = torch.full((1, 4, 4), 1.0)
    revised = render(clean, r, clear, Stages(exposure=False, white_balance=False, noise=False, quantize=False,
                                             decode_srgb=False))
    classic = render(clean, r, clear, stages)
    assert float((revised - classic).abs().max()) > 1e-3
    with pytest.raises(InvalidParameterError, match="does not combine"):
        render(clean, r, clear, Stages(classic=True, reflectance=True))


def _affine_ckpt(tmp_path) -> Path:
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    from ruig.lit.train import train

    GlobalHydra.instance().clear()
    with initialize_config_module(config_module="ruig.conf", version_base="1.3"):
        cfg = compose("train", overrides=[f"paths.output_dir={tmp_path}", "experiment=smoke", "model=affine",
                                          "model.net.width=4", "model.net.work_size=32", "train_steps=4",
                                          "callbacks.progress_bar=null", "logger=none"])
    train(cfg)
    return tmp_path / "checkpoints" / "last.ckpt"


@pytest.mark.slow
def test_affine_training_export_and_reload(tmp_path):
    ckpt = _affine_ckpt(tmp_path / "run")
    model = load_restorer(ckpt)
    assert model.whole_image and model.spec == {"_target_": "ruig.nn.AffineRestorer", "width": 4, "work_size": 32,
                                                "cross_limit": None, "smooth": 0.0, "mixing": "local", "prebalance": 0.0}  # conf/model/affine.yaml's
    state = torch.load(ckpt, weights_only=True)
    assert not any(k.startswith("discriminator.") for k in state["state_dict"])
    assert state["global_step"] == 4  # one optimizer step per batch (a GAN counts two)
    assert json.loads((tmp_path / "run" / "metrics.json").read_text())["batches_trained"] == 4
    out = tmp_path / "w.safetensors"
    res = subprocess.run([str(BIN / "ruig-export"), f"ckpt_path={ckpt}", f"output={out}"], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-1500:]
    again = load_restorer(out)
    x = torch.rand(3, 70, 90)
    assert torch.equal(restore_tensor(model, x), restore_tensor(again, x))
    (tmp_path / "bad.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(InputFileError, match="bad.safetensors.*corrupt or not a safetensors"):
        load_restorer(tmp_path / "bad.safetensors")
    from safetensors.torch import save_file

    save_file({"x": torch.zeros(2)}, str(tmp_path / "other.safetensors"))
    with pytest.raises(InputFileError, match="not RUIG restorer weights"):
        load_restorer(tmp_path / "other.safetensors")
    res = subprocess.run([str(BIN / "ruig-restore"), f"ckpt_path={tmp_path / 'other.safetensors'}",
                          f"input={_photos(tmp_path / 'imgs', n=1)}", f"output={tmp_path / 'o'}"], capture_output=True, text=True, timeout=120)
    assert res.returncode != 0 and "not RUIG restorer weights" in res.stderr.strip().splitlines()[-1]
    save_weights(model, tmp_path / "again.safetensors")
    assert (tmp_path / "again.safetensors").stat().st_size < 1_000_000


@pytest.mark.slow
def test_shipped_restorer_is_small_and_used_by_default(tmp_path):
    path = shipped_weights()
    assert path.stat().st_size <= 12 * 2**20
    card = (path.parent / "MODEL_CARD.md").read_text()
    assert "ruig-train experiment=restorer" in card
    model = load_restorer()
    assert model.whole_image
    src = tmp_path / "in"
    src.mkdir()
    rng = np.random.default_rng(0)
    greenish = (rng.random((60, 80, 3)) * [0.2, 0.6, 0.5] * 255).astype(np.uint8)
    Image.fromarray(greenish).save(src / "a.png")
    res = subprocess.run([str(BIN / "ruig-restore"), f"input={src}", f"output={tmp_path / 'out'}"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-1500:]
    out = np.asarray(Image.open(tmp_path / "out" / "a.png"))
    assert out.shape == greenish.shape
    # The restorer moves a green-cast image towards neutral: red up relative to green.
    assert out[..., 0].mean() / out[..., 1].mean() > greenish[..., 0].mean() / greenish[..., 1].mean()


def _pairs(folder: Path, n: int = 3) -> Path:
    folder.mkdir(parents=True)
    rng = np.random.default_rng(2)
    for i in range(n):
        ref = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
        cast = (ref * np.array([0.3, 0.9, 0.8])).astype(np.uint8)
        Image.fromarray(cast).save(folder / f"x_{i}_input.png")
        Image.fromarray(ref).save(folder / f"x_{i}_reference.png")
    return folder


@pytest.mark.slow
def test_real_pairs_report_full_reference_metrics_scenes_and_grid(tmp_path):
    from ruig.evaluate import ciede2000, read_scenes

    img = torch.rand(3, 16, 16)
    assert ciede2000(img, img) == 0.0
    grey = torch.full((3, 8, 8), 0.5)
    assert ciede2000(grey, grey * 0 + torch.tensor([0.6, 0.5, 0.5]).view(3, 1, 1)) > 1.0
    pairs = _pairs(tmp_path / "pairs")
    Image.fromarray(np.full((48, 64, 3), 90, np.uint8)).save(pairs / "lonely.png")  # no reference
    scenes = tmp_path / "scenes.csv"
    scenes.write_text("# name,scene\nx_0,clipA\nx_1,clipA\n")
    assert read_scenes(str(scenes)) == {"x_0": "clipA", "x_1": "clipA"}
    out = tmp_path / "ev"
    res = subprocess.run([str(BIN / "ruig-evaluate"), "synthetic.enabled=false", f"real.input={pairs}",
                          "real.eval_size=null", "real.no_reference_metrics=false", f"real.scenes={scenes}",
                          f"output_dir={out}"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-1500:]
    results = json.loads((out / "results.json").read_text())["real"]
    assert results["resolution"] == "native"
    mean = results["mean"]
    assert {"PSNR", "SSIM", "CIEDE2000"} <= set(mean["input"]) and "UIQM[paper]" not in mean["input"]
    # Gray world removes a pure channel-gain cast (almost) exactly: far better than the input.
    assert mean["gray_world"]["CIEDE2000"] < mean["input"]["CIEDE2000"] - 5
    assert mean["gray_world"]["PSNR"] > mean["input"]["PSNR"] + 3
    # Chroma and L* spread of the input against its reference (lab_statistics is checked on
    # known colours in its own test): the mean of the per-pair ratios, output over reference.
    import kornia

    from ruig.metrics.common import lab_statistics

    def stats(path):
        return lab_statistics(kornia.color.rgb_to_lab(torch.from_numpy(np.array(Image.open(path))).permute(2, 0, 1)[None] / 255))[0]

    want = torch.stack([stats(pairs / f"x_{i}_input.png") / stats(pairs / f"x_{i}_reference.png") for i in range(3)]).mean(0)
    got = (mean["input"]["chroma_vs_reference"], mean["input"]["contrast_vs_reference"])
    assert got == pytest.approx(want.tolist(), rel=1e-5) and got[0] < 0.95  # the cast input is less colourful
    assert len(results["images"]) == 4
    assert set(results["scenes"]["per_scene"]) == {"clipA", "x_2"}  # scenes of photographs with references
    assert results["scenes"]["per_scene"]["clipA"]["n"] == 2
    grid = Image.open(out / "real_pairs_grid.png")
    # input, 3 baselines, the shipped restorer (no ckpt_path), reference
    assert grid.height == 3 * 256 and grid.width == 6 * round(64 * 256 / 48)
    assert "model" in mean
    scenes.write_text("x_0 clipA\n")
    res = subprocess.run([str(BIN / "ruig-evaluate"), "synthetic.enabled=false", f"real.input={pairs}",
                          f"real.scenes={scenes}", f"output_dir={out}"], capture_output=True, text=True, timeout=300)
    assert res.returncode != 0 and "line 1: expected `name,scene`" in res.stderr.strip().splitlines()[-1]


def test_transforms_applied_in_bands_equal_one_whole_upsampling():
    """Large photographs are processed in bands of rows (bounded memory): the result must be
    the same bilinear upsampling as one F.interpolate of the whole image."""
    torch.manual_seed(1)
    net = AffineRestorer(width=4, work_size=32)
    torch.nn.init.normal_(net.head.weight, 0, 0.1)
    x = torch.rand(2, 3, 61, 97)
    with torch.no_grad():
        c = net.coefficients(x)
        whole = torch.nn.functional.interpolate(c.flatten(1, 2), (61, 97), mode="bilinear", align_corners=False)
        whole = whole.view(2, 3, 4, 61, 97)
        want = linear_to_srgb(((whole[:, :, :3] * srgb_to_linear(x)[:, None]).sum(2) + whole[:, :, 3]).clamp(0, 1))
        net.band_pixels = 97 * 5  # 13 bands, the last one short
        got = net.apply_coefficients(x, c)
    torch.testing.assert_close(got, want, rtol=0, atol=1e-5)
    assert float((got - x).abs().max()) > 1e-2  # the transforms are not the identity


AFFINE_SMALL = {"_target_": "ruig.nn.AffineRestorer", "width": 8, "work_size": 32}


def test_pixel_losses_are_the_named_terms_with_their_weights():
    from ruig.lit.losses import check_losses, pixel_loss

    gen = torch.Generator().manual_seed(4)
    y = torch.rand(2, 3, 32, 32, generator=gen)
    fake = (y + 0.1 * torch.randn(2, 3, 32, 32, generator=gen)).clamp(0, 1)
    weights = check_losses({"l1": 1.0, "ssim": 0.5, "lab": 2.0, "stats": 0.0})
    assert weights == {"l1": 1.0, "ssim": 0.5, "lab": 2.0}  # a zero weight drops its term
    loss, parts = pixel_loss(weights, fake, y)
    import kornia

    lab = (kornia.color.rgb_to_lab(fake) - kornia.color.rgb_to_lab(y)).abs().mean() / 100
    torch.testing.assert_close(parts["loss_lab"], lab)
    torch.testing.assert_close(parts["loss_l1"], (fake - y).abs().mean())
    torch.testing.assert_close(loss, parts["loss_l1"] + 0.5 * parts["loss_ssim"] + 2.0 * lab)
    assert float(parts["loss_lab"]) > 0.01  # the noise is a visible colour error
    assert float(pixel_loss(weights, y, y)[1]["loss_lab"]) == 0.0
    assert sorted(pixel_loss({"l1": 1.0}, fake, y)[1]) == ["loss_l1"]
    for bad, message in (({"l2": 1.0}, "unknown term 'l2'"), ({"l1": -1.0}, "model.losses.l1 must be a weight >= 0"),
                         ({"l1": 0.0}, "every weight is 0"), ({"l1": "x"}, "must be a weight")):
        with pytest.raises(InvalidParameterError, match=re.escape(message)):
            check_losses(bad)


def test_lab_statistics_known_colours_and_the_stats_loss():
    import kornia

    from ruig.lit.losses import pixel_loss
    from ruig.metrics.common import lab_statistics

    red = torch.zeros(1, 3, 8, 8)
    red[:, 0] = 1.0
    grey = torch.full((1, 3, 8, 8), 0.5)
    halves = torch.zeros(1, 3, 8, 8)
    halves[..., 4:] = 1.0  # black and white halves: L* 0 and 100
    stats = lab_statistics(kornia.color.rgb_to_lab(torch.cat([red, grey, halves])))
    # sRGB red in CIELab (D65): L* 53.24, a* 80.09, b* 67.20, so C*ab 104.55
    assert float(stats[0, 0]) == pytest.approx(math.hypot(80.09, 67.20), abs=0.05)
    assert float(stats[1, 0]) < 0.01 and float(stats[0, 1]) < 1e-3 and float(stats[1, 1]) < 1e-3
    assert float(stats[2, 1]) == pytest.approx(50 * math.sqrt(64 / 63), rel=1e-4)  # unbiased std of 32 x 0, 32 x 100
    # the loss: zero for the target itself, and the per-image difference for a flattened copy
    y = torch.rand(2, 3, 32, 32, generator=torch.Generator().manual_seed(5))
    flat = 0.5 + 0.5 * (y - 0.5)  # half the contrast and chroma
    loss, parts = pixel_loss({"l1": 1.0, "stats": 3.0}, flat.requires_grad_(), y)
    want = (lab_statistics(kornia.color.rgb_to_lab(flat)) - lab_statistics(kornia.color.rgb_to_lab(y))).abs().mean() / 100
    torch.testing.assert_close(parts["loss_stats"], want)
    assert float(parts["loss_stats"].detach()) > 0.05
    torch.testing.assert_close(loss, parts["loss_l1"] + 3.0 * want)
    loss.backward()
    assert torch.isfinite(flat.grad).all() and float(flat.grad.abs().sum()) > 0
    assert float(pixel_loss({"stats": 1.0}, y, y)[1]["loss_stats"]) == 0.0


def test_the_colours_term_ignores_a_uniform_cast_and_scores_colours_drawn_towards_grey():
    import kornia

    from ruig.lit.losses import colours, lab

    y = 0.2 + 0.6 * torch.rand(2, 3, 16, 16, generator=torch.Generator().manual_seed(2))
    lab_y = kornia.color.rgb_to_lab(y)
    cast = kornia.color.lab_to_rgb(lab_y + torch.tensor([0.0, 6.0, -4.0]).view(1, 3, 1, 1))  # a* +6, b* -4 everywhere
    assert float(cast.min()) > 0 and float(cast.max()) < 1  # still in gamut: the shift is exact
    assert float(lab(cast, y)) == pytest.approx(10 / 3 / 100, rel=0.02)  # the CIELab L1 sees the cast ...
    assert float(colours(cast, y)) < 2e-4  # ... this term does not
    # halving every pixel's a*, b* about the image's mean: the term is half of the mean |a*b* - mean|
    ab = lab_y[:, 1:]
    mean = ab.mean((-2, -1), keepdim=True)
    grey = kornia.color.lab_to_rgb(torch.cat([lab_y[:, :1], mean + 0.5 * (ab - mean)], 1))
    want = 0.5 * (ab - mean).abs().mean() / 100
    assert float(colours(grey, y)) == pytest.approx(float(want), rel=0.02)
    assert float(colours(y, y)) == 0.0
    # pixel_loss converts to CIELab once for all the CIELab terms: the same values as each alone
    from ruig.lit.losses import l1, pixel_loss, stats

    total, parts = pixel_loss({"l1": 1.0, "lab": 0.5, "stats": 2.0, "colours": 3.0}, grey, y)
    alone = {"l1": l1(grey, y), "lab": lab(grey, y), "stats": stats(grey, y), "colours": colours(grey, y)}
    for name, value in alone.items():
        torch.testing.assert_close(parts[f"loss_{name}"], value)
    torch.testing.assert_close(total, alone["l1"] + 0.5 * alone["lab"] + 2.0 * alone["stats"] + 3.0 * alone["colours"])


def test_the_module_builds_what_its_settings_name_and_refuses_mismatches():
    from ruig.lit.module import RestorerModule
    from ruig.nn import AffineRestorer, PatchDiscriminator, UNetGenerator

    reg = RestorerModule(net=AFFINE_SMALL, losses={"l1": 1.0},
                         optimizer={"_target_": "torch.optim.SGD", "lr": 0.1, "momentum": 0.5})
    assert isinstance(reg.net, AffineRestorer) and reg.discriminator is None and reg.optimizers_per_batch == 1
    (opt,), _ = reg.configure_optimizers()
    assert isinstance(opt, torch.optim.SGD) and opt.defaults["lr"] == 0.1 and opt.defaults["momentum"] == 0.5
    assert reg.hparams["net"] == AFFINE_SMALL  # stored as its plain settings
    gan = RestorerModule(net={"_target_": "ruig.nn.UNetGenerator", "num_downs": 3, "ngf": 4},
                         discriminator={"_target_": "ruig.nn.PatchDiscriminator", "ndf": 4, "n_layers": 1},
                         losses={"gan": 1.0, "l1": 100.0})
    assert isinstance(gan.net, UNetGenerator) and isinstance(gan.discriminator, PatchDiscriminator)
    assert gan.optimizers_per_batch == 2 and gan.downsample_factor == 8 and not gan.whole_image
    # [0, 1] in and out whatever range the network works in: a U-Net that outputs Tanh's 0 gives 0.5
    torch.nn.init.zeros_(gan.net.ups[-1][1].weight)
    torch.nn.init.zeros_(gan.net.ups[-1][1].bias)
    torch.testing.assert_close(gan(torch.rand(1, 3, 16, 16)), torch.full((1, 3, 16, 16), 0.5))
    for kwargs, message in (
            ({"net": AFFINE_SMALL, "losses": {"l1": 1.0, "gan": 1.0}}, "model.losses.gan and model.discriminator go together"),
            ({"net": {"_target_": "os.system", "command": "true"}, "losses": {"l1": 1.0}}, "unknown network 'os.system'"),
            ({"net": {**AFFINE_SMALL, "depth": 3}, "losses": {"l1": 1.0}}, "settings not understood by ruig.nn.AffineRestorer: ['depth']"),
            ({"net": {"_target_": "ruig.nn.UNetGenerator", "num_downs": 3, "ngf": 4}, "losses": {"veil": 1.0, "l1": 1.0}},
             "model.losses.veil needs a network with a global branch"),
            ({"net": {"_target_": "ruig.nn.UNetGenerator", "num_downs": 3, "ngf": 4}, "losses": {"l1": 1.0},
              "noiseless_loss": True}, "model.noiseless_loss needs a restorer that predicts colour transforms")):
        with pytest.raises(InvalidParameterError, match=re.escape(message)):
            RestorerModule(**kwargs)


def test_veil_colour_is_the_open_water_of_the_render_and_an_auxiliary_target(tmp_path):
    from ruig.data import ParameterSampler, SamplerConfig
    from ruig.data.dataset import veil_of
    from ruig.lit.module import RestorerModule

    # The right half of each frame is far beyond every table (open water): its pixels in the
    # render, with exposure and white-balance errors but no noise, are the veil colour.
    sampler = ParameterSampler(SamplerConfig(wb_log_sigma=0.3))
    # near half: one colour per frame, so the 4 x 4 subsample that veil_of takes the exposure's
    # mean from is the frame's exact mean
    colours = (torch.rand(3, 3, 1, 1, generator=torch.Generator().manual_seed(2)) * 255).to(torch.uint8)
    levels = colours.expand(3, 3, 32, 32).contiguous()
    rng = torch.full((3, 32, 32), 2.0)
    rng[:, :, 16:] = 5000.0
    params = [sampler.sample(0, 0, i, 2.0) for i in range(3)]
    stages = Stages(noise=False, quantize=False)
    out = render(levels, rng, RenderParams.collate(params), stages, backend="torch")
    veil = veil_of(levels, rng, params, stages)
    torch.testing.assert_close(veil, out[..., 16:].mean(dim=(2, 3)), rtol=0, atol=1e-5)
    # the auxiliary loss: L1 of the head's sigmoid against it, added with its weight; the head
    # is not part of the exported weights
    net = {"_target_": "ruig.nn.AffineRestorer", "width": 4, "work_size": 32}
    model = RestorerModule(net=net, losses={"l1": 1.0, "veil": 2.0})
    assert model.wants_veil and not RestorerModule(net=net, losses={"l1": 1.0}).wants_veil
    coeffs, g = model.net.coefficients(out, with_global=True)
    assert g.shape == (3, 32) and torch.equal(coeffs, model.net.coefficients(out))
    want = torch.nn.functional.l1_loss(torch.sigmoid(model.veil_head(g)), veil)
    assert float(want) > 0.01
    save_weights(model, tmp_path / "w.safetensors")
    from safetensors import safe_open

    with safe_open(str(tmp_path / "w.safetensors"), "pt") as f:
        assert not any("veil" in k for k in f.keys())
        assert json.loads(f.metadata()["net"]) == net  # the network's own settings, nothing else
    assert sorted(n for n, _ in load_restorer(tmp_path / "w.safetensors").named_children()) == ["net"]


def test_noiseless_loss_scores_the_inputs_transforms_on_the_render_without_noise():
    from ruig.data import ParameterSampler, SamplerConfig
    from ruig.data.dataset import Augment, UnderwaterDataset, collate, noiseless_stages
    from ruig.data.sources import RGBD
    from ruig.lit.module import RestorerModule

    stages = Stages()
    assert noiseless_stages(stages) == Stages(noise=False, quantize=False)
    g = torch.Generator().manual_seed(5)
    frames = [RGBD((torch.rand(40, 40, 3, generator=g) * 255).to(torch.uint8).numpy(), np.full((40, 40), 3.0, np.float32),
                   (40.0, 40.0, 20.0, 20.0), f"f{i}") for i in range(2)]
    sampler = ParameterSampler(SamplerConfig(noise_shot=(0.002, 0.002), noise_read=(0.004, 0.004)))
    augment = Augment(load_size=None, crop_size=32, flip=False)
    data = UnderwaterDataset(frames, sampler, stages=stages, augment=augment, with_noiseless=True, backend="torch")
    batch = collate([data[0], data[1]])
    # the same render with a perfect sensor: same exposure and balance, no noise, not quantised
    want = render((batch["clean"] * 255).round().to(torch.uint8), batch["range_m"],
                  RenderParams.collate(batch["params"]), Stages(noise=False, quantize=False), backend="torch")
    torch.testing.assert_close(batch["noiseless"], want, rtol=0, atol=1e-6)
    noise = batch["degraded"] - batch["noiseless"]
    assert 0.003 < float(noise.std()) < 0.05 and abs(float(noise.mean())) < 0.002
    assert "noiseless" not in UnderwaterDataset(frames, sampler, stages=stages, augment=augment, backend="torch")[0]
    # the loss applies the transforms read from the noisy input to the noise-free render
    net = {"_target_": "ruig.nn.AffineRestorer", "width": 4, "work_size": 32}
    model = RestorerModule(net=net, losses={"l1": 1.0}, noiseless_loss=True)
    plain = RestorerModule(net=net, losses={"l1": 1.0})
    assert model.wants_noiseless and not plain.wants_noiseless
    for p in model.net.head.parameters():  # a transform other than the identity
        torch.nn.init.normal_(p, std=0.05, generator=torch.Generator().manual_seed(1))
    plain.net.load_state_dict(model.net.state_dict())
    coeffs = model.net.coefficients(batch["degraded"])
    loss, parts = model.generator_loss(batch)
    expect = (model.net.apply_coefficients(batch["noiseless"], coeffs) - batch["clean"]).abs().mean()
    torch.testing.assert_close(loss, expect)
    other, _ = plain.generator_loss(batch)  # the plain loss scores the noisy input's restoration
    torch.testing.assert_close(other, (model.net(batch["degraded"]) - batch["clean"]).abs().mean())
    assert abs(float(other.detach()) - float(loss.detach())) > 1e-4


def test_module_apply_is_torchs_on_the_shipped_restorer():
    # nn.Module.apply(fn) must work (it was shadowed by the colour-transform method)
    from ruig.lit import load_restorer

    seen = []
    model = load_restorer()
    assert model.apply(lambda m: seen.append(type(m).__name__)) is model
    assert "AffineRestorer" in seen and "Conv2d" in seen
