"""ONNX export of a real checkpoint, checked against PyTorch with onnxruntime."""

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch

from ruig.errors import InputFileError, InvalidParameterError, RUIGError
from ruig.lit import load_restorer

EXE = str(Path(sys.executable).parent / "ruig-export")


@pytest.mark.slow
def test_export_dynamic_sizes_match_torch(tmp_path, smoke_ckpt):
    out = tmp_path / "restorer.onnx"
    res = subprocess.run([EXE, f"ckpt_path={smoke_ckpt}", f"output={out}"], capture_output=True, text=True, timeout=180)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "max |onnxruntime - torch|" in res.stdout
    session = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    model = load_restorer(smoke_ckpt)
    for shape in ((1, 3, 64, 128), (3, 3, 192, 64)):
        x = torch.rand(*shape, generator=torch.Generator().manual_seed(1))
        with torch.no_grad():
            expected = model(x).numpy()
        assert np.abs(session.run(None, {"degraded": x.numpy()})[0] - expected).max() < 1e-4


def test_export_bad_output_name(tmp_path, smoke_ckpt):
    from conftest import run_cli

    res = run_cli("ruig-export", f"ckpt_path={smoke_ckpt}", f"output={tmp_path / 'model.pt'}")
    assert res.returncode == 2 and "output must end in .onnx" in res.stderr.strip().splitlines()[-1]
    assert not (tmp_path / "model.pt").exists()


def test_float16_weights_are_half_the_file_and_load_as_float32(tmp_path, smoke_ckpt):
    from safetensors import safe_open

    from conftest import run_cli
    from ruig.cli.export import export_safetensors

    full = export_safetensors(smoke_ckpt, tmp_path / "full.safetensors")
    half = export_safetensors(smoke_ckpt, tmp_path / "half.safetensors", "float16")
    assert 0.45 < half["bytes"] / full["bytes"] < 0.55 and 0 < half["max_abs_diff"] <= 1e-3
    with safe_open(str(tmp_path / "half.safetensors"), "pt") as f:
        dtypes = {f.get_tensor(k).dtype for k in f.keys()}
    assert torch.float16 in dtypes and not dtypes & {torch.float32, torch.float64}  # counters stay integers
    model = load_restorer(tmp_path / "half.safetensors")
    assert {p.dtype for p in model.parameters()} == {torch.float32}
    x = torch.rand(1, 3, 64, 128, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        assert float((model(x) - load_restorer(smoke_ckpt)(x)).abs().max()) <= 1e-3
    with pytest.raises(InvalidParameterError, match="precision must be one of float32, float16, got 'bfloat16'"):
        export_safetensors(smoke_ckpt, tmp_path / "x.safetensors", "bfloat16")
    res = run_cli("ruig-export", f"ckpt_path={smoke_ckpt}", f"output={tmp_path / 'm.onnx'}", "precision=float16")
    assert res.returncode == 2 and "the ONNX export is float32" in res.stderr and not (tmp_path / "m.onnx").exists()
    assert not (tmp_path / "x.safetensors").exists()


def _unet_checkpoint(tmp_path, num_downs):
    """A real Lightning checkpoint of a small U-Net with ``num_downs`` levels (untrained)."""
    import lightning as L

    from ruig.lit.module import RestorerModule

    model = RestorerModule(net={"_target_": "ruig.nn.UNetGenerator", "num_downs": num_downs, "ngf": 4},
                           losses={"l1": 1.0})
    trainer = L.Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False)
    trainer.strategy.connect(model)
    path = tmp_path / f"unet{num_downs}.ckpt"
    trainer.save_checkpoint(path)
    return path


@pytest.mark.slow
def test_export_of_a_deep_unet_checks_with_an_input_it_accepts_before_writing(tmp_path):
    # num_downs=7 needs sides that are multiples of 128: the old check fed 64x96 after the
    # file was written. Now the export succeeds; and a failing check leaves the old file.
    ckpt = _unet_checkpoint(tmp_path, 7)
    out = tmp_path / "w.safetensors"
    from conftest import run_cli

    res = run_cli("ruig-export", f"ckpt_path={ckpt}", f"output={out}")
    assert res.returncode == 0, res.stderr[-2000:]
    assert load_restorer(out).downsample_factor == 128
    from ruig.cli import export as export_cli

    out.write_bytes(b"previous")
    export_cli.MAX_EXPORT_DIFF, keep = -1.0, export_cli.MAX_EXPORT_DIFF  # no difference passes: the check fails
    try:
        for target in (out, tmp_path / "w.onnx"):
            if target.suffix == ".onnx":
                target.write_bytes(b"previous")
            with pytest.raises(RUIGError, match="differs from the checkpoint"):
                (export_cli.export_safetensors(ckpt, target) if target.suffix == ".safetensors"
                 else export_cli.export_onnx(ckpt, target))
            assert target.read_bytes() == b"previous"
    finally:
        export_cli.MAX_EXPORT_DIFF = keep
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []  # no temporaries left


