"""``train(cfg)``: compose data, model, trainer from a Hydra config and fit.

Returns the monitored metric so sweepers (Optuna etc.) can optimise it; also writes
``metrics.json`` into the run folder.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import hydra
from hydra.errors import InstantiationException
import lightning as L
from lightning.pytorch.callbacks import LearningRateMonitor
import torch
from omegaconf import DictConfig, OmegaConf

from ruig.data.datamodule import UnderwaterDataModule
from ruig.data.sampling import SamplerConfig
from ruig.errors import InputFileError, InvalidParameterError, RUIGError
from ruig.io import write_text_atomic
from ruig.lit.callbacks import DatasetEpoch
from ruig.lit.checkpoint import read_checkpoint
from ruig.lit.module import RestorerModule
from ruig.render.functional import Stages


def sampler_config(physics: DictConfig) -> SamplerConfig:
    """The physics group as a :class:`SamplerConfig` (validates names and ranges)."""
    return SamplerConfig.from_mapping(OmegaConf.to_container(physics, resolve=True))


def build(cfg: DictConfig) -> tuple[UnderwaterDataModule, RestorerModule, L.Trainer]:
    """Instantiate every part of a training run from its config (no training)."""
    sampler = sampler_config(cfg.physics)
    stages = Stages(**OmegaConf.to_container(cfg.physics.stages))
    d = cfg.data
    for key, low in (("batch_size", 1), ("num_workers", 0)):  # crop_size: checked by Augment
        if not isinstance(d[key], int) or d[key] < low:
            raise InvalidParameterError(f"data.{key} must be an integer >= {low}, got {d[key]!r}")
    # the data group's keys from the config; objects built here are passed to the partial (Hydra
    # would turn the dataclasses into configs)
    try:
        model = hydra.utils.instantiate(cfg.model, _convert_="all")
    except InstantiationException as err:  # Hydra wraps the constructor's own one-line error
        if isinstance(err.__cause__, RUIGError):
            raise err.__cause__ from None
        raise
    dm = hydra.utils.instantiate(d, _partial_=True, _convert_="all")(sampler=sampler, stages=stages, seed=cfg.seed,
                                                                     with_veil=model.wants_veil,
                                                                     with_noiseless=model.wants_noiseless,
                                                                     with_real=model.wants_real)
    if cfg.data.crop_size % model.downsample_factor:
        raise InvalidParameterError(
            f"data.crop_size {cfg.data.crop_size} is not a multiple of the network's downsample_factor "
            f"{model.downsample_factor} (model.net: {dict(cfg.model.net)})")
    callbacks = [hydra.utils.instantiate(c) for c in (cfg.get("callbacks") or {}).values() if c is not None]
    callbacks.append(DatasetEpoch())
    loggers = [hydra.utils.instantiate(c) for c in (cfg.get("logger") or {}).values() if c is not None]
    if not loggers:  # LearningRateMonitor refuses to run without a logger; logger=none drops it
        callbacks = [c for c in callbacks if not isinstance(c, LearningRateMonitor)]
    extra = {}
    if cfg.train_steps is not None:
        extra["max_steps"] = model.optimizers_per_batch * int(cfg.train_steps)  # D and G steps both count
    trainer = hydra.utils.instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False, **extra)
    return dm, model, trainer


def check_resume_checkpoint(cfg: DictConfig) -> None:
    """Read the checkpoint that ``ckpt_path`` names (``last``: this run folder's last.ckpt,
    where one exists) weights-only before anything is built: a corrupt, truncated or foreign
    file, or one whose pickle would run code, is refused in one line naming it."""
    path = cfg.ckpt_path
    if path is None:
        return
    if path == "last":
        path = Path(cfg.paths.output_dir) / "checkpoints" / "last.ckpt"
        if not path.is_file():
            return  # Lightning starts afresh, with its warning
    ckpt = read_checkpoint(path)
    missing = [k for k in ("state_dict", "optimizer_states", "loops") if k not in ckpt]
    if missing:
        raise InputFileError(path, f"not a training checkpoint to resume from (no {', '.join(missing)}; "
                                   "exported weights are for ruig-restore and ruig-evaluate)")


def train(cfg: DictConfig) -> float | None:
    """Fit the restorer; returns ``cfg.monitor`` from the last validation."""
    if cfg.ckpt_path not in (None, "last") and not Path(cfg.ckpt_path).is_file():
        raise InputFileError(cfg.ckpt_path, "no such checkpoint to resume from (use a path or ckpt_path=last)")
    check_resume_checkpoint(cfg)
    L.seed_everything(cfg.seed, workers=True)
    torch.set_num_threads(max(1, min(torch.get_num_threads(), os.cpu_count() or 1)))
    dm, model, trainer = build(cfg)
    # weights_only=True explicitly: tensors and plain values only, whatever the environment
    # says (TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD cannot turn an explicit True into unpickling).
    trainer.fit(model, datamodule=dm, ckpt_path=cfg.ckpt_path, weights_only=True)
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if torch.as_tensor(v).numel() == 1}
    metrics["global_step"] = trainer.global_step
    metrics["batches_trained"] = trainer.global_step // model.optimizers_per_batch  # a GAN steps twice per batch
    if trainer.is_global_zero:
        write_text_atomic(Path(cfg.paths.output_dir) / "metrics.json", json.dumps(metrics, indent=1, sort_keys=True))
    return metrics.get(cfg.monitor)
