"""The training app's callbacks that follow how a run counts its length: optimizer steps when it is
step-limited (``trainer.max_epochs: -1`` with ``trainer.max_steps: N``, as ``preset=cpu``), epochs
otherwise (``conf/callbacks/default.yaml`` selects them)."""

from __future__ import annotations

from typing import Any

import lightning as L
from lightning.pytorch.callbacks import ModelCheckpoint, RichProgressBar


def step_limited(trainer: L.Trainer) -> bool:
    """True when ``max_steps`` ends the run and the epoch count is unbounded (``max_epochs`` -1 / None)."""
    return trainer.max_steps > 0 and trainer.max_epochs in (None, -1)


class StepProgressBar(RichProgressBar):
    """Rich progress bar whose training bar reads ``Steps 300/800`` (optimizer steps of ``max_steps``,
    across epoch boundaries) on a step-limited run, instead of Lightning's ``Epoch 3/-2``; the
    epoch bar of :class:`RichProgressBar` otherwise."""

    description = "Steps"

    def on_train_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if not step_limited(trainer):
            super().on_train_epoch_start(trainer, pl_module)
            return
        self._show_steps(trainer)

    def on_train_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule, outputs: Any, batch: Any,
                           batch_idx: int) -> None:
        if not step_limited(trainer):
            super().on_train_batch_end(trainer, pl_module, outputs, batch, batch_idx)
            return
        self._show_steps(trainer)
        self._update_metrics(trainer, pl_module)
        self.refresh()

    def _show_steps(self, trainer: L.Trainer) -> None:
        """One bar for the whole run: created once with total ``max_steps``, set to ``global_step``."""
        if self.is_disabled or self.progress is None:
            return
        if self.train_progress_bar_id is None:
            self.train_progress_bar_id = self._add_task(trainer.max_steps, self.description)
        self.progress.update(self.train_progress_bar_id, completed=trainer.global_step, visible=True)
        self.refresh()


class RunCheckpoint(ModelCheckpoint):
    """:class:`ModelCheckpoint` whose files are named by the run's unit when ``filename`` is not set:
    ``step000800.ckpt`` on a step-limited run, ``epoch003.ckpt`` otherwise (plus ``last.ckpt``)."""

    def setup(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        if self.filename is None:
            self.filename = "step{step:06d}" if step_limited(trainer) else "epoch{epoch:03d}"
        super().setup(trainer, pl_module, stage)
