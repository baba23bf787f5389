"""The training app's callbacks that follow how a run counts its length: optimizer steps when it is
step-limited (``trainer.max_epochs: -1`` with ``trainer.max_steps: N``, as ``preset=cpu``), epochs
otherwise (``conf/callbacks/default.yaml`` selects them)."""

from __future__ import annotations

import logging
import sys
import time
from typing import Any

import lightning as L
from lightning.pytorch.callbacks import ModelCheckpoint, RichProgressBar


def step_limited(trainer: L.Trainer) -> bool:
    """True when ``max_steps`` ends the run and the epoch count is unbounded (``max_epochs`` -1 / None)."""
    return trainer.max_steps > 0 and trainer.max_epochs in (None, -1)


log = logging.getLogger("handkit.progress")


def progress_line(step: int, total: int, per_step_s: float | None, metrics: dict[str, Any]) -> str:
    """``step 300/3000 (10%), train/loss 2.31, 2.10 s/step, about 1:34:30 left`` (``total`` <= 0: not
    step-limited; ``per_step_s``: seconds per step so far, None before a step; ``metrics``: the
    progress bar's numbers, of which the losses are shown)."""
    parts = [f"step {step}/{total} ({100.0 * step / total:.0f}%)" if total > 0 else f"step {step}"]
    parts += [f"{k} {float(v):.4g}" for k, v in metrics.items() if "loss" in k]
    if per_step_s is not None:
        parts.append(f"{per_step_s:.2f} s/step")
        if total > step:
            left = int(per_step_s * (total - step))
            parts.append(f"about {left // 3600}:{left // 60 % 60:02d}:{left % 60:02d} left")
    return ", ".join(parts)


class StepProgressBar(RichProgressBar):
    """Rich progress bar whose training bar reads ``Steps 300/800`` (optimizer steps of ``max_steps``,
    across epoch boundaries) on a step-limited run, instead of Lightning's ``Epoch 3/-2``; the
    epoch bar of :class:`RichProgressBar` otherwise. Outside a terminal (nohup, SLURM, a pipe), where
    Rich would print only at the end, it logs a :func:`progress_line` every ``log_every_percent`` percent of
    the run's steps instead (and one per epoch on an epoch-limited run)."""

    description = "Steps"

    def __init__(self, *args: Any, log_every_percent: float = 5.0, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.log_every_percent = log_every_percent
        self._start: tuple[int, float] | None = None  # (global step, time) of this process's first step
        self._logged_step = -1

    @staticmethod
    def in_terminal() -> bool:
        return sys.stdout.isatty()

    def _log_progress(self, trainer: L.Trainer, pl_module: L.LightningModule, every: int) -> None:
        step = trainer.global_step
        if self._start is None:
            self._start = (step, time.perf_counter())
        if self.in_terminal() or step == self._logged_step or (every > 0 and step % every):
            return
        self._logged_step = step
        done = step - self._start[0]
        per_step = (time.perf_counter() - self._start[1]) / done if done else None
        line = progress_line(step, trainer.max_steps if step_limited(trainer) else -1, per_step,
                             self.get_metrics(trainer, pl_module))
        log.info(line if step_limited(trainer) else f"epoch {trainer.current_epoch}, {line}")

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        super().on_train_epoch_end(trainer, pl_module)
        if not step_limited(trainer):
            self._log_progress(trainer, pl_module, every=0)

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
        self._log_progress(trainer, pl_module, every=max(1, round(trainer.max_steps * self.log_every_percent / 100)))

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
    ``step000800.ckpt`` on a step-limited run, ``epoch003.ckpt`` otherwise, and whose ``last.ckpt``
    is the last step: Lightning writes ``last`` only when a top-k checkpoint is written, so with
    ``save_top_k: 1`` it held the best step, and a run ending after its last validation lost its
    final steps. Here ``last.ckpt`` is rewritten after every validation and at the end of training,
    and on Ctrl-C or SIGTERM (one process) at the step reached, so ``ckpt_path=.../last.ckpt``
    resumes where the run stopped."""

    _last_file_step: int = -1  # the global step last.ckpt holds

    def setup(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        if self.filename is None:
            self.filename = "step{step:06d}" if step_limited(trainer) else "epoch{epoch:03d}"
        super().setup(trainer, pl_module, stage)

    def _save_last_checkpoint(self, trainer: L.Trainer, monitor_candidates: dict[str, Any]) -> None:
        super()._save_last_checkpoint(trainer, monitor_candidates)
        if self.save_last:
            self._last_file_step = trainer.global_step

    def _save_last_now(self, trainer: L.Trainer) -> None:
        """Write ``last.ckpt`` at the current step unless it holds it already (fitting only)."""
        from lightning.pytorch.trainer.states import TrainerFn

        if (not self.save_last or trainer.fast_dev_run or trainer.sanity_checking or trainer.global_step == 0
                or trainer.state.fn != TrainerFn.FITTING or self._last_file_step == trainer.global_step):
            return
        self._save_last_checkpoint(trainer, self._monitor_candidates(trainer))

    def on_validation_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        super().on_validation_end(trainer, pl_module)
        self._save_last_now(trainer)

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._save_last_now(trainer)

    def on_exception(self, trainer: L.Trainer, pl_module: L.LightningModule, exception: BaseException) -> None:
        super().on_exception(trainer, pl_module, exception)
        if isinstance(exception, (KeyboardInterrupt, SystemExit)) and trainer.world_size == 1:
            self._save_last_now(trainer)
