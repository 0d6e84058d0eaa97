"""Safe loading of restoration checkpoints: tensors and plain values only."""

from __future__ import annotations

import inspect
import pickle
import zipfile
from pathlib import Path

import torch

from ruig.errors import InputFileError

CHECKPOINT_KIND = "ruig.RestorationGAN"


def read_checkpoint(path: str | Path, map_location="cpu") -> dict:
    """``torch.load(weights_only=True)`` with one-line errors naming the file."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(path, "no such checkpoint file")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, zipfile.BadZipFile, ValueError, OSError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else err.__class__.__name__
        raise InputFileError(path, f"corrupt or not a PyTorch checkpoint ({first[:160]})") from None
    if not isinstance(ckpt, dict):
        raise InputFileError(path, f"not a RUIG checkpoint (holds a {type(ckpt).__name__})")
    return ckpt


def load_restorer(path: str | Path, map_location="cpu"):
    """Rebuild a :class:`~ruig.lit.module.RestorationGAN` from its stored hyperparameters."""
    from ruig.lit.module import RestorationGAN

    ckpt = read_checkpoint(path, map_location)
    if ckpt.get("ruig_kind") != CHECKPOINT_KIND or "state_dict" not in ckpt:
        keys = ", ".join(sorted(map(str, ckpt))[:6])
        raise InputFileError(path, f"not a RUIG restoration checkpoint (keys: {keys})")
    hp = dict(ckpt.get("hyper_parameters", {}))
    accepted = set(inspect.signature(RestorationGAN.__init__).parameters) - {"self"}
    unknown = sorted(set(hp) - accepted)
    if unknown:
        raise InputFileError(path, f"checkpoint hyperparameters not understood by this RUIG version: {unknown}")
    model = RestorationGAN(**hp)
    try:
        model.load_state_dict(ckpt["state_dict"], strict=True)
    except RuntimeError as err:
        raise InputFileError(path, f"weights do not fit the stored architecture ({str(err).splitlines()[0]})") from None
    return model.eval()
