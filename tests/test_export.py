"""ONNX export of a real checkpoint, checked against PyTorch with onnxruntime."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch

from ruig.lit import load_restorer

EXE = str(Path(sys.executable).parent / "ruig-export")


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
    res = subprocess.run([EXE, f"ckpt_path={smoke_ckpt}", f"output={tmp_path / 'model.pt'}"], capture_output=True,
                         text=True, timeout=180)
    assert res.returncode == 2 and "output must end in .onnx" in res.stderr
