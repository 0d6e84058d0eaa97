"""The restorer's training as a LightningModule (manual optimisation).

The network, the optimizer and the discriminator are given as plain settings
(``model.net: {_target_: ruig.nn.AffineRestorer, ...}``, ``model.optimizer: {_target_:
torch.optim.Adam, ...}``), stored in the checkpoint as they are and built by the module: the
networks through :data:`ruig.nn.NETWORKS`. The loss is a weighted list of terms
(``model.losses``, :mod:`ruig.lit.losses`).

With ``model.discriminator`` set it is the RUIG paper's conditional GAN (Desai et al. 2021,
Eq. 9; Isola et al. 2017): ``E[log D(x, y)] + E[log(1 - D(x, G(x)))]`` plus the weighted
pixel terms (pix2pix: ``100 * |y - G(x)|_1``); the discriminator loss is halved. One D step
on the detached fake, then one G step per batch. Under manual optimisation Lightning's
``global_step`` counts both optimizers' steps, so it is then twice the number of batches.
Without a discriminator it is a plain regression restorer.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import hydra
import lightning as L
import numpy as np
import torch
import torch.nn.functional as F
from torchmetrics import Metric, MetricCollection
from torchmetrics.functional.image import peak_signal_noise_ratio, structural_similarity_index_measure
from torchmetrics.image import PeakSignalNoiseRatio, StructuralSimilarityIndexMeasure

from ruig.errors import InvalidParameterError, UnknownNameError
from ruig.lit.checkpoint import CHECKPOINT_KIND
from ruig.lit.losses import REAL_TERMS, check_losses, pixel_loss, real_cast_free, real_colour
from ruig.nn.registry import RangedNet, build_network, plain_spec
from ruig.optics.spectra import WATER_TYPES

GAN_MODES = ("vanilla", "lsgan")
#: The optimizer when ``model.optimizer`` is not given (the affine restorer's settings).
DEFAULT_OPTIMIZER = {"_target_": "torch.optim.Adam", "lr": 5e-4, "betas": [0.9, 0.999]}


class PerWaterTypeMean(Metric):
    """Mean of per-image scores for each water type; DDP-safe (fixed-size sum/count states,
    so every rank takes part in the same reductions whatever types it saw)."""

    full_state_update = False

    def __init__(self, types: tuple[str, ...] = WATER_TYPES):
        super().__init__()
        self.types = tuple(types)
        self.add_state("total", torch.zeros(len(types), dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", torch.zeros(len(types), dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, scores: torch.Tensor, waters: list[str]) -> None:
        idx = torch.tensor([self.types.index(w) for w in waters], device=scores.device)
        self.total.index_add_(0, idx, scores.detach().double())
        self.count.index_add_(0, idx, torch.ones_like(scores, dtype=torch.float64))

    def compute(self) -> dict[str, torch.Tensor]:
        return {w: (self.total[i] / self.count[i]).float() for i, w in enumerate(self.types) if self.count[i] > 0}


def _image_metrics() -> MetricCollection:
    return MetricCollection({
        "psnr": PeakSignalNoiseRatio(data_range=1.0, reduction="elementwise_mean", dim=(1, 2, 3)),
        "ssim": StructuralSimilarityIndexMeasure(data_range=1.0),
    })


def constant_then_linear(epochs_constant: int, epochs_decay: int):
    """pix2pix's schedule: factor 1 for ``epochs_constant`` epochs, then linearly to 0."""

    def factor(epoch: int) -> float:
        return max(0.0, 1.0 - max(0, epoch + 1 - epochs_constant) / float(epochs_decay + 1))

    return factor


