"""The sources of a run: one source opened by name (:func:`open_source`, what
``ruig-generate`` exports) and the (train, val, test) splits of a kind (:func:`make_sources`),
the in-air and underwater photographs, RGB-D folders and procedural scenes of a ``mix``
among them. Free of Lightning, so that the programs that only read sources start fast."""

from __future__ import annotations

from pathlib import Path

from torch.utils.data import ConcatDataset, Subset

from ruig.data.embedded import EmbeddedScenes
from ruig.data.sources import NYUDepthV2, RGBDFolder
from ruig.errors import InvalidParameterError, UnknownNameError

SOURCES = ("embedded", "nyu", "folder", "mix")
#: Embedded scenes of the validation and test splits start at these procedural indices.
EMBEDDED_VAL_OFFSET, EMBEDDED_TEST_OFFSET = 100_000, 200_000


def mix_sources(photo_dirs=(), rgbd_dirs=(), embedded: int = 0, variants: int = 4, max_side: int = 512,
                val_every: int = 10, scene_height: int = 480, scene_width: int = 640, rgbd_intrinsics=None,
                underwater_dirs=(), open_water: bool = False):
    """(train, val, test) of a mix: photographs with depth priors (:mod:`ruig.data.photos`),
    RGB-D folders and ``embedded`` procedural scenes. ``underwater_dirs``: clean photographs
    taken underwater, with the same priors and their open water (``RGBD.water``) and, with
    ``open_water``, that water sent to the far range (:func:`ruig.data.photos.open_water_mask`). Every ``val_every``-th
    photograph of each kind and RGB-D frame (in sorted order, starting at the last) is held
    out for validation and test.
    ``rgbd_intrinsics``: ``{file-name prefix: (fx, fy, cx, cy)}`` for RGB-D frames of other
    cameras than NYU's (:class:`RGBDFolder`)."""
    from ruig.data.photos import PhotoScenes, list_photos

    if not photo_dirs and not underwater_dirs and not rgbd_dirs and not embedded:
        raise InvalidParameterError("data source 'mix' needs photo_dirs, underwater_dirs, rgbd_dirs or embedded > 0")
    train, val = [], []
    for dirs, under, water in ((photo_dirs, False, False), (underwater_dirs, True, bool(open_water))):
        if not dirs:
            continue
        files = list_photos(dirs)
        held = set(range(len(files) - 1, -1, -val_every))
        train.append(PhotoScenes(files=[f for i, f in enumerate(files) if i not in held], variants=variants,
                                 max_side=max_side, open_water=water, underwater=under))
        val.append(PhotoScenes(files=[files[i] for i in sorted(held)], variants=1, max_side=max_side, seed=1,
                               open_water=water, underwater=under))
    for d in rgbd_dirs:
        src = RGBDFolder(Path(d), by_prefix=rgbd_intrinsics)
        held = set(range(len(src) - 1, -1, -val_every)) if len(src) > 1 else set()
        train.append(Subset(src, [i for i in range(len(src)) if i not in held]))
        val.append(Subset(src, sorted(held)))
    if embedded:
        size = dict(height=scene_height, width=scene_width)
        train.append(EmbeddedScenes(int(embedded), include_real=True, **size))
        val.append(EmbeddedScenes(max(1, int(embedded) // val_every), include_real=False,
                                  offset=EMBEDDED_VAL_OFFSET, **size))
    return ConcatDataset(train), ConcatDataset(val), ConcatDataset(val)


def open_source(kind: str, path: str | None = None, *, split: str | None = None, splits_path: str | None = None,
                depth_field: str = "depths", limit: int | None = None):
    """All frames of one source: ``embedded`` (``limit`` procedural scenes, default 8 with the
    real one), ``nyu`` (the .mat at ``path``; ``split`` train or test with ``splits_path``) or
    ``folder`` (RGB-D pairs at ``path``)."""
    if kind == "embedded":
        return EmbeddedScenes(int(limit or 8))
    if kind == "nyu":
        return NYUDepthV2(path, split, splits_path, depth_field)
    if kind == "folder":
        return RGBDFolder(Path(path))
    raise UnknownNameError("data source", kind, ("embedded", "nyu", "folder"))


def make_sources(kind: str, *, path: str | None = None, splits_path: str | None = None,
                 depth_field: str = "depths", n_train: int = 64, n_val: int = 8, n_test: int = 8,
                 val_fraction: float = 0.1, scene_height: int = 480, scene_width: int = 640, **mix):
    """(train, val, test) sources of a kind: ``embedded``, ``nyu``, ``folder`` or ``mix``
    (keyword arguments of :func:`mix_sources`).

    NYU uses the official split when ``splits_path`` is given (validation = the last
    ``val_fraction`` of the official train frames); a folder is split by sorted order.
    """
    if kind == "mix":
        return mix_sources(scene_height=scene_height, scene_width=scene_width, **mix)
    if mix:
        raise InvalidParameterError(f"data source {kind!r} does not take {sorted(mix)}")
    if kind == "embedded":
        size = dict(height=scene_height, width=scene_width)
        return (EmbeddedScenes(n_train, include_real=True, **size),
                EmbeddedScenes(n_val, include_real=False, offset=EMBEDDED_VAL_OFFSET, **size),
                EmbeddedScenes(n_test, include_real=False, offset=EMBEDDED_TEST_OFFSET, **size))
    if kind in ("nyu", "folder") and not path:
        raise InvalidParameterError(f"data source {kind!r} needs source_kwargs.path")
    if kind == "nyu":
        train_all = open_source("nyu", path, split="train" if splits_path else None, splits_path=splits_path,
                                depth_field=depth_field)
        n_val_frames = max(1, int(len(train_all) * val_fraction))
        train = Subset(train_all, range(len(train_all) - n_val_frames)) if len(train_all) > 1 else train_all
        val = Subset(train_all, range(len(train_all) - n_val_frames, len(train_all)))
        # Without the official split, the held-out validation frames double as the test set.
        test = open_source("nyu", path, split="test", splits_path=splits_path, depth_field=depth_field) \
            if splits_path else val
        return train, val, test
    if kind == "folder":
        src = open_source("folder", path)
        n_val_frames = max(1, int(len(src) * val_fraction)) if len(src) > 1 else 0
        train = Subset(src, range(len(src) - n_val_frames)) if n_val_frames else src
        val = Subset(src, range(len(src) - n_val_frames, len(src))) if n_val_frames else src
        return train, val, val
    raise UnknownNameError("data source", kind, SOURCES)
