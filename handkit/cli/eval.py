"""``handkit-eval``: evaluate a checkpoint on one split and write the same ``metrics.json``.

    handkit-eval ckpt_path=runs/train/<run>/checkpoints/last.ckpt
    handkit-eval ckpt_path=... data=pose3d_folder data.root=/data/freihand_unified split=test
The run's saved ``config.yaml`` (in the run folder above ``checkpoints/``) rebuilds the network;
``data=...`` swaps the dataset, ``protocol.*`` overrides the task's metric settings.

``split`` is ``train``, ``val`` or ``test`` (the run's data config maps each to the dataset's own
split name, ``data.splits``) or any other split name of the dataset; an absent split is an error.
The metrics land under the split's name. A protocol declares its task (``protocol.task``) and is
refused for a run of another task; keys set beside a named protocol are recorded in its name
(``rhd_hand3d [alignment=procrustes]``), so a report never mistakes the variant for the original.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf, open_dict

from handkit.checkpoints import run_config_of
from handkit.cli.common import build_trainer, run_record, setup_run
from handkit.config import CONF_DIR, build, register_resolvers
from handkit.metrics.record import split_stage_metrics, write_metrics
from handkit.outputs import claim_run_dir, exit_cleanly_on_sigterm

register_resolvers()

#: LightningModule class -> the task name protocols declare (``conf/protocol/*.yaml`` ``task:``)
TASK_OF_MODULE = {"Pose3DTask": "pose3d", "DetectionTask": "detection"}
SPLIT_ROLES = ("train", "val", "test")


def _plain(v: Any) -> Any:
    return OmegaConf.to_container(v, resolve=True) if OmegaConf.is_config(v) else v


def protocol_settings(cfg: DictConfig, run_task: str, run_metric: DictConfig) -> dict[str, Any]:
    """The metric settings to merge over the run's: the chosen protocol's keys (checked against the
    run's task and metric keys), with ``name`` extended by every key that differs from the protocol file."""
    chosen = {k: _plain(v) for k, v in (cfg.get("protocol") or {}).items() if v is not None}
    declared = chosen.pop("task", None)
    choice = HydraConfig.get().runtime.choices.get("protocol") if HydraConfig.initialized() else None
    if declared is not None and declared != run_task:
        raise ValueError(f"protocol={choice} is a {declared} protocol; {cfg.ckpt_path} is a {run_task} run")
    unknown = sorted(set(chosen) - set(run_metric))
    if unknown:
        raise ValueError(f"protocol keys {unknown} are not settings of this {run_task} run's metric "
                         f"(its keys: {sorted(run_metric)})")
    base_file = Path(CONF_DIR) / "protocol" / f"{choice}.yaml"
    base = OmegaConf.to_container(OmegaConf.load(base_file)) if choice and base_file.is_file() else {}
    changed = {k: v for k, v in chosen.items() if k != "name" and base.get(k) != v}
    if changed:
        name = chosen.get("name") or run_metric.get("name")
        chosen["name"] = f"{name} [{', '.join(f'{k}={v}' for k, v in sorted(changed.items()))}]"
    return chosen


def _dataset_split(run_cfg: DictConfig, split: str) -> str:
    """The dataset's own name of ``split`` (a role mapped by ``data.splits``, or a literal split name)."""
    if split in SPLIT_ROLES:
        return str((run_cfg.data.get("splits") or {}).get(split, split))
    return split


def _check_split(root: Path, name: str) -> None:
    try:
        splits = json.loads((root / "manifest.json").read_text(encoding="utf-8")).get("splits", {})
    except (OSError, ValueError) as e:
        raise ValueError(f"{root / 'manifest.json'}: cannot read the dataset's splits ({e})") from e
    if name not in splits:
        raise ValueError(f"split {name!r} is not in {root} (its splits: {sorted(splits)})")


def _renamed(stages: dict[str, Any], old: str, new: str) -> dict[str, Any]:
    """``{"test/mean_pose": ...}`` -> ``{"train/mean_pose": ...}`` for stage ``old`` -> ``new``."""
    return {(new + k[len(old):] if k == old or k.startswith(old + "/") else k): v for k, v in stages.items()}


def evaluate(cfg: DictConfig) -> dict:
    ckpt = Path(cfg.ckpt_path)
    if not ckpt.is_file():
        raise FileNotFoundError(f"{ckpt}: checkpoint not found")
    claim_run_dir(cfg.paths.output_dir, "handkit-eval")
    run_cfg = OmegaConf.load(run_config_of(ckpt))
    module = str(run_cfg.task.get("_target_", "")).rpartition(".")[2]
    run_task = TASK_OF_MODULE.get(module, module)
    split = str(cfg.split)
    with open_dict(run_cfg):
        if cfg.get("data") is not None:
            run_cfg.data = cfg.data
        run_cfg.task.metric = OmegaConf.merge(run_cfg.task.metric, protocol_settings(cfg, run_task, run_cfg.task.metric))
        dataset_split = _dataset_split(run_cfg, split)
        run_cfg.data.splits = {**(_plain(run_cfg.data.get("splits")) or {}), "test": dataset_split}
        run_cfg.seed = cfg.seed
        run_cfg.paths = cfg.paths
        run_cfg.logger = None
        run_cfg.callbacks = {}
    setup_run(run_cfg)
    datamodule, task = build(run_cfg)
    datamodule.prepare_data()
    _check_split(datamodule.root, dataset_split)
    trainer = build_trainer(run_cfg, enable_checkpointing=False)
    trainer.test(task, datamodule=datamodule, ckpt_path=str(ckpt))  # the test loop scores data.splits.test
    summary = {"ckpt_path": str(ckpt.resolve()), "split": split, "dataset_split": dataset_split,
               "model": OmegaConf.to_container(run_cfg.model, resolve=True),
               "data": OmegaConf.to_container(run_cfg.data, resolve=True),
               "codec": OmegaConf.to_container(run_cfg.task.codec, resolve=True),
               "loss": OmegaConf.to_container(run_cfg.task.get("loss", {}), resolve=True)}
    record = run_record(run_cfg, datamodule, task, split_stage_metrics(trainer.callback_metrics), summary)
    record["metrics"] = _renamed(record["metrics"], "test", split)
    record["curves"] = _renamed(record["curves"], "test", split)
    write_metrics(cfg.paths.output_dir, record)
    return record


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="eval")
def main(cfg: DictConfig) -> None:
    exit_cleanly_on_sigterm()
    evaluate(cfg)


if __name__ == "__main__":
    main()
