"""A training run's network from its checkpoint: the run's saved ``config.yaml`` rebuilds it and
the checkpoint's ``model.*`` weights fill it (the one loader: handkit-export, the capture backends and the teleop pilots use it)."""

from __future__ import annotations

import pickle
from pathlib import Path

import hydra
import torch
from omegaconf import OmegaConf
from torch import nn

from handkit.config import compose_config
from handkit.models import create_model

MODEL_PREFIX = "model."  # every handkit task keeps its network as ``self.model``


def run_config_of(ckpt_path: Path) -> Path:
    """The ``config.yaml`` of the run a checkpoint belongs to (the nearest folder above it)."""
    for folder in Path(ckpt_path).resolve().parents:
        if (folder / "config.yaml").is_file():
            return folder / "config.yaml"
    raise FileNotFoundError(f"{ckpt_path}: no config.yaml in any folder above the checkpoint")


def read_model_weights(ckpt_path: str | Path, what: str = "ckpt_path") -> dict[str, torch.Tensor]:
    """The ``model.*`` weights of a handkit training checkpoint (prefix stripped), read with
    ``torch.load(weights_only=True)``: tensors and plain containers only, so a crafted checkpoint
    cannot run code. ``what`` names the setting in errors: FileNotFoundError (no file), ValueError
    (not a readable torch file, or objects other than tensors), KeyError (no ``model.*`` weights)."""
    ckpt = Path(ckpt_path)
    if not ckpt.is_file():
        raise FileNotFoundError(f"{what}: {ckpt}: checkpoint not found")
    try:
        saved = torch.load(ckpt, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        raise ValueError(
            f"{what}: {ckpt} holds objects other than tensors and plain containers; refusing to "
            f"unpickle it (torch.load weights_only=True): {str(e).splitlines()[0]}"
        ) from e
    except (RuntimeError, EOFError, OSError) as e:
        raise ValueError(f"{what}: {ckpt} is not a readable torch checkpoint ({e})") from e
    state = saved.get("state_dict") if isinstance(saved, dict) else None
    weights = {k[len(MODEL_PREFIX):]: v for k, v in (state or {}).items() if k.startswith(MODEL_PREFIX)}
    if not weights:
        raise KeyError(f"{what}: {ckpt} has no 'state_dict' with {MODEL_PREFIX!r}* weights (not a handkit "
                       "task checkpoint)")
    return weights


def init_from_checkpoint(net: nn.Module, ckpt_path: str | Path, what: str = "init_from") -> None:
    """Fill ``net`` with a handkit checkpoint's network weights, strictly (fine-tuning: the optimiser,
    schedule and step start afresh, unlike a resume). ValueError naming ``what`` and the first
    mismatching tensors when the checkpoint holds another network."""
    weights = read_model_weights(ckpt_path, what)
    own = net.state_dict()
    missing = sorted(set(own) - set(weights))
    extra = sorted(set(weights) - set(own))
    shapes = [k for k in own if k in weights and own[k].shape != weights[k].shape]
    if missing or extra or shapes:
        detail = "; ".join(f"{label}: {', '.join(keys[:3])}{' ...' if len(keys) > 3 else ''}"
                           for label, keys in (("missing", missing), ("unexpected", extra), ("other shape", shapes))
                           if keys)
        raise ValueError(f"{what}: {ckpt_path} holds a different network than this run's model config ({detail})")
    net.load_state_dict(weights)


def load_run_network(ckpt_path: str | Path, what: str = "ckpt_path") -> tuple[nn.Module, dict]:
    """The network of a handkit training checkpoint, in eval mode, and its run config (a plain dict).

    The run's ``config.yaml`` (in a folder above the checkpoint) rebuilds the network; only its
    ``model.*`` weights are loaded strictly (:func:`read_model_weights`; its errors, and
    FileNotFoundError when no config is found).
    """
    ckpt = Path(ckpt_path)
    if not ckpt.is_file():
        raise FileNotFoundError(f"{what}: {ckpt}: checkpoint not found")
    try:
        config = run_config_of(ckpt)
    except FileNotFoundError as e:
        raise FileNotFoundError(f"{what}: {e}") from e
    run = OmegaConf.to_container(OmegaConf.load(config), resolve=True)
    net = create_model(**{k: v for k, v in run["model"].items() if k != "_target_"})
    weights = read_model_weights(ckpt, what)
    net.load_state_dict(weights)
    return net.eval(), run


def model_from_checkpoint(ckpt_path: Path) -> nn.Module:
    """The network of a training run (:func:`load_run_network`)."""
    return load_run_network(ckpt_path)[0]


def model_from_config(overrides: list[str]) -> nn.Module:
    """A randomly initialised network from ``conf/train.yaml`` composed with Hydra ``overrides``."""
    return hydra.utils.instantiate(compose_config("train", overrides).model, _convert_="all")
