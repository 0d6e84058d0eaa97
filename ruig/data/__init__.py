"""Clean RGB-D sources, per-sample parameter sampling and the on-the-fly dataset. Helpers
for loaders (``collate``, ``worker_init_fn``, ``render_batch``) live in
:mod:`ruig.data.dataset`, the procedural scenes in :mod:`ruig.data.embedded`."""

from ruig.data.datamodule import UnderwaterDataModule
from ruig.data.dataset import Augment, UnderwaterDataset
from ruig.data.embedded import EmbeddedScenes
from ruig.data.photos import PhotoScenes
from ruig.data.sampling import PAPER_DEPTHS_M, ParameterSampler, SamplerConfig
from ruig.data.sources import RGBD, NYUDepthV2, RGBDFolder, read_depth, read_rgb

__all__ = [
    "Augment", "EmbeddedScenes", "NYUDepthV2", "PAPER_DEPTHS_M", "ParameterSampler", "PhotoScenes", "RGBD", "RGBDFolder",
    "SamplerConfig", "UnderwaterDataModule", "UnderwaterDataset", "read_depth", "read_rgb",
]
