"""The restoration GAN as a LightningModule (manual optimisation, paper Eq. 9 + L1).

Loss (Desai et al. 2021, Eq. 9; Isola et al. 2017): the conditional GAN objective
``E[log D(x, y)] + E[log(1 - D(x, G(x)))]`` plus ``lambda_l1 * |y - G(x)|_1``; the
discriminator loss is halved. One D step on the detached fake, then one G step per batch.
Under manual optimisation Lightning's ``global_step`` counts both optimizers' steps, so it
is twice the number of batches trained.
"""

from __future__ import annotations

from pathlib import Path

import kornia
import lightning as L
import numpy as np
import torch
import torch.nn.functional as F
from torchmetrics import Metric, MetricCollection
from torchmetrics.functional.image import peak_signal_noise_ratio, structural_similarity_index_measure
from torchmetrics.image import PeakSignalNoiseRatio, StructuralSimilarityIndexMeasure

from ruig.errors import InvalidParameterError, UnknownNameError
from ruig.metrics.common import lab_statistics
from ruig.nn import AffineRestorer, PatchDiscriminator, UNetGenerator, init_weights
from ruig.optics.spectra import WATER_TYPES

#: The ``ruig_kind`` a RestorationGAN's Lightning checkpoint carries.
CHECKPOINT_KIND = "ruig.RestorationGAN"

GAN_MODES = ("vanilla", "lsgan")
#: ``unet``: pix2pix's U-Net (pixels out); ``affine``: :class:`~ruig.nn.AffineRestorer`
#: (smooth per-pixel colour transforms out).
GENERATORS = ("unet", "affine")


def build_generator(hp) -> torch.nn.Module:
    """The generator network named by the hyperparameters (a mapping or namespace)."""
    get = hp.get if hasattr(hp, "get") else lambda k, d=None: getattr(hp, k, d)
    if get("generator", "unet") == "affine":
        return AffineRestorer(get("width", 32), get("work_size", 128))
    return init_weights(UNetGenerator(3, 3, get("num_downs", 8), get("ngf", 64), get("norm", "batch"),
                                      get("dropout", 0.5)))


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