class RestorerModule(RangedNet, L.LightningModule):
    """Trains a restorer: degraded underwater sRGB -> clean sRGB (both in [0, 1]).

    ``net``, ``discriminator`` (``None``: no adversarial term) and ``optimizer`` are plain
    settings with a ``_target_``; ``losses`` maps term names to weights. Every argument is
    stored in the checkpoint's hyperparameters, and :func:`ruig.lit.load_restorer` rebuilds
    the network from ``net`` alone. ``forward``, ``downsample_factor`` and ``whole_image``
    are :class:`~ruig.nn.registry.RangedNet`'s ([0, 1] in and out).
    """

    def __init__(self, net: Mapping, losses: Mapping, optimizer: Mapping | None = None,
                 discriminator: Mapping | None = None, gan_mode: str = "vanilla", epochs_constant: int = 100,
                 epochs_decay: int = 100, grad_clip: float | None = None, sample_grid: int = 4,
                 noiseless_loss: bool = False):
        super().__init__()
        net = plain_spec(net)
        discriminator = plain_spec(discriminator) if discriminator is not None else None
        optimizer = plain_spec(optimizer) if optimizer is not None else dict(DEFAULT_OPTIMIZER)
        losses = plain_spec(losses)
        if gan_mode not in GAN_MODES:
            raise UnknownNameError("gan_mode", gan_mode, GAN_MODES)
        weights = check_losses(losses)
        if ("gan" in weights) != (discriminator is not None):
            raise InvalidParameterError("model.losses.gan and model.discriminator go together: set both "
                                        "(a conditional GAN) or neither (a regression restorer)")
        if not isinstance(optimizer, Mapping) or "_target_" not in optimizer:
            raise InvalidParameterError(f"model.optimizer must be a mapping with a _target_, got {optimizer!r}")
        self.save_hyperparameters({"net": net, "losses": losses, "optimizer": optimizer,
                                   "discriminator": discriminator, "gan_mode": gan_mode,
                                   "epochs_constant": epochs_constant, "epochs_decay": epochs_decay,
                                   "grad_clip": grad_clip, "sample_grid": sample_grid,
                                   "noiseless_loss": bool(noiseless_loss)})
        self.automatic_optimization = False
        self.loss_weights = weights  # {term: weight}, the zero-weight terms dropped
        self.net = build_network(net, "model.net")
        self.discriminator = build_network(discriminator, "model.discriminator") if discriminator else None
        # losses.veil: a head on the affine restorer's global features predicts the colour of
        # open water in the input (the render knows it exactly: batch["veil"]); training only.
        self.veil_head = None
        if "veil" in weights:
            if not hasattr(self.net, "global_width") or discriminator is not None:
                raise InvalidParameterError("model.losses.veil needs a network with a global branch "
                                            "(ruig.nn.AffineRestorer) and no discriminator")
            self.veil_head = torch.nn.Linear(self.net.global_width, 3)
        # noiseless_loss: the transforms predicted from the noisy render are applied to the same
        # render without noise for the loss (batch["noiseless"]), so that the loss does not charge
        # the restorer for amplifying noise it cannot remove: a real photograph's reference is
        # its input transformed, noise and all.
        for name in REAL_TERMS:
            if name in weights and discriminator is not None:
                raise InvalidParameterError(f"model.losses.{name} needs a regression restorer (no discriminator)")
        if noiseless_loss and (not hasattr(self.net, "apply_coefficients") or discriminator is not None):
            raise InvalidParameterError("model.noiseless_loss needs a restorer that predicts colour transforms "
                                        "(ruig.nn.AffineRestorer) and no discriminator")
        self.val_restored = _image_metrics()
        self.val_input = _image_metrics()
        self.val_type_psnr, self.val_type_ssim = PerWaterTypeMean(), PerWaterTypeMean()
        self._grid_batch: dict | None = None

    # ------------------------------------------------------------------- training
    def _gan_loss(self, logits: torch.Tensor, real: bool) -> torch.Tensor:
        target = torch.ones_like(logits) if real else torch.zeros_like(logits)
        if self.hparams.gan_mode == "lsgan":
            return F.mse_loss(logits, target)
        return F.binary_cross_entropy_with_logits(logits, target)

    def _optimizer(self, params) -> torch.optim.Optimizer:
        try:
            return hydra.utils.instantiate(self.hparams.optimizer, params=params, _convert_="all")
        except Exception as err:  # Hydra wraps the import or the constructor's error
            cause = err.__cause__ or err
            raise InvalidParameterError(f"model.optimizer {dict(self.hparams.optimizer)!r} cannot be built: "
                                        f"{str(cause).splitlines()[0][:200]}") from None

    def configure_optimizers(self):
        hp = self.hparams
        g_params = list(self.net.parameters()) + (list(self.veil_head.parameters()) if self.veil_head else [])
        opt_g = self._optimizer(g_params)
        rule = constant_then_linear(hp.epochs_constant, hp.epochs_decay)
        if self.discriminator is None:
            return [opt_g], [torch.optim.lr_scheduler.LambdaLR(opt_g, rule)]
        opt_d = self._optimizer(self.discriminator.parameters())
        return [opt_g, opt_d], [torch.optim.lr_scheduler.LambdaLR(opt_g, rule), torch.optim.lr_scheduler.LambdaLR(opt_d, rule)]

    @property
    def wants_veil(self) -> bool:
        """True when training needs the batches' open-water colours (``batch["veil"]``)."""
        return self.veil_head is not None

    @property
    def wants_real(self) -> bool:
        """True when training needs real degraded crops with each batch (``batch["real"]``)."""
        return any(name in self.loss_weights for name in REAL_TERMS)

    @property
    def wants_noiseless(self) -> bool:
        """True when training needs the batches' renders without noise (``batch["noiseless"]``)."""
        return bool(self.hparams.noiseless_loss)

    @property
    def optimizers_per_batch(self) -> int:
        """Optimizer steps per batch (Lightning's ``global_step`` counts each)."""
        return 1 if self.discriminator is None else 2

    def _step(self, opt, loss: torch.Tensor) -> None:
        opt.zero_grad(set_to_none=True)
        self.manual_backward(loss)
        if self.hparams.grad_clip:
            self.clip_gradients(opt, gradient_clip_val=self.hparams.grad_clip, gradient_clip_algorithm="norm")
        opt.step()

    def generator_loss(self, batch: dict) -> tuple[torch.Tensor, dict]:
        """The regression restorer's loss on ``batch`` (no discriminator) and its terms by name."""
        w = self.loss_weights
        if self.wants_real:
            loss, parts = self._generator_loss(batch)
            restored = self(batch["real"])
            if "real_colour" in w:
                parts["loss_real_colour"] = real_colour(restored, batch["real_classes"], batch["real_reference"])
                loss = loss + w["real_colour"] * parts["loss_real_colour"]
            if "real_cast_free" in w:  # open water scored against the crop's own water (its input)
                parts["loss_real_cast_free"] = real_cast_free(restored, batch["real_classes"], batch["real_reference"],
                                                              degraded=batch["real"])
                loss = loss + w["real_cast_free"] * parts["loss_real_cast_free"]
            return loss, parts
        return self._generator_loss(batch)

    def _generator_loss(self, batch: dict) -> tuple[torch.Tensor, dict]:
        x, y, w = batch["degraded"], batch["clean"], self.loss_weights
        if self.veil_head is None and not self.wants_noiseless:
            return pixel_loss(w, self(x), y)
        coeffs, g = self.net.coefficients(x, with_global=True)
        # the transforms read from the noisy input, scored on the noise-free render (noiseless_loss)
        loss, parts = pixel_loss(w, self.net.apply_coefficients(batch["noiseless"] if self.wants_noiseless else x,
                                                                coeffs), y)
        if self.veil_head is not None:
            # the water's colour as the input records it, in sRGB: an estimate of the cast that
            # the global branch must carry (the render's exact value as the target)
            parts["loss_veil"] = F.l1_loss(torch.sigmoid(self.veil_head(g)), batch["veil"])
            loss = loss + w["veil"] * parts["loss_veil"]
        return loss, parts

    def training_step(self, batch: dict, batch_idx: int) -> None:
        x, y = batch["degraded"], batch["clean"]
        w = self.loss_weights
        if self.discriminator is None:
            loss_g, parts = self.generator_loss(batch)
            self._step(self.optimizers(), loss_g)
            self._log_losses({"loss_g": loss_g, **parts}, x.shape[0])
            return
        opt_g, opt_d = self.optimizers()
        fake = self(x)

        self.toggle_optimizer(opt_d)
        loss_d = 0.5 * (self._gan_loss(self.discriminator(x, y), True)
                        + self._gan_loss(self.discriminator(x, fake.detach()), False))
        self._step(opt_d, loss_d)
        self.untoggle_optimizer(opt_d)

        self.toggle_optimizer(opt_g)
        loss_gan = self._gan_loss(self.discriminator(x, fake), True)
        loss_reg, parts = pixel_loss(w, fake, y)
        loss_g = w["gan"] * loss_gan + loss_reg
        self._step(opt_g, loss_g)
        self.untoggle_optimizer(opt_g)

        self._log_losses({"loss_d": loss_d, "loss_g": loss_g, "loss_g_gan": loss_gan, **parts}, x.shape[0])

    def _log_losses(self, losses: dict, batch_size: int) -> None:
        for name, value in losses.items():
            if not torch.isfinite(value):
                raise FloatingPointError(f"{name} is {float(value)} at step {self.global_step}")
            self.log(f"train/{name}", value, prog_bar=name in ("loss_d", "loss_l1"), batch_size=batch_size)

    def _schedulers(self) -> list:
        scheds = self.lr_schedulers()
        return scheds if isinstance(scheds, list) else [scheds]

    def on_train_start(self) -> None:
        # A checkpoint written at an epoch's last batch (every_n_train_steps, or at the epoch's
        # end, where callbacks run before this module's hook) holds the schedulers from before
        # that epoch's step, and the run resumes at the next epoch: catch up, so that a resumed
        # schedule is where an uninterrupted one would be.
        for sched in self._schedulers():
            while sched.last_epoch < self.current_epoch:
                sched.step()

    def on_train_epoch_end(self) -> None:
        for sched in self._schedulers():
            sched.step()  # by hand: manual optimisation does not step schedulers

    # ----------------------------------------------------------------- validation
    def validation_step(self, batch: dict, batch_idx: int) -> None:
        x, y = batch["degraded"], batch["clean"]
        restored = self(x).clamp(0, 1)
        self.val_restored.update(restored, y)
        self.val_input.update(x, y)
        waters = [p["water"] for p in batch["params"]]
        psnr = peak_signal_noise_ratio(restored, y, data_range=1.0, reduction="none", dim=(1, 2, 3))
        ssim = structural_similarity_index_measure(restored, y, data_range=1.0, reduction="none")
        self.val_type_psnr.update(psnr, waters)
        self.val_type_ssim.update(ssim, waters)
        if batch_idx == 0:
            n = self.hparams.sample_grid
            self._grid_batch = {"degraded": x[:n].cpu(), "restored": restored[:n].cpu(), "clean": y[:n].cpu(),
                                "psnr": psnr[:n].tolist(), "input_psnr": peak_signal_noise_ratio(
                                    x[:n], y[:n], data_range=1.0, reduction="none", dim=(1, 2, 3)).tolist(),
                                "what": [f"{p['water']} {p['depth_m']:.1f} m" for p in batch["params"][:n]]}

    def on_validation_epoch_end(self) -> None:
        # torchmetrics reduces across ranks in compute(); every rank computes every metric.
        restored, inp = self.val_restored.compute(), self.val_input.compute()
        self.log_dict({f"val/{k}": v for k, v in restored.items()})
        self.log_dict({f"val/input_{k}": v for k, v in inp.items()})
        self.log("val/psnr_gain", restored["psnr"] - inp["psnr"])
        for name, metric in (("psnr", self.val_type_psnr), ("ssim", self.val_type_ssim)):
            self.log_dict({f"val_type/{w}_{name}": v for w, v in metric.compute().items()})
            metric.reset()
        self.val_restored.reset()
        self.val_input.reset()
        if self._grid_batch is not None and not self.trainer.sanity_checking:
            root = Path(self.trainer.log_dir or self.trainer.default_root_dir)  # a collective under DDP: all ranks
            if self.trainer.is_global_zero:
                self._save_grid(root)

    def _save_grid(self, root: Path) -> None:
        """degraded | restored | clean, one row per sample, each tile captioned (water type,
        vertical depth, PSNR against the clean image), as a PNG (logger-agnostic)."""
        from ruig.io import label_tile, write_image

        g = self._grid_batch
        rows = [torch.cat([label_tile(g["degraded"][i], f"{g['what'][i]} input {g['input_psnr'][i]:.1f} dB"),
                           label_tile(g["restored"][i], f"restored {g['psnr'][i]:.1f} dB"),
                           label_tile(g["clean"][i], "clean")], 2) for i in range(len(g["clean"]))]
        grid = (torch.cat(rows, 1).permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
        path = root / "val_samples" / f"epoch{self.current_epoch:04d}_step{self.global_step:08d}.png"
        write_image(path, grid)  # makes the folder

    # ----------------------------------------------------------------- checkpoints
    def on_save_checkpoint(self, checkpoint: dict) -> None:
        checkpoint["ruig_kind"] = CHECKPOINT_KIND  # what ruig.lit.checkpoint.load_restorer checks
