"""Shared pieces of the training and evaluation apps: the trainer, the seed, the metrics record, and
the one filter of known-harmless library warnings."""

from __future__ import annotations

import logging
import warnings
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
               metrics: dict[str, dict[str, float]], summary: dict[str, Any], trainer: L.Trainer) -> dict[str, Any]:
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
        "reproducibility": reproducibility(cfg, trainer),
    }


def reproducibility(cfg: DictConfig, trainer: L.Trainer) -> dict[str, Any]:
    """What decides whether a rerun gives the same numbers: the seed, the trainer's deterministic mode
    and precision, the processes (``world_size``: data-parallel ranks; the evaluation metrics gather the
    whole split, so they do not depend on it) and their strategy, the data-loading workers, the CPU
    threads and the library versions. On the CPU in
    fp32 a rerun with the same seed, threads and versions reproduces ``metrics.json`` exactly (README,
    Training, "Same seed, same numbers"); for GPU / bf16 kernels ``trainer.deterministic=true``."""
    import platform

    import albumentations
    import numpy
    import timm

    import handkit

    return {
        "seed": cfg.get("seed"),
        "deterministic": cfg.trainer.get("deterministic", False),
        "precision": str(cfg.trainer.get("precision")),
        "accelerator": str(cfg.trainer.get("accelerator")),
        "world_size": int(trainer.world_size),
        "strategy": type(trainer.strategy).__name__,
        "num_workers": cfg.get("data", {}).get("num_workers"),
        "torch_threads": torch.get_num_threads(),
        "versions": {"handkit": handkit.__version__, "python": platform.python_version(),
                     "torch": torch.__version__, "lightning": L.__version__, "numpy": numpy.__version__,
                     "albumentations": albumentations.__version__, "timm": timm.__version__},
    }


def setup_run(cfg: DictConfig) -> None:
    L.seed_everything(cfg.seed, workers=True)
    torch.set_float32_matmul_precision(cfg.get("float32_matmul_precision", "high"))


#: Library warnings that say nothing about a handkit run, as (message regex, category), each with why:
KNOWN_WARNINGS: list[tuple[str, type[Warning]]] = [
    # Lightning: fewer DataLoader workers than cores. The CPU preset uses 0 on purpose (its images are
    # cached in memory); data.num_workers is the knob on a bigger machine.
    (r".*does not have many workers which may be a bottleneck", UserWarning),
    # Lightning: a run with fewer batches than log_every_n_steps (tiny data, debug=limit / overfit).
    (r".*is smaller than the logging interval", UserWarning),
    # albumentations: the evaluation pipeline has no geometric transform for the keypoint processor.
    (r"Got processor for keypoints, but no transform to process it", UserWarning),
    # torch deprecates pytree's LeafSpec, which Lightning's own pytree helpers (2.6) still use.
    (r"`isinstance\(treespec, LeafSpec\)` is deprecated", FutureWarning),
    # Lightning on trainer.test(ckpt_path=...): handkit-eval loads weights only, no training callbacks.
    (r"Be aware that when using `ckpt_path`, callbacks used to create the checkpoint", UserWarning),
    # Lightning under DDP: trainer.test with a DistributedSampler repeats samples to even the shards;
    # the tasks gather the split and drop the repeats (handkit.tasks.gather), so the metrics are exact.
    (r"Using `DistributedSampler` with the dataloaders", UserWarning),
    # Lightning's MLflow logger, once per metric and step: MLflow stores pck@20 as pck20 (README, Training).
    (r"MLFlow only allows '_', '/', '.' and ' ' special characters in metric name", RuntimeWarning),
]
#: Library log lines that say nothing about a handkit run: logger name -> message prefixes.
KNOWN_LOG_LINES: dict[str, tuple[str, ...]] = {
    # Lightning's LitLogger advert (rank_zero_info; fabric's or pytorch's logger, whichever set it last)
    "lightning.pytorch.utilities.rank_zero": ("\N{ELECTRIC LIGHT BULB} Tip:",),
    "lightning.fabric.utilities.rank_zero": ("\N{ELECTRIC LIGHT BULB} Tip:",),
    # logger=mlflow: each run's own store starts without the experiment, which is then created
    "lightning.pytorch.loggers.mlflow": ("Experiment with name",),
}


class _DropLines(logging.Filter):
    def __init__(self, prefixes: tuple[str, ...]):
        super().__init__()
        self.prefixes = prefixes

    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.msg).startswith(self.prefixes)


_FILTERS = {name: _DropLines(prefixes) for name, prefixes in KNOWN_LOG_LINES.items()}


def filter_known_warnings(show: bool) -> None:
    """Hide :data:`KNOWN_WARNINGS` and :data:`KNOWN_LOG_LINES` for this process, or (``show``, the apps'
    ``show_warnings=true``) leave every warning and log line as the libraries emit them."""
    for name, line_filter in _FILTERS.items():
        if show:
            logging.getLogger(name).removeFilter(line_filter)
        else:
            logging.getLogger(name).addFilter(line_filter)
    if not show:
        for message, category in KNOWN_WARNINGS:
            warnings.filterwarnings("ignore", message=message, category=category)