class RestorationGAN(L.LightningModule):
    """pix2pix-style restorer: degraded underwater sRGB -> clean sRGB (both in [0, 1]).

    Every constructor argument is a plain value stored in the checkpoint's hyperparameters;
    the networks are rebuilt from them (:func:`ruig.lit.checkpoint.load_restorer`).
    """

    def __init__(self, num_downs: int = 8, ngf: int = 64, ndf: int = 64, n_layers_d: int = 3, norm: str = "batch",
                 dropout: float = 0.5, gan_mode: str = "vanilla", lambda_l1: float = 100.0, lr: float = 1e-4,
                 beta1: float = 0.5, beta2: float = 0.999, epochs_constant: int = 100, epochs_decay: int = 100,
                 grad_clip: float | None = None, sample_grid: int = 4, generator: str = "unet",
                 width: int = 32, work_size: int = 128, lambda_gan: float = 1.0, lambda_ssim: float = 0.0,
                 lambda_lab: float = 0.0, lambda_stats: float = 0.0, lambda_veil: float = 0.0):
        super().__init__()
        if gan_mode not in GAN_MODES:
            raise UnknownNameError("gan_mode", gan_mode, GAN_MODES)
        if generator not in GENERATORS:
            raise UnknownNameError("generator", generator, GENERATORS)
        self.save_hyperparameters()
        self.automatic_optimization = False
        self.generator = build_generator(self.hparams)
        # lambda_gan = 0: a plain regression restorer, trained without a discriminator.
        self.discriminator = init_weights(PatchDiscriminator(6, ndf, n_layers_d, norm)) if lambda_gan > 0 else None
        # lambda_veil > 0: a head on the affine restorer's global features predicts the colour of
        # open water in the input (the render knows it exactly: batch["veil"]); training only.
        if lambda_veil > 0 and (generator != "affine" or lambda_gan > 0):
            raise InvalidParameterError("model.lambda_veil needs model.generator=affine (its global branch) "
                                        "and model.lambda_gan=0")
        self.veil_head = torch.nn.Linear(8 * width, 3) if lambda_veil > 0 else None
        self.val_restored = _image_metrics()
        self.val_input = _image_metrics()
        self.val_type_psnr, self.val_type_ssim = PerWaterTypeMean(), PerWaterTypeMean()
        self._grid_batch: dict | None = None

    # ------------------------------------------------------------------ inference
    def forward(self, degraded: torch.Tensor) -> torch.Tensor:
        """[0, 1] in, [0, 1] out; (B, 3, H, W) with H, W multiples of ``downsample_factor``."""
        if self.hparams.get("generator", "unet") == "affine":
            return self.generator(degraded)
        return (self.generator(degraded * 2 - 1) + 1) / 2

    @property
    def downsample_factor(self) -> int:
        return self.generator.downsample_factor

    @property
    def whole_image(self) -> bool:
        """True when the generator restores any image size in one pass (no tiling)."""
        return isinstance(self.generator, AffineRestorer)

    # ------------------------------------------------------------------- training
    def _gan_loss(self, logits: torch.Tensor, real: bool) -> torch.Tensor:
        target = torch.ones_like(logits) if real else torch.zeros_like(logits)
        if self.hparams.gan_mode == "lsgan":
            return F.mse_loss(logits, target)
        return F.binary_cross_entropy_with_logits(logits, target)

    def configure_optimizers(self):
        hp = self.hparams
        g_params = list(self.generator.parameters()) + (list(self.veil_head.parameters()) if self.veil_head else [])
        opt_g = torch.optim.Adam(g_params, lr=hp.lr, betas=(hp.beta1, hp.beta2))
        rule = constant_then_linear(hp.epochs_constant, hp.epochs_decay)
        if self.discriminator is None:
            return [opt_g], [torch.optim.lr_scheduler.LambdaLR(opt_g, rule)]
        opt_d = torch.optim.Adam(self.discriminator.parameters(), lr=hp.lr, betas=(hp.beta1, hp.beta2))
        return [opt_g, opt_d], [torch.optim.lr_scheduler.LambdaLR(opt_g, rule), torch.optim.lr_scheduler.LambdaLR(opt_d, rule)]

    @property
    def wants_veil(self) -> bool:
        """True when training needs the batches' open-water colours (``batch["veil"]``)."""
        return self.veil_head is not None

    @property
    def optimizers_per_batch(self) -> int:
        """Optimizer steps per batch (Lightning's ``global_step`` counts each)."""
        return 1 if self.discriminator is None else 2

    def _regression_loss(self, fake: torch.Tensor, y: torch.Tensor) -> tuple[torch.Tensor, dict]:
        hp = self.hparams
        loss_l1 = F.l1_loss(fake, y)
        parts = {"loss_l1": loss_l1}
        loss = hp.lambda_l1 * loss_l1
        if hp.get("lambda_ssim", 0.0) > 0:
            parts["loss_ssim"] = kornia.losses.ssim_loss(fake, y, window_size=11)
            loss = loss + hp.lambda_ssim * parts["loss_ssim"]
        if hp.get("lambda_lab", 0.0) > 0 or hp.get("lambda_stats", 0.0) > 0:
            lab_fake, lab_y = (kornia.color.rgb_to_lab(v.clamp(0, 1)) for v in (fake, y))  # D65
        if hp.get("lambda_lab", 0.0) > 0:
            # Mean absolute CIELab difference over 100: colour errors weighted as the eye (and
            # CIEDE2000) weighs them, where sRGB L1 underweights casts in dark areas.
            parts["loss_lab"] = F.l1_loss(lab_fake, lab_y) / 100.0
            loss = loss + hp.lambda_lab * parts["loss_lab"]
        if hp.get("lambda_stats", 0.0) > 0:
            # Per-image colourfulness and contrast: a per-pixel loss lets a restorer that is
            # unsure of the cast hedge towards grey and flat; this one does not.
            parts["loss_stats"] = (lab_statistics(lab_fake) - lab_statistics(lab_y)).abs().mean() / 100.0
            loss = loss + hp.lambda_stats * parts["loss_stats"]
        return loss, parts

    def training_step(self, batch: dict, batch_idx: int) -> None:
        x, y = batch["degraded"], batch["clean"]
        if self.discriminator is None:
            opt_g = self.optimizers()
            if self.veil_head is not None:
                coeffs, g = self.generator.coefficients(x, with_global=True)
                loss_g, parts = self._regression_loss(self.generator.apply_coefficients(x, coeffs), y)
                # the water's colour as the input records it, in sRGB: an estimate of the cast that
                # the global branch must carry (the render's exact value as the target)
                parts["loss_veil"] = F.l1_loss(torch.sigmoid(self.veil_head(g)), batch["veil"])
                loss_g = loss_g + self.hparams.lambda_veil * parts["loss_veil"]
            else:
                loss_g, parts = self._regression_loss(self(x), y)
            opt_g.zero_grad(set_to_none=True)
            self.manual_backward(loss_g)
            if self.hparams.grad_clip:
                self.clip_gradients(opt_g, gradient_clip_val=self.hparams.grad_clip, gradient_clip_algorithm="norm")
            opt_g.step()
            self._log_losses({"loss_g": loss_g, **parts}, x.shape[0])
            return
        opt_g, opt_d = self.optimizers()
        fake = self(x)

        self.toggle_optimizer(opt_d)
        loss_d = 0.5 * (self._gan_loss(self.discriminator(x, y), True)
                        + self._gan_loss(self.discriminator(x, fake.detach()), False))
        opt_d.zero_grad(set_to_none=True)
        self.manual_backward(loss_d)
        if self.hparams.grad_clip:
            self.clip_gradients(opt_d, gradient_clip_val=self.hparams.grad_clip, gradient_clip_algorithm="norm")
        opt_d.step()
        self.untoggle_optimizer(opt_d)

        self.toggle_optimizer(opt_g)
        loss_gan = self._gan_loss(self.discriminator(x, fake), True)
        loss_reg, parts = self._regression_loss(fake, y)
        loss_g = self.hparams.get("lambda_gan", 1.0) * loss_gan + loss_reg
        opt_g.zero_grad(set_to_none=True)
        self.manual_backward(loss_g)
        if self.hparams.grad_clip:
            self.clip_gradients(opt_g, gradient_clip_val=self.hparams.grad_clip, gradient_clip_algorithm="norm")
        opt_g.step()
        self.untoggle_optimizer(opt_g)

        self._log_losses({"loss_d": loss_d, "loss_g": loss_g, "loss_g_gan": loss_gan, **parts}, x.shape[0])

    def _log_losses(self, losses: dict, batch_size: int) -> None:
        for name, value in losses.items():
            if not torch.isfinite(value):
                raise FloatingPointError(f"{name} is {float(value)} at step {self.global_step}")
            self.log(f"train/{name}", value, prog_bar=name in ("loss_d", "loss_l1"), batch_size=batch_size)

    def on_train_epoch_end(self) -> None:
        scheds = self.lr_schedulers()
        for sched in scheds if isinstance(scheds, list) else [scheds]:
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