def test_a_tiny_header_cannot_make_the_loader_build_a_huge_network(tmp_path):
    # 200 bytes that claim ngf=2048 (an 8 GB U-Net) are refused before anything is built,
    # and so are stored shapes that do not match the settings, a network off the allow-list,
    # and the same in the flat settings of an earlier version's header.
    import json

    from safetensors.torch import save_file

    from ruig.lit.checkpoint import LEGACY_WEIGHTS_KIND, WEIGHTS_KIND

    unet, affine = "ruig.nn.UNetGenerator", "ruig.nn.AffineRestorer"
    cases = [({"_target_": unet, "ngf": 2048}, "ngf=2048 is outside [1, 1024]"),
             ({"_target_": affine, "width": 8, "work_size": 10 ** 9}, "work_size=1000000000 is outside"),
             ({"_target_": affine, "width": 512}, "weights do not fit the stored architecture"),
             ({"_target_": "builtins.eval", "source": "1"}, "unknown network 'builtins.eval'"),
             ({"_target_": affine, "width": True}, "width=True is outside"),
             ({"width": 8}, "must be a mapping with a _target_")]
    legacy = [({"ngf": 2048}, "ngf=2048 is outside [1, 1024]"),
              ({"generator": "affine", "width": 8, "work_size": 10 ** 9}, "work_size=1000000000 is outside")]
    for meta, message in ([({"ruig_kind": WEIGHTS_KIND, "net": json.dumps(spec)}, m) for spec, m in cases]
                          + [({"ruig_kind": LEGACY_WEIGHTS_KIND, "hyper_parameters": json.dumps(hp)}, m)
                             for hp, m in legacy]):
        path = tmp_path / "bomb.safetensors"
        save_file({"enc.0.0.weight": torch.zeros(8, 3, 3, 3)}, str(path), metadata=meta)
        with pytest.raises(InputFileError, match=re.escape(message)):
            load_restorer(path)


def test_weights_of_an_earlier_version_load_as_they_did(tmp_path):
    # the header form written before the network became its own setting (flat module
    # hyperparameters, pix2pix keys included) still loads, to the same network
    import json

    from safetensors.torch import save_file

    from ruig.lit.checkpoint import LEGACY_WEIGHTS_KIND, save_weights
    from ruig.nn import AffineRestorer, Restorer

    torch.manual_seed(5)
    net = AffineRestorer(width=48, work_size=128)  # the restorer shipped then (local mixing)
    for p in net.parameters():  # weights away from the identity start, so outputs differ
        p.data.add_(0.02 * torch.randn_like(p))
    old, new = tmp_path / "old.safetensors", tmp_path / "new.safetensors"
    hp = {"generator": "affine", "width": 48, "work_size": 128, "num_downs": 8, "ngf": 64, "gan_mode": "vanilla",
          "lambda_gan": 0.0}  # its settings, as then written
    save_file({k: v.contiguous() for k, v in net.state_dict().items()}, str(old),
              metadata={"ruig_kind": LEGACY_WEIGHTS_KIND, "hyper_parameters": json.dumps(hp)})
    save_weights(Restorer(net, {"_target_": "ruig.nn.AffineRestorer", "width": 48, "work_size": 128}), new)
    then, now = load_restorer(old), load_restorer(new)
    assert then.spec == now.spec == {"_target_": "ruig.nn.AffineRestorer", "width": 48, "work_size": 128}
    x = torch.rand(1, 3, 40, 56, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        out = then(x)
        assert torch.equal(out, now(x)) and (out - x).abs().max() > 1e-3


def test_save_weights_refuses_a_restorer_without_its_settings(tmp_path):
    from ruig.lit.checkpoint import save_weights
    from ruig.nn import AffineRestorer, Restorer

    with pytest.raises(InvalidParameterError, match="needs the network's settings"):
        save_weights(Restorer(AffineRestorer(width=4, work_size=32)), tmp_path / "w.safetensors")
    assert not (tmp_path / "w.safetensors").exists()


def test_export_changes_settings_that_keep_the_weights(tmp_path):
    from conftest import run_cli
    from ruig.lit.checkpoint import save_weights
    from ruig.nn import AffineRestorer, Restorer

    spec = {"_target_": "ruig.nn.AffineRestorer", "width": 4, "work_size": 32}
    net = AffineRestorer(width=4, work_size=32)
    torch.nn.init.normal_(net.head.weight, std=0.05, generator=torch.Generator().manual_seed(0))
    src = save_weights(Restorer(net, spec=spec), tmp_path / "src.safetensors")
    res = run_cli("ruig-export", f"ckpt_path={src}", f"output={tmp_path / 'smooth.safetensors'}", "+net.smooth=2")
    assert res.returncode == 0, res.stderr
    smooth = load_restorer(tmp_path / "smooth.safetensors")
    assert smooth.spec == {**spec, "smooth": 2}
    want = AffineRestorer(width=4, work_size=32, smooth=2.0)
    want.load_state_dict(net.state_dict())
    x = torch.rand(1, 3, 64, 96, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        torch.testing.assert_close(smooth(x), want(x), atol=1e-6, rtol=0)
        assert float((smooth(x) - net(x)).abs().max()) > 1e-4
    # a setting that changes the weights is refused, nothing written
    res = run_cli("ruig-export", f"ckpt_path={src}", f"output={tmp_path / 'wide.safetensors'}", "+net.width=8")
    assert res.returncode == 2 and "change the network's weights" in res.stderr.strip().splitlines()[-1]
    assert not (tmp_path / "wide.safetensors").exists()
