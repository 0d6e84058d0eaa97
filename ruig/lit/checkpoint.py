"""Safe loading of restoration checkpoints: tensors and plain values only. The one loader is
:func:`load_restorer` (Lightning checkpoints and exported safetensors weights). It returns a
:class:`ruig.nn.Restorer`, built from the network's stored settings through the allow-list
:data:`ruig.nn.NETWORKS`; it does not import Lightning.

Files written before the network became its own setting (``ruig_kind``
``ruig.RestorationGAN``: flat pix2pix-style hyperparameters, the network under
``generator.``) load too: :func:`legacy_net_spec` translates their settings."""

from __future__ import annotations

from pathlib import Path

import torch

from ruig.errors import InputFileError, InvalidParameterError, RUIGError
from ruig.nn.registry import Restorer, build_network

#: The ``ruig_kind`` a training checkpoint carries (:class:`ruig.lit.module.RestorerModule`).
CHECKPOINT_KIND = "ruig.Restorer"
#: The ``ruig_kind`` of exported weights: the network's tensors, its settings in the header.
WEIGHTS_KIND = "ruig.Restorer.net"
#: The kinds of files written by earlier versions (flat hyperparameters, ``generator.`` keys).
LEGACY_CHECKPOINT_KIND, LEGACY_WEIGHTS_KIND = "ruig.RestorationGAN", "ruig.RestorationGAN.generator"


def read_checkpoint(path: str | Path, map_location="cpu") -> dict:
    """``torch.load(weights_only=True)`` with one-line errors naming the file."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(path, "no such checkpoint file")
    try:
        with path.open("rb") as f:
            head = f.read(4)
    except OSError as err:
        raise InputFileError(path, f"cannot be read ({err.strerror or err})") from None
    # torch.save writes a zip archive (or, before torch 1.6, a pickle: protocol 2+ starts
    # with 0x80); anything else is refused before the unpickler sees it, whose errors on
    # arbitrary bytes are KeyError, IndexError and the like.
    if not head.startswith(b"PK\x03\x04") and not head[:1] == b"\x80":
        raise InputFileError(path, "not a PyTorch checkpoint (neither a zip archive nor a pickle)")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:  # noqa: BLE001 - untrusted bytes: any failure of the reader is the file's
        first = str(err).strip().splitlines()[0] if str(err).strip() else err.__class__.__name__
        raise InputFileError(path, f"corrupt or not a PyTorch checkpoint ({first[:160]})") from None
    if not isinstance(ckpt, dict):
        raise InputFileError(path, f"not a RUIG checkpoint (holds a {type(ckpt).__name__})")
    return ckpt


#: The restorer shipped inside the package (see ruig/weights/MODEL_CARD.md).
SHIPPED_WEIGHTS = "restorer.safetensors"


def shipped_weights() -> Path:
    """Path of the shipped restorer's weights (``ruig/weights/restorer.safetensors``)."""
    from importlib.resources import files

    path = Path(str(files("ruig.weights") / SHIPPED_WEIGHTS))
    if not path.is_file():
        raise InputFileError(path, "the shipped restorer weights are missing from this installation; pass ckpt_path=")
    return path


def save_weights(model, path: str | Path, dtype: torch.dtype | None = None) -> Path:
    """The network of a trained model (a :class:`ruig.nn.Restorer` or a training module) as
    safetensors, with its settings (JSON) in the header metadata: all that inference needs,
    no optimizer or discriminator. ``dtype`` (for example ``torch.float16``: half the file)
    stores the floating-point tensors at that precision; loading makes them float32 again."""
    import json

    from safetensors.torch import save_file

    from ruig.io import atomic_output

    spec = model.spec if isinstance(model, Restorer) else dict(model.hparams["net"])
    if spec is None:  # a Restorer made by hand: the file could not be loaded again
        raise InvalidParameterError("save_weights needs the network's settings: Restorer(net, spec={...})")
    state = {k: v.detach().cpu().contiguous() for k, v in model.net.state_dict().items()}
    if dtype is not None:
        state = {k: v.to(dtype) if v.is_floating_point() else v for k, v in state.items()}
    path = Path(path)
    with atomic_output(path) as tmp:
        save_file(state, str(tmp), metadata={"ruig_kind": WEIGHTS_KIND, "net": json.dumps(spec)})
        tmp.chmod(0o644)  # safetensors creates the file private to its owner
    return path


def legacy_net_spec(hp: dict) -> dict:
    """The network settings of an earlier version's flat hyperparameters (``generator``:
    ``affine`` with ``width``/``work_size``, else pix2pix's U-Net with ``num_downs``, ``ngf``,
    ``norm``, ``dropout``)."""
    if hp.get("generator", "unet") == "affine":
        return {"_target_": "ruig.nn.AffineRestorer", "width": hp.get("width", 32), "work_size": hp.get("work_size", 128)}
    return {"_target_": "ruig.nn.UNetGenerator", "num_downs": hp.get("num_downs", 8), "ngf": hp.get("ngf", 64),
            "norm": hp.get("norm", "batch"), "dropout": hp.get("dropout", 0.5)}


def load_weights_file(path: Path, map_location="cpu") -> Restorer:
    """Exported safetensors weights at ``path``, whatever its name ends in (a temporary)."""
    return _load_weights(Path(path), map_location)


