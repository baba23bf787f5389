"""Shared pieces of the Hydra apps: config location, resolvers, building objects from a config."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import hydra
import lightning as L
import torch
from omegaconf import DictConfig, OmegaConf

CONF_DIR = str(Path(os.environ.get("HANDKIT_CONF", Path(__file__).resolve().parents[2] / "conf")))


def cpu_has_native_bf16() -> bool:
    """True when the CPU reports AMX-BF16 or AVX512-BF16 (bf16 autocast is then fast, not emulated)."""
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return "amx_bf16" in flags or "avx512_bf16" in flags


def register_resolvers() -> None:
    if not OmegaConf.has_resolver("handkit_cpu_precision"):
        OmegaConf.register_new_resolver("handkit_cpu_precision", lambda: "bf16-mixed" if cpu_has_native_bf16() else "32-true")
    if not OmegaConf.has_resolver("handkit_conf_dir"):  # teleop.yaml's search path for its groups
        OmegaConf.register_new_resolver("handkit_conf_dir", lambda: CONF_DIR)
    if not OmegaConf.has_resolver("handkit_num_classes"):
        OmegaConf.register_new_resolver("handkit_num_classes", detection_num_classes)


def detection_num_classes(classes: str) -> int:
    """Center heatmap channels of a detection class setup: ``hand`` -> 1, ``sides`` (left/right) -> 2."""
    setups = {"hand": 1, "sides": 2}
    if classes not in setups:
        raise ValueError(f"data.classes must be one of {sorted(setups)}, got {classes!r}")
    return setups[classes]


def build(cfg: DictConfig) -> tuple[L.LightningDataModule, L.LightningModule]:
    """Instantiate the DataModule and the task (with its network) from a composed config."""
    datamodule = hydra.utils.instantiate(cfg.data, _convert_="all")
    model = hydra.utils.instantiate(cfg.model, _convert_="all")
    task = hydra.utils.instantiate(cfg.task, model=model, _convert_="all")
    return datamodule, task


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
