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
        "reproducibility": reproducibility(cfg),
    }


def reproducibility(cfg: DictConfig) -> dict[str, Any]:
    """What decides whether a rerun gives the same numbers: the seed, the trainer's deterministic mode
    and precision, the data-loading workers, the CPU threads and the library versions. On the CPU in
    fp32 a rerun with the same seed, threads and versions reproduces ``metrics.json`` exactly (README,
    "Reproducible runs"); bf16 / GPU kernels need ``trainer.deterministic=true``."""
    import platform

    import albumentations
    import numpy
    import timm

    return {
        "seed": cfg.get("seed"),
        "deterministic": cfg.trainer.get("deterministic", False),
        "precision": str(cfg.trainer.get("precision")),
        "accelerator": str(cfg.trainer.get("accelerator")),
        "num_workers": cfg.get("data", {}).get("num_workers"),
        "torch_threads": torch.get_num_threads(),
        "versions": {"python": platform.python_version(), "torch": torch.__version__, "lightning": L.__version__,
                     "numpy": numpy.__version__, "albumentations": albumentations.__version__,
                     "timm": timm.__version__},
    }


def setup_run(cfg: DictConfig) -> None:
    L.seed_everything(cfg.seed, workers=True)
    torch.set_float32_matmul_precision(cfg.get("float32_matmul_precision", "high"))
