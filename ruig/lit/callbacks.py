"""Callbacks of the training loop."""

from __future__ import annotations

import json
from pathlib import Path

import lightning as L
from lightning.pytorch.callbacks import ModelCheckpoint


class SampleLedger(L.Callback):
    """Logs the parameters of every training sample, one JSONL file per rank.

    A sample can be re-rendered exactly from its line (``ruig.render.RenderParams.collate``);
    the files also show which samples each DDP rank saw.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._fh = None

    def on_train_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self.path.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path / f"train_rank{trainer.global_rank}.jsonl", "a", buffering=1)

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if self._fh is not None:
            for p in batch["params"]:
                self._fh.write(json.dumps({"global_step": trainer.global_step, **p}) + "\n")

    def on_train_end(self, trainer, pl_module) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


class DatasetEpoch(L.Callback):
    """Sets the epoch of the training sampler (:class:`ruig.data.dataset.EpochSampler`) and
    dataset before each epoch's indices are drawn, so every epoch draws new parameters and
    crops (sampling is keyed by seed, epoch, index). Lightning sets a sampler's epoch itself
    only where it does not wrap it (under DDP it wraps it). ``ruig.lit.train.build`` always
    adds it."""

    def on_train_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        for part in ("train_sampler", "train_set"):
            obj = getattr(trainer.datamodule, part, None)
            if obj is not None and hasattr(obj, "set_epoch"):
                obj.set_epoch(trainer.current_epoch)


class CheckpointWithLast(ModelCheckpoint):
    """Lightning's :class:`ModelCheckpoint` whose ``last.ckpt`` is the latest state at every
    save point and at the end of training. Lightning 2.6 writes ``last.ckpt`` only alongside a
    new best checkpoint, so a run whose monitored metric stopped improving ended with a stale
    ``last.ckpt``: the final weights were lost and ``ckpt_path=last`` resumed from the best.
    Only that is added here; every setting of ModelCheckpoint works as documented."""

    def _refresh_last(self, trainer: "L.Trainer") -> None:
        if self.save_last and not self._should_skip_saving_checkpoint(trainer):
            self._save_last_checkpoint(trainer, self._monitor_candidates(trainer))

    def on_validation_end(self, trainer, pl_module) -> None:
        super().on_validation_end(trainer, pl_module)
        if not self._should_save_on_train_epoch_end(trainer):
            self._refresh_last(trainer)

    def on_train_epoch_end(self, trainer, pl_module) -> None:
        super().on_train_epoch_end(trainer, pl_module)
        if self._should_save_on_train_epoch_end(trainer):
            self._refresh_last(trainer)

    def on_train_end(self, trainer, pl_module) -> None:
        super().on_train_end(trainer, pl_module)
        self._refresh_last(trainer)
