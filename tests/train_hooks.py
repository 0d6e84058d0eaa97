"""A Lightning callback that the resume test hands to ``ruig-train`` (``+callbacks.kill=...``,
with this folder on PYTHONPATH): the training process kills itself with SIGKILL at a
known step, as a crash or an out-of-memory kill would, at the same point on any machine."""

from __future__ import annotations

import os
import signal

import lightning as L


class SigkillAt(L.Callback):
    """SIGKILL the process at the start of the first batch at or past ``global_step``."""

    def __init__(self, global_step: int):
        self.global_step = int(global_step)

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if trainer.global_step >= self.global_step:
            os.kill(os.getpid(), signal.SIGKILL)
