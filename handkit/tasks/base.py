"""The shared part of the handkit LightningModules: construction from the task config, the
training step over a dict of named loss terms, the val / test dispatch and the optimiser."""

from __future__ import annotations

import abc
from typing import Any

import lightning as L
import torch
from torch import nn

from handkit.checks import check_loss_weights
from handkit.inference import InferencePath, map_floating_tensors
from handkit.tasks.optim import check_optimizer, multistep_optimizer


class HandTask(L.LightningModule, abc.ABC):
    """Base LightningModule of a handkit task (the ``task`` config group); subclasses take the same
    keyword arguments.

    model: the network (built from the ``model`` group). codec: the target settings the task
    encodes each batch with (:mod:`handkit.codecs`). loss: the loss weights and switches.
    optimizer: ``lr``, ``weight_decay``, ``milestones``, ``gamma``, ``interval``
    (:func:`handkit.tasks.optim.multistep_optimizer`). metric: the evaluation protocol. monitor: the
    metric checkpointing maximises. The YAML (``conf/task/*.yaml``) holds every default.

    Subclasses implement :meth:`losses` (the loss terms of a batch) and the evaluation hooks
    :meth:`evaluation_step` (accumulate one batch of stage ``val`` / ``test``) and
    :meth:`finish_evaluation` (score and log a stage), and call the network through
    :meth:`run_model`. Under DDP each rank sees a shard of the split: the evaluation hooks keep
    per-sample outputs in a :class:`handkit.tasks.gather.SampleStore` and score the gathered split
    (every rank computes the same numbers), logged through :meth:`log_evaluation`.

    ``inference``: an execution path (:class:`handkit.inference.InferencePath`) for the test
    stage, set by ``handkit-eval``: the network is prepared for it (BN folded, cast once, memory
    layout) when testing starts; None (training) runs it as built.

    ``channels_last``: train (and validate) in the NHWC memory layout: the network's 4-D weights
    from the start of fitting and its 4-D floating inputs (:meth:`run_model`) are channels-last.
    Same maths, a different summation order in the convolutions (results differ by rounding);
    oneDNN's CPU convolutions and tensor-core GPUs run faster in it (the training rows of
    reports/perf.md).
    """

    inference: InferencePath | None = None

    def __init__(
        self,
        model: nn.Module,
        codec: dict[str, Any],
        loss: dict[str, Any],
        optimizer: dict[str, Any],
        metric: dict[str, Any],
        monitor: str,
        channels_last: bool = False,
    ):
        super().__init__()
        self.save_hyperparameters(ignore=["model"])
        self.model = model
        self.monitor = monitor
        self.codec_args = dict(codec)
        self.loss_args = dict(loss)
        self.optim_args = dict(optimizer)
        check_optimizer(self.optim_args)
        check_loss_weights("task.loss", self.loss_args)
        self.metric_args = dict(metric)
        if not isinstance(channels_last, bool):
            raise TypeError(f"task.channels_last must be true or false, got {channels_last!r}")
        self.channels_last = channels_last

    def forward(self, images: torch.Tensor) -> dict[str, Any]:
        return self.run_model(images)

    def run_model(self, x: Any) -> Any:
        """The network on ``x``: as built (4-D inputs made NHWC under ``channels_last``), or on
        :attr:`inference` (inputs cast in, bf16 outputs back as float32)."""
        if self.inference is not None:
            return self.inference.run(self.model, x)
        if self.channels_last:
            x = map_floating_tensors(x, lambda t: t.contiguous(memory_format=torch.channels_last) if t.ndim == 4 else t)
        return self.model(x)

    def on_fit_start(self) -> None:
        if self.channels_last:
            self.model.to(memory_format=torch.channels_last)

    def on_test_start(self) -> None:
        if self.inference is not None:  # after Lightning restored the checkpoint's weights
            self.inference.prepare(self.model)

    @abc.abstractmethod
    def losses(self, batch: dict[str, Any]) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
        """The network outputs of ``batch`` and its loss terms: named unweighted terms plus
        ``loss``, the weighted total that is optimised."""

    def batch_size(self, batch: dict[str, Any]) -> int:
        """Samples in ``batch`` (for logging)."""
        return len(batch["image"])

    def training_step(self, batch: dict[str, Any], batch_idx: int) -> torch.Tensor:
        _, terms = self.losses(batch)
        n = self.batch_size(batch)
        # sync_dist: under DDP the logged terms are the mean over every rank's batch (one process:
        # no-op)
        self.log_dict({f"train/{k}": v for k, v in terms.items() if k != "loss"}, batch_size=n, sync_dist=True)
        self.log("train/loss", terms["loss"], prog_bar=True, batch_size=n, sync_dist=True)
        return terms["loss"]

    def log_evaluation_loss(self, stage: str, loss: torch.Tensor, batch_size: int) -> None:
        """The stage's loss: the batch-size-weighted mean over the stage's batches of every rank (under
        DDP it includes the sampler's padding repeats and batches group samples differently, so it is
        the training objective on the split, not one of the metrics that equal a single-process run)."""
        self.log(f"{stage}/loss", loss, batch_size=batch_size, prog_bar=stage == "val", sync_dist=True)

    def log_evaluation(self, metrics: dict[str, float]) -> None:
        """Log metrics scored on the gathered split. Every rank holds the same values; ``sync_dist``
        with ``max`` keeps them exactly (a mean of equal float32 values can round) and usable as the
        checkpoint monitor on every rank."""
        self.log_dict(metrics, sync_dist=True, reduce_fx="max")

    @abc.abstractmethod
    def evaluation_step(self, stage: str, batch: dict[str, Any]) -> None:
        """Accumulate one batch of stage ``val`` / ``test``."""

    @abc.abstractmethod
    def finish_evaluation(self, stage: str) -> None:
        """Score the accumulated stage and log its metrics."""

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        self.evaluation_step("val", batch)

    def test_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        self.evaluation_step("test", batch)

    def on_validation_epoch_end(self) -> None:
        self.finish_evaluation("val")

    def on_test_epoch_end(self) -> None:
        self.finish_evaluation("test")

    def configure_optimizers(self) -> dict[str, Any]:
        return multistep_optimizer(self.parameters(), self.optim_args)
