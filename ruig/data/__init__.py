"""Clean RGB-D sources, per-sample parameter sampling and the on-the-fly dataset."""

from ruig.data.dataset import Augment, UnderwaterDataset, collate, render_batch, worker_init_fn
from ruig.data.embedded import EmbeddedScenes, motorcycle, procedural
from ruig.data.sampling import PAPER_DEPTHS_M, ParameterSampler, SamplerConfig
from ruig.data.sources import RGBD, NYUDepthV2, RGBDFolder, read_depth, read_rgb

__all__ = [
    "Augment", "EmbeddedScenes", "NYUDepthV2", "PAPER_DEPTHS_M", "ParameterSampler", "RGBD", "RGBDFolder",
    "SamplerConfig", "UnderwaterDataset", "collate", "motorcycle", "procedural", "read_depth", "read_rgb",
    "render_batch", "worker_init_fn",
]
