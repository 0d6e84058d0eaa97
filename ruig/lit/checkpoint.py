"""Safe loading of restoration checkpoints: tensors and plain values only. The one loader is
:func:`load_restorer` (Lightning checkpoints and exported safetensors weights)."""

from __future__ import annotations

import inspect
import pickle
import zipfile
from pathlib import Path

import torch

from ruig.errors import InputFileError
from ruig.lit.module import CHECKPOINT_KIND, RestorationGAN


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


WEIGHTS_KIND = "ruig.RestorationGAN.generator"
#: The restorer shipped inside the package (see ruig/weights/MODEL_CARD.md).
SHIPPED_WEIGHTS = "restorer.safetensors"


def shipped_weights() -> Path:
    """Path of the shipped restorer's weights (``ruig/weights/restorer.safetensors``)."""
    from importlib.resources import files

    path = Path(str(files("ruig.weights") / SHIPPED_WEIGHTS))
    if not path.is_file():
        raise InputFileError(path, "the shipped restorer weights are missing from this installation; pass ckpt_path=")
    return path


def save_weights(model, path: str | Path) -> Path:
    """The generator of a trained model as safetensors, with its hyperparameters (JSON) in
    the header metadata: all that inference needs, no optimizer or discriminator."""
    import json

    from safetensors.torch import save_file

    from ruig.io import atomic_output

    hp = dict(model.hparams)
    hp["lambda_gan"] = 0.0  # rebuilt without a discriminator ...
    hp["lambda_veil"] = 0.0  # ... and without the training-only open-water head
    state = {k: v.detach().cpu().contiguous() for k, v in model.generator.state_dict().items()}
    path = Path(path)
    with atomic_output(path) as tmp:
        save_file(state, str(tmp), metadata={"ruig_kind": WEIGHTS_KIND, "hyper_parameters": json.dumps(hp)})
        tmp.chmod(0o644)  # safetensors creates the file private to its owner
    return path


def _load_weights(path: Path, map_location):
    import json

    from safetensors import SafetensorError
    from safetensors.torch import load_file, safe_open

    try:
        with safe_open(str(path), "pt") as f:
            meta = f.metadata() or {}
        state = load_file(str(path), device=str(map_location))
    except (SafetensorError, OSError, ValueError) as err:
        raise InputFileError(path, f"corrupt or not a safetensors file ({str(err).splitlines()[0][:160]})") from None
    if meta.get("ruig_kind") != WEIGHTS_KIND or "hyper_parameters" not in meta:
        raise InputFileError(path, "not RUIG restorer weights (no ruig_kind / hyper_parameters metadata)")
    model = _build(path, json.loads(meta["hyper_parameters"]), RestorationGAN)
    try:
        model.generator.load_state_dict(state, strict=True)
    except RuntimeError as err:
        raise InputFileError(path, f"weights do not fit the stored architecture ({str(err).splitlines()[0]})") from None
    return model.eval()


def _build(path, hp: dict, cls):
    accepted = set(inspect.signature(cls.__init__).parameters) - {"self"}
    unknown = sorted(set(hp) - accepted)
    if unknown:
        raise InputFileError(path, f"checkpoint hyperparameters not understood by this RUIG version: {unknown}")
    return cls(**hp)


def load_restorer(path: str | Path | None = None, map_location="cpu"):
    """Rebuild a :class:`~ruig.lit.module.RestorationGAN` from a Lightning checkpoint or from
    exported ``.safetensors`` weights; ``None`` loads the shipped restorer."""
    path = shipped_weights() if path is None else Path(path)
    if path.suffix == ".safetensors":
        if not path.is_file():
            raise InputFileError(path, "no such weights file")
        return _load_weights(path, map_location)
    ckpt = read_checkpoint(path, map_location)
    if ckpt.get("ruig_kind") != CHECKPOINT_KIND or "state_dict" not in ckpt:
        keys = ", ".join(sorted(map(str, ckpt))[:6])
        raise InputFileError(path, f"not a RUIG restoration checkpoint (keys: {keys})")
    model = _build(path, dict(ckpt.get("hyper_parameters", {})), RestorationGAN)
    try:
        model.load_state_dict(ckpt["state_dict"], strict=True)
    except RuntimeError as err:
        raise InputFileError(path, f"weights do not fit the stored architecture ({str(err).splitlines()[0]})") from None
    return model.eval()
