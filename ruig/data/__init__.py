"""Clean RGB-D sources, per-sample parameter sampling and the on-the-fly dataset. Helpers
for loaders (``collate``, ``worker_init_fn``, ``render_batch``) live in
:mod:`ruig.data.dataset`, the procedural scenes in :mod:`ruig.data.embedded`."""

import importlib

#: Each public name and the module that defines it, imported on first use, so that the light
#: parts (the sampler's config, which the Hydra configs read at start-up) do not import
#: Lightning and the loaders with them.
_EXPORTS = {
    "UnderwaterDataModule": "datamodule", "Augment": "dataset", "UnderwaterDataset": "dataset",
    "EmbeddedScenes": "embedded", "PhotoScenes": "photos", "PAPER_DEPTHS_M": "sampling",
    "ParameterSampler": "sampling", "SamplerConfig": "sampling", "RGBD": "sources", "NYUDepthV2": "sources",
    "RGBDFolder": "sources", "read_depth": "sources", "read_rgb": "sources",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'ruig.data' has no attribute {name!r}")
    return getattr(importlib.import_module(f"ruig.data.{_EXPORTS[name]}"), name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
