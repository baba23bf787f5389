"""A training run's network from its checkpoint: the run's saved ``config.yaml`` rebuilds it and
the checkpoint's ``model.*`` weights fill it."""

from __future__ import annotations

from pathlib import Path

import hydra
import torch
from omegaconf import OmegaConf
from torch import nn

from handkit.config import compose_config

MODEL_PREFIX = "model."  # every handkit task keeps its network as ``self.model``


def run_config_of(ckpt_path: Path) -> Path:
    """The ``config.yaml`` of the run a checkpoint belongs to (the nearest folder above it)."""
    for folder in Path(ckpt_path).resolve().parents:
        if (folder / "config.yaml").is_file():
            return folder / "config.yaml"
    raise FileNotFoundError(f"{ckpt_path}: no config.yaml in any folder above the checkpoint")


def model_from_checkpoint(ckpt_path: Path) -> nn.Module:
    """The network of a training run: built from the run's ``config.yaml``, ``model.*`` weights loaded."""
    ckpt_path = Path(ckpt_path)
    if not ckpt_path.is_file():
        raise FileNotFoundError(f"{ckpt_path}: checkpoint not found")
    run_cfg = OmegaConf.load(run_config_of(ckpt_path))
    model = hydra.utils.instantiate(run_cfg.model, _convert_="all")
    state = torch.load(ckpt_path, map_location="cpu", weights_only=True).get("state_dict", {})
    weights = {k[len(MODEL_PREFIX):]: v for k, v in state.items() if k.startswith(MODEL_PREFIX)}
    if not weights:
        raise KeyError(f"{ckpt_path}: state_dict has no {MODEL_PREFIX!r} weights "
                       "(not a handkit task checkpoint)")
    model.load_state_dict(weights)
    return model


def model_from_config(overrides: list[str]) -> nn.Module:
    """A randomly initialised network from ``conf/train.yaml`` composed with Hydra ``overrides``."""
    return hydra.utils.instantiate(compose_config("train", overrides).model, _convert_="all")
