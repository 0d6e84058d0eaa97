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


def load_weights_file(path: Path, map_location="cpu"):
    """Exported safetensors weights at ``path``, whatever its name ends in (a temporary)."""
    return _load_weights(Path(path), map_location)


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
    try:
        hp = json.loads(meta["hyper_parameters"])
    except ValueError:
        raise InputFileError(path, "corrupt hyperparameters in the weights' header (not JSON)") from None
    if not isinstance(hp, dict):
        raise InputFileError(path, "corrupt hyperparameters in the weights' header (not a mapping)")
    model = _build(path, hp, RestorationGAN, state, "generator")
    try:
        model.generator.load_state_dict(state, strict=True)
    except RuntimeError as err:
        raise InputFileError(path, f"weights do not fit the stored architecture ({str(err).splitlines()[0]})") from None
    return model.eval()


#: Bounds of the architecture's integer hyperparameters in a file being loaded: far beyond any
#: trained restorer, and small enough that no header of a few bytes can make the loader build
#: a network of gigabytes before the weights are compared.
HP_BOUNDS = {"num_downs": (1, 12), "ngf": (1, 1024), "ndf": (1, 1024), "n_layers_d": (0, 8), "width": (1, 512),
             "work_size": (16, 4096)}


def _build(path, hp: dict, cls, state: dict | None = None, part: str | None = None):
    """``cls(**hp)`` from a file's stored hyperparameters, after checking them: names this
    version knows, integers within :data:`HP_BOUNDS`, and (``state`` given) parameter shapes
    equal to the file's tensors, compared on a network built on the meta device (no memory);
    ``part``: the submodule ``state`` belongs to (``generator`` for exported weights)."""
    accepted = set(inspect.signature(cls.__init__).parameters) - {"self"}
    unknown = sorted(set(hp) - accepted)
    if unknown:
        raise InputFileError(path, f"checkpoint hyperparameters not understood by this RUIG version: {unknown}")
    for key, (low, high) in HP_BOUNDS.items():
        if key in hp and (isinstance(hp[key], bool) or not isinstance(hp[key], int) or not low <= hp[key] <= high):
            raise InputFileError(path, f"stored hyperparameter {key}={hp[key]!r} is outside [{low}, {high}]")
    if state is not None:
        with torch.device("meta"):
            probe = cls(**hp)
        probe = getattr(probe, part) if part else probe
        want = {k: tuple(v.shape) for k, v in probe.state_dict().items()}
        have = {k: tuple(v.shape) for k, v in state.items() if isinstance(v, torch.Tensor)}
        if want != have:
            diff = sorted(set(want) ^ set(have)) or sorted(k for k in want if want[k] != have[k])
            k = diff[0]
            raise InputFileError(path, f"weights do not fit the stored architecture ({k}: stored "
                                       f"{have.get(k, 'absent')}, the hyperparameters give {want.get(k, 'absent')})")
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
    model = _build(path, dict(ckpt.get("hyper_parameters", {})), RestorationGAN, ckpt["state_dict"])
    try:
        model.load_state_dict(ckpt["state_dict"], strict=True)
    except RuntimeError as err:
        raise InputFileError(path, f"weights do not fit the stored architecture ({str(err).splitlines()[0]})") from None
    return model.eval()
