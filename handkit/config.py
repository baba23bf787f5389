"""The project's Hydra configs as a library: where ``conf/`` is, the resolvers it uses, composing
a config and building the objects it describes (the CLIs and benchmarks call these)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import hydra
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import DictConfig, OmegaConf

if TYPE_CHECKING:  # Lightning itself is imported by what build() instantiates, not by the config layer
    import lightning as L


def find_conf_dir() -> Path:
    """The config tree: ``$HANDKIT_CONF`` when set; else the copy an installed wheel carries
    (``handkit/conf``, package data); else the source checkout's top-level ``conf/`` (an editable
    install). A user's own config folder goes beside it with Hydra's ``--config-dir DIR`` or
    ``hydra.searchpath=[file://DIR]`` (README, "Your own configs")."""
    if "HANDKIT_CONF" in os.environ:
        return Path(os.environ["HANDKIT_CONF"])
    package = Path(__file__).resolve().parent
    for candidate in (package / "conf", package.parent / "conf"):
        if (candidate / "train.yaml").is_file():
            return candidate
    raise FileNotFoundError(f"handkit: no config tree found at {package / 'conf'} (installed wheel) or "
                            f"{package.parent / 'conf'} (source checkout); set HANDKIT_CONF to a copy of conf/")


CONF_DIR = str(find_conf_dir())


def cpu_has_native_bf16() -> bool:
    """True when the CPU reports AMX-BF16 or AVX512-BF16 (bf16 autocast is then fast, not emulated)."""
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return "amx_bf16" in flags or "avx512_bf16" in flags


def detection_num_classes(classes: str) -> int:
    """Center heatmap channels of a detection class setup: ``hand`` -> 1, ``sides`` (left/right) -> 2."""
    setups = {"hand": 1, "sides": 2}
    if classes not in setups:
        raise ValueError(f"data.classes must be one of {sorted(setups)}, got {classes!r}")
    return setups[classes]


def gesture_num_classes(classes: str) -> int:
    """Classes of a gesture class set (:data:`handkit.hand.gestures.CLASS_SETS`)."""
    from handkit.hand.gestures import class_set

    return len(class_set(classes).labels)


def eval_run_name(ckpt_path: str | None, backend: str | None) -> str:
    """``handkit-eval``'s run-folder suffix: ``<run folder>_<checkpoint stem>`` of the checkpoint it
    scores (``runs/train/2026-01-01_pose3d_full/checkpoints/last.ckpt`` ->
    ``2026-01-01_pose3d_full_last``), ``backend_<name>`` for a backend, ``eval`` without either."""
    if backend:
        return f"backend_{backend}"
    if not ckpt_path:
        return "eval"
    path = Path(str(ckpt_path))
    run = path.parent.parent.name if path.parent.name == "checkpoints" else path.parent.name
    return f"{run}_{path.stem}" if run else path.stem


def if_gpu(on_gpu: Any, otherwise: Any) -> Any:
    """``${handkit_if_gpu:a,b}``: ``a`` when this machine has a CUDA GPU, else ``b``."""
    import torch

    return on_gpu if torch.cuda.is_available() else otherwise


def renderer_suffix(renderer: str) -> str:
    """``${handkit_renderer_suffix:mesh}``: the synthetic data folder's suffix for its renderer
    (none for the default capsule renderer, so existing folders keep their names)."""
    return "" if renderer == "capsule" else f"_{renderer}"


def register_resolvers() -> None:
    """Register the ``${handkit_*:}`` resolvers the YAML files use (idempotent)."""
    if not OmegaConf.has_resolver("handkit_cpu_precision"):
        OmegaConf.register_new_resolver("handkit_cpu_precision", lambda: "bf16-mixed" if cpu_has_native_bf16() else "32-true")
    if not OmegaConf.has_resolver("handkit_conf_dir"):  # teleop.yaml's search path for its groups
        OmegaConf.register_new_resolver("handkit_conf_dir", lambda: CONF_DIR)
    if not OmegaConf.has_resolver("handkit_num_classes"):
        OmegaConf.register_new_resolver("handkit_num_classes", detection_num_classes)
    if not OmegaConf.has_resolver("handkit_eval_name"):  # eval.yaml's run folder: what it scores
        OmegaConf.register_new_resolver("handkit_eval_name", eval_run_name)
    if not OmegaConf.has_resolver("handkit_gesture_classes"):
        OmegaConf.register_new_resolver("handkit_gesture_classes", gesture_num_classes)
    if not OmegaConf.has_resolver("handkit_if_gpu"):  # trainer/ddp.yaml: GPU settings, or the CPU ones
        OmegaConf.register_new_resolver("handkit_if_gpu", if_gpu)
    if not OmegaConf.has_resolver("handkit_pretrained"):  # conf/capture/backends.yaml: the shipped models
        from handkit.pretrained import default_path

        OmegaConf.register_new_resolver("handkit_pretrained", default_path)
    if not OmegaConf.has_resolver("handkit_renderer_suffix"):  # conf/data/*synth*.yaml folder names
        OmegaConf.register_new_resolver("handkit_renderer_suffix", renderer_suffix)


def compose_config(config_name: str, overrides: list[str]) -> DictConfig:
    """``conf/<config_name>.yaml`` composed with Hydra ``overrides`` (outside a Hydra app)."""
    register_resolvers()
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        return compose(config_name=config_name, overrides=overrides)


def build(cfg: DictConfig) -> tuple[L.LightningDataModule, L.LightningModule]:
    """Instantiate the DataModule and the task (with its network) from a composed config."""
    datamodule = hydra.utils.instantiate(cfg.data, _convert_="all")
    model = hydra.utils.instantiate(cfg.model, _convert_="all")
    task = hydra.utils.instantiate(cfg.task, model=model, _convert_="all")
    return datamodule, task
