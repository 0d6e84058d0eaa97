"""No-reference underwater image metrics (``docs/metrics.md``) as batched torch
functions and torchmetrics ``Metric`` classes. Report every value with its convention and
the evaluation resolution. PSNR and SSIM come from torchmetrics. On CPU tensors the default
conventions run their per-pixel passes in a C kernel (:mod:`ruig.metrics.kernel`; ``backend=`` chooses)."""

from ruig.metrics.ccf import CCF_CONVENTIONS, ccf
from ruig.metrics.common import BACKENDS, quantize_for_metrics
from ruig.metrics.modules import CCF, UCIQE, UIQM
from ruig.metrics.uciqe import UCIQE_CONVENTIONS, uciqe
from ruig.metrics.uiqm import UIQM_CONVENTIONS, uiqm

__all__ = ["BACKENDS", "CCF", "CCF_CONVENTIONS", "ccf", "UCIQE", "UCIQE_CONVENTIONS", "UIQM", "UIQM_CONVENTIONS",
           "quantize_for_metrics", "uciqe", "uiqm"]
