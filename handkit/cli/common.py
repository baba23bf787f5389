"""Shared pieces of the training and evaluation apps: the trainer, the seed, the metrics record."""

from __future__ import annotations

from typing import Any

import hydra
import lightning as L
import torch
from omegaconf import DictConfig, OmegaConf


def build_trainer(cfg: DictConfig, **overrides: Any) -> L.Trainer:
    loggers = [hydra.utils.instantiate(c) for c in (cfg.get("logger") or {}).values()]
    callbacks = [hydra.utils.instantiate(c) for c in (cfg.get("callbacks") or {}).values()]
    return hydra.utils.instantiate(cfg.trainer, logger=loggers or False, callbacks=callbacks, **overrides)


def run_record(cfg: DictConfig, datamodule: L.LightningDataModule, task: L.LightningModule,
               metrics: dict[str, dict[str, float]], summary: dict[str, Any]) -> dict[str, Any]:
    """The metrics-file record (handkit.metrics.record) of a fit or an evaluation."""
    return {
        "task": type(task).__name__,
        "experiment": cfg.get("experiment_name"),
        "dataset": str(datamodule.root),
        "protocol": OmegaConf.to_container(cfg.task.get("metric", {}), resolve=True),
        "metrics": metrics,
        "curves": getattr(task, "curves", {}),
        "speed": getattr(task, "speed", {}),
        "summary": summary,
    }


def setup_run(cfg: DictConfig) -> None:
    L.seed_everything(cfg.seed, workers=True)
    torch.set_float32_matmul_precision(cfg.get("float32_matmul_precision", "high"))