def _json_header(path: Path, meta: dict, key: str):
    import json

    try:
        value = json.loads(meta[key])
    except ValueError:
        raise InputFileError(path, f"corrupt {key} settings in the weights' header (not JSON)") from None
    if not isinstance(value, dict):
        raise InputFileError(path, f"corrupt {key} settings in the weights' header (not a mapping)")
    return value


def _load_weights(path: Path, map_location) -> Restorer:
    from safetensors import SafetensorError
    from safetensors.torch import load_file, safe_open

    try:
        with safe_open(str(path), "pt") as f:
            meta = f.metadata() or {}
        state = load_file(str(path), device=str(map_location))
    except (SafetensorError, OSError, ValueError) as err:
        raise InputFileError(path, f"corrupt or not a safetensors file ({str(err).splitlines()[0][:160]})") from None
    if meta.get("ruig_kind") == WEIGHTS_KIND and "net" in meta:
        spec = _json_header(path, meta, "net")
    elif meta.get("ruig_kind") == LEGACY_WEIGHTS_KIND and "hyper_parameters" in meta:
        spec = legacy_net_spec(_json_header(path, meta, "hyper_parameters"))
    else:
        raise InputFileError(path, "not RUIG restorer weights (no ruig_kind / net settings in the header)")
    return _restorer(path, spec, state)


def _restorer(path: Path, spec: dict, state: dict) -> Restorer:
    """The network of ``spec`` with ``state`` loaded, after checking the settings against the
    allow-list and their bounds, and the tensors' shapes against a network built on the meta
    device (no memory), so that no header of a few bytes can make the loader build a network
    of gigabytes before the weights are compared."""
    try:
        with torch.device("meta"):  # build_network checks the settings first
            probe = build_network(spec, "the stored network")
    except InvalidParameterError as err:
        raise InputFileError(path, str(err)) from None
    want = {k: tuple(v.shape) for k, v in probe.state_dict().items()}
    have = {k: tuple(v.shape) for k, v in state.items() if isinstance(v, torch.Tensor)}
    if want != have:
        diff = sorted(set(want) ^ set(have)) or sorted(k for k in want if want[k] != have[k])
        k = diff[0]
        raise InputFileError(path, f"weights do not fit the stored architecture ({k}: stored "
                                   f"{have.get(k, 'absent')}, the settings give {want.get(k, 'absent')})")
    bad = next((k for k, v in state.items() if v.is_floating_point() and not bool(torch.isfinite(v).all())), None)
    if bad is not None:
        raise InputFileError(path, f"weights hold NaN or infinite values ({bad}); the file is corrupt or training diverged")
    net = build_network(spec, "the stored network")
    try:
        net.load_state_dict(state, strict=True)
    except RuntimeError as err:
        raise InputFileError(path, f"weights do not fit the stored architecture ({str(err).splitlines()[0]})") from None
    return Restorer(net, spec).eval()


def checkpoint_net(path: Path, ckpt: dict) -> tuple[dict, dict]:
    """The network settings and tensors of a training checkpoint (either kind)."""
    hp = ckpt.get("hyper_parameters") or {}
    if not isinstance(hp, dict):
        raise InputFileError(path, "corrupt hyperparameters in the checkpoint (not a mapping)")
    if ckpt.get("ruig_kind") == CHECKPOINT_KIND:
        spec, prefix = hp.get("net"), "net."
        if not isinstance(spec, dict):
            raise InputFileError(path, "the checkpoint stores no network settings (hyper_parameters.net)")
    else:
        spec, prefix = legacy_net_spec(hp), "generator."
    state = {k[len(prefix):]: v for k, v in ckpt["state_dict"].items() if isinstance(k, str) and k.startswith(prefix)}
    return dict(spec), state


def load_restorer(path: str | Path | None = None, map_location="cpu") -> Restorer:
    """The restorer of a Lightning checkpoint or of exported ``.safetensors`` weights, as a
    :class:`ruig.nn.Restorer` ([0, 1] in and out); ``None`` loads the shipped restorer."""
    path = shipped_weights() if path is None else Path(path)
    try:
        return _load_restorer(path, map_location)
    except RUIGError:
        raise
    except Exception as err:  # noqa: BLE001 - a file's bytes steer all of the above: any other fault is the file's
        raise InputFileError(path, f"not a readable RUIG restorer ({err.__class__.__name__}: "
                                   f"{str(err).splitlines()[0][:160] if str(err) else ''})") from None


def _load_restorer(path: Path, map_location) -> Restorer:
    if path.suffix == ".safetensors":
        if not path.is_file():
            raise InputFileError(path, "no such weights file")
        return _load_weights(path, map_location)
    ckpt = read_checkpoint(path, map_location)
    if ckpt.get("ruig_kind") not in (CHECKPOINT_KIND, LEGACY_CHECKPOINT_KIND) or not isinstance(
            ckpt.get("state_dict"), dict):
        keys = ", ".join(sorted(map(str, ckpt))[:6])
        raise InputFileError(path, f"not a RUIG restoration checkpoint (keys: {keys})")
    spec, state = checkpoint_net(path, ckpt)
    return _restorer(path, spec, state)


def named_restorers(specs) -> dict[str, Restorer]:
    """Restorers named on a command line, in order: each spec is ``shipped``, a path, or
    ``NAME=path`` (the name then labels it; otherwise the spec itself does)."""
    out = {}
    for spec in specs:
        name, _, path = spec.partition("=") if "=" in spec else (spec, "", spec)
        out[name or path] = load_restorer(None if path == "shipped" else path).eval()
    return out
