"""``ruig-export ckpt_path=CKPT output=FILE.onnx``: the generator as ONNX, [0, 1] in and out,
dynamic batch, height and width (multiples of the generator's downsample factor), checked
against PyTorch with onnxruntime when it is installed.

``output=FILE.safetensors`` writes the generator's weights with its hyperparameters instead
(what ``ruig-restore ckpt_path=FILE.safetensors`` and the shipped restorer load), checked by
reloading and comparing outputs."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from ruig.cli.app import CONFIG_PATH, report_user_errors
from ruig.errors import InputFileError, InvalidParameterError, RUIGError


@dataclass
class ExportConfig:
    """The settings of ``ruig-export`` and their defaults (``conf/export.yaml`` sets only
    Hydra's own)."""

    ckpt_path: str = MISSING  # a checkpoint or .safetensors weights
    output: str = MISSING     # the file to write: .onnx (the network) or .safetensors (its weights)
    opset: int = 17
    check: bool = True        # compare with the PyTorch output in onnxruntime when it is installed
    precision: str = "float32"  # of .safetensors weights: float32 | float16 (half the file)
    # network settings changed in the written weights, the trained weights kept (settings that
    # add no weights, e.g. net.smooth=2 for the affine restorer); .safetensors only
    net: dict[str, Any] = field(default_factory=dict)


ConfigStore.instance().store(name="export_schema", node=ExportConfig)


def export_onnx(ckpt_path: str | Path, output: str | Path, opset: int = 17, check: bool = True) -> dict:
    """Export and (optionally) verify; returns {"output", "max_abs_diff" or None}."""
    import warnings

    import torch

    from ruig.io import atomic_output
    from ruig.lit.checkpoint import load_restorer

    try:
        import onnx  # noqa: F401  (the exporter needs it)
    except ImportError:
        raise RUIGError("ruig-export needs the onnx package: pip install 'ruig[onnx]'") from None
    model = load_restorer(ckpt_path).eval()
    out = Path(output)
    if out.suffix.lower() != ".onnx":
        raise InputFileError(out, "output must end in .onnx or .safetensors")
    f = model.downsample_factor
    example = torch.rand(1, 3, f, 2 * f)
    dyn = {0: "batch", 2: "height", 3: "width"}
    diff = None
    # Exported and checked under the temporary name: a failed export or check leaves the file
    # that was at ``output`` as it was.
    with warnings.catch_warnings(), atomic_output(out) as tmp:
        warnings.simplefilter("ignore", torch.jit.TracerWarning)  # the input-size check is traced as passed
        torch.onnx.export(model, (example,), str(tmp), input_names=["degraded"], output_names=["restored"],
                          dynamic_axes={"degraded": dyn, "restored": dyn}, opset_version=opset, dynamo=False)
        if check:
            try:
                import onnxruntime as ort
            except ImportError:
                ort = None
            if ort is not None:
                session = ort.InferenceSession(str(tmp), providers=["CPUExecutionProvider"])
                x = check_input(f, batch=2)
                with torch.no_grad():
                    ref = model(x).numpy()
                diff = float(abs(session.run(None, {"degraded": x.numpy()})[0] - ref).max())
                _refuse_if_different(out, diff)
    return {"output": str(out), "max_abs_diff": diff}


#: Largest |difference| between the exported and the original model's outputs that passes.
MAX_EXPORT_DIFF = 1e-3
#: The precisions of ``.safetensors`` weights. float16 rounds every weight to 11 significant
#: bits: half the file, and outputs that move by about 1e-4 (an 8-bit level now and then),
#: within the same MAX_EXPORT_DIFF check.
PRECISIONS = ("float32", "float16")


def check_input(factor: int, batch: int = 1):
    """A fixed random input whose sides are multiples of the generator's ``factor`` (at least
    64x96), which every restorer accepts."""
    import torch

    h, w = (max(n, k * factor) for n, k in ((64, 1), (96, 2)))
    h, w = -(-h // factor) * factor, -(-w // factor) * factor
    return torch.rand(batch, 3, h, w, generator=torch.Generator().manual_seed(0))


def _refuse_if_different(out: Path, diff: float) -> None:
    if not diff <= MAX_EXPORT_DIFF:
        raise RUIGError(f"{out}: the exported model differs from the checkpoint by {diff:.2e} "
                        f"(more than {MAX_EXPORT_DIFF:g}); nothing written")


def with_settings(model, changes: dict):
    """``model`` (a :class:`~ruig.nn.registry.Restorer`) rebuilt with its network's settings
    changed by ``changes`` and its trained weights loaded; a change that adds or removes
    weights is refused, naming it."""
    from ruig.nn.registry import Restorer, build_network

    spec = {**model.spec, **changes}
    net = build_network(spec, "net")
    trained = model.net.state_dict()
    if {k: v.shape for k, v in net.state_dict().items()} != {k: v.shape for k, v in trained.items()}:
        raise InvalidParameterError(f"net settings {changes!r} change the network's weights; only settings that keep "
                                    "them can be changed at export")
    net.load_state_dict(trained)
    return Restorer(net, spec=spec).eval()


def export_safetensors(ckpt_path: str | Path, output: str | Path, precision: str = "float32",
                       net: dict | None = None) -> dict:
    """Generator weights + hyperparameters as safetensors (at ``precision``), reloaded and
    checked before they replace ``output``; returns {"output", "max_abs_diff", "bytes"}.
    ``net``: settings of the network to change in the written weights (:func:`with_settings`);
    the check compares with the changed network."""
    import torch

    from ruig.io import atomic_output
    from ruig.lit.checkpoint import load_weights_file, load_restorer, save_weights

    if precision not in PRECISIONS:
        raise InvalidParameterError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")

    model = load_restorer(ckpt_path).eval()
    if net:
        model = with_settings(model, dict(net))
    out = Path(output)
    with atomic_output(out) as tmp:
        save_weights(model, tmp, dtype=getattr(torch, precision))
        again = load_weights_file(tmp)
        x = check_input(model.downsample_factor)
        with torch.no_grad():
            diff = float((again(x) - model(x)).abs().max())
        _refuse_if_different(out, diff)
    return {"output": str(out), "max_abs_diff": diff, "bytes": out.stat().st_size}


@report_user_errors("ruig-export", required=("ckpt_path", "output"))
def run(cfg: ExportConfig) -> dict:
    if str(cfg.output).lower().endswith(".safetensors"):
        result = export_safetensors(cfg.ckpt_path, cfg.output, cfg.precision, dict(cfg.net))
        print(f"wrote {result['output']} ({result['bytes'] / 2**20:.1f} MiB); reloaded, max |difference| = "
              f"{result['max_abs_diff']:.2e}")
        return result
    if cfg.net:
        raise InvalidParameterError("net=... changes settings of .safetensors weights; export those, then the ONNX")
    if cfg.precision != "float32":
        raise InvalidParameterError(f"precision={cfg.precision} is for .safetensors weights; the ONNX export is float32")
    result = export_onnx(cfg.ckpt_path, cfg.output, cfg.opset, cfg.check)
    check = "not checked (onnxruntime not installed)" if result["max_abs_diff"] is None else \
        f"max |onnxruntime - torch| = {result['max_abs_diff']:.2e}"
    print(f"wrote {result['output']}; {check}")
    return result


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="export")
def main(cfg: ExportConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
