"""LightningDataModule over the on-the-fly underwater dataset."""

from __future__ import annotations

import dataclasses
import lightning as L
from torch.utils.data import DataLoader

from ruig.data.dataset import (Augment, EpochSampler, UnderwaterDataset, collate, noiseless_stages, render_batch,
                               worker_init_fn)
from ruig.data.sampling import ParameterSampler, SamplerConfig
from ruig.data.splits import make_sources
from ruig.errors import UnknownNameError
from ruig.render.functional import Stages
from ruig.render.pipeline import check_backend


class UnderwaterDataModule(L.LightningDataModule):
    """Train/val/test loaders of rendered pairs. Validation and test use fixed parameters
    per index; training draws new parameters and crops every epoch (see
    :class:`ruig.lit.callbacks.DatasetEpoch`).

    The arguments are the keys of the ``data`` config group (``conf/data/embedded.yaml``,
    instantiated through its ``_target_``) plus ``sampler``, ``stages`` and ``seed``;
    ``load_size``, ``crop_size``, ``flip``, ``grey_balance``, ``grey_balance_scope``,
    ``stretch``, ``grey_balance_norm``, ``stretch_black`` and ``saturation`` make the :class:`Augment`.
    ``unpaired_dirs``, ``unpaired_clean_dirs``: real degraded photographs (their training part)
    and clean ones with SUIM masks, read when the model asks for them (``with_real``, the
    ``real_colour`` loss; :mod:`ruig.data.unpaired`).
    """

    def __init__(self, source: str = "embedded", source_kwargs: dict | None = None,
                 sampler: SamplerConfig = SamplerConfig(), stages: Stages = Stages(), *, load_size: int | None = 286,
                 crop_size: int = 256, flip: bool = True, grey_balance=(0.0, 0.0), grey_balance_scope: str = "crop",
                 stretch: float = 0.0, grey_balance_norm: float = 1.0, stretch_black: float | None = None, saturation=(1.0, 1.0), batch_size: int = 4, num_workers: int = 0, seed: int = 0,
                 train_length: int | None = None, render_on: str = "cpu", render_backend: str = "auto", with_veil: bool = False,
                 with_noiseless: bool = False, unpaired_dirs=(), unpaired_clean_dirs=(), with_real: bool = False):
        super().__init__()
        self.unpaired_dirs, self.unpaired_clean_dirs = list(unpaired_dirs or ()), list(unpaired_clean_dirs or ())
        self.with_real = bool(with_real)
        self.with_veil, self.with_noiseless = bool(with_veil), bool(with_noiseless)
        self.kind, self.source_kwargs = source, dict(source_kwargs or {})
        self.augment = Augment(load_size, crop_size, flip, grey_balance, grey_balance_scope, stretch, grey_balance_norm,
                               stretch_black, saturation)
        self.sampler, self.stages = ParameterSampler(sampler), stages
        self.batch_size, self.num_workers, self.seed = batch_size, num_workers, seed
        self.train_length = train_length
        if render_on not in ("cpu", "device"):
            raise UnknownNameError("render_on", render_on, ("cpu", "device"))
        self.render_on, self.render_backend = render_on, check_backend(render_backend)
        self.train_set = self.val_set = self.unpaired = None
        self.train_sampler = None

    def setup(self, stage: str | None = None) -> None:
        if self.train_set is not None:
            return
        train, val, _ = make_sources(self.kind, **self.source_kwargs)  # the test split is ruig-evaluate's
        centre = dataclasses.replace(self.augment, flip=False)
        kw = dict(stages=self.stages, render_now=self.render_on == "cpu", backend=self.render_backend,
                  with_veil=self.with_veil, with_noiseless=self.with_noiseless)
        unpaired = None
        if self.with_real:  # model.losses.real_colour: real degraded crops with every sample
            from ruig.data.unpaired import UnpairedPhotos

            unpaired = UnpairedPhotos(self.unpaired_dirs, self.unpaired_clean_dirs,
                                      max_side=int(self.source_kwargs.get("max_side", 512)))
            unpaired.reference()  # the clean colours once, before the workers start
        self.unpaired = unpaired
        self.train_set = UnderwaterDataset(train, self.sampler, seed=self.seed, augment=self.augment,
                                           length=self.train_length, unpaired=unpaired, **kw)
        kw["with_noiseless"] = False  # validation scores the restorer on what it is given
        self.val_set = UnderwaterDataset(val, self.sampler, seed=self.seed + 1, augment=centre, fixed_params=True, **kw)

    def _loader(self, dataset, sampler=None) -> DataLoader:
        # Workers persist across epochs: the training epoch travels with each index
        # (EpochSampler), not in the workers' copies of the dataset.
        return DataLoader(dataset, batch_size=self.batch_size, sampler=sampler, num_workers=self.num_workers,
                          collate_fn=collate, worker_init_fn=worker_init_fn if self.num_workers else None,
                          persistent_workers=self.num_workers > 0, drop_last=sampler is not None)

    def on_after_batch_transfer(self, batch: dict, dataloader_idx: int) -> dict:
        """With ``render_on="device"`` the workers only crop and sample; the same render
        functions run here, on the accelerator, after the batch transfer."""
        if "real" in batch and self.unpaired is not None:  # one (8, 3) per batch, not per sample
            batch["real_reference"] = self.unpaired.reference().to(batch["real"].device)
        if self.render_on == "device" and "degraded" not in batch:
            batch["degraded"] = render_batch(batch, self.stages, self.render_backend)
            if self.with_noiseless:
                batch["noiseless"] = render_batch(batch, noiseless_stages(self.stages), self.render_backend)
        return batch

    def train_dataloader(self) -> DataLoader:
        # Lightning sets the sampler's epoch before each epoch; under DDP it wraps the sampler,
        # and ruig.lit.callbacks.DatasetEpoch sets it through self.train_sampler.
        self.train_sampler = EpochSampler(len(self.train_set), seed=self.seed, shuffle=True)
        return self._loader(self.train_set, self.train_sampler)

    def val_dataloader(self) -> DataLoader:
        return self._loader(self.val_set)
