"""``handkit-eval``: evaluate a checkpoint on one split and write the same ``metrics.json``.

    handkit-eval ckpt_path=runs/train/<run>/checkpoints/last.ckpt
    handkit-eval ckpt_path=... data=pose3d_folder data.root=/data/freihand_unified split=test
The run's saved ``config.yaml`` (in the run folder above ``checkpoints/``) rebuilds the network;
``data=...`` swaps the dataset, ``protocol.*`` overrides the task's metric settings. The trainer is
this app's own (``trainer=default``: one process on the best accelerator; ``trainer=cpu``,
``trainer=ddp_cpu trainer.devices=2`` ...), not the run's, so a checkpoint trained on many GPUs is
scored anywhere; the metrics gather the whole split under DDP (:mod:`handkit.tasks.gather`) and
equal a one-process evaluation.

``split`` is ``train``, ``val`` or ``test`` (the run's data config maps each to the dataset's own
split name, ``data.splits``) or any other split name of the dataset; an absent split is an error.
The metrics land under the split's name. A protocol declares its task (``protocol.task``) and is
refused for a run of another task; keys set beside a named protocol are recorded in its name
(``rhd_hand3d [alignment=procrustes]``), so a report never mistakes the variant for the original.

``backend=mediapipe`` (any capture backend of ``conf/capture/backends.yaml``, settings
``backends.<name>.*``) scores that backend instead of a checkpoint (no ``ckpt_path``)::

    handkit-eval backend=mediapipe protocol=freihand data=pose3d_folder data.root=/data/freihand_unified split=test

The backend runs on the split's full images with its own detector; each ground-truth hand is matched
to a detection (:mod:`handkit.capture.evaluate`) and the matched hands are scored with the pose3d
protocol (``protocol=as_trained``: the pose3d task's default metric, ``conf/task/pose3d.yaml``) and
the 2D metrics; the hands it missed are counted beside them (``detection_rate``, ``hands_missed``).
The record is a ``Pose3DTask`` record (the pose tables read it) with ``experiment`` the backend's
name, ``method`` / ``label`` saying which method it is, and the backend's settings in ``summary``.
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf, open_dict

from handkit.cli.app import UsageError, hydra_app, launched_rank
from handkit.config import CONF_DIR, build, register_resolvers
from handkit.metrics.record import split_stage_metrics, write_metrics
from handkit.outputs import claim_run_dir, discard_unused_run_dir, exit_cleanly_on_sigterm
from handkit.skeleton import NUM_HAND_JOINTS

register_resolvers()
log = logging.getLogger(__name__)

#: LightningModule class -> the task name protocols declare (``conf/protocol/*.yaml`` ``task:``)
TASK_OF_MODULE = {"Pose3DTask": "pose3d", "DetectionTask": "detection"}
SPLIT_ROLES = ("train", "val", "test")


def _plain(v: Any) -> Any:
    return OmegaConf.to_container(v, resolve=True) if OmegaConf.is_config(v) else v


def _subject(cfg: DictConfig) -> str:
    """What is being evaluated, for messages: the checkpoint, or ``backend=<name>``."""
    if cfg.get("backend") is not None:
        return f"backend={cfg.backend}"
    return str(cfg.ckpt_path)


def protocol_settings(cfg: DictConfig, run_task: str, run_metric: DictConfig) -> dict[str, Any]:
    """The metric settings to merge over the run's: the chosen protocol's keys (checked against the
    run's task and metric keys), with ``name`` extended by every key that differs from the protocol file."""
    chosen = {k: _plain(v) for k, v in (cfg.get("protocol") or {}).items() if v is not None}
    declared = chosen.pop("task", None)
    choice = HydraConfig.get().runtime.choices.get("protocol") if HydraConfig.initialized() else None
    if declared is not None and declared != run_task:
        raise ValueError(f"protocol={choice} is a {declared} protocol; {_subject(cfg)} is a {run_task} run")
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
    """Score a checkpoint (or, with ``backend=``, a capture backend) on one split; write ``metrics.json``."""
    from handkit.checkpoints import run_config_of  # torch and Lightning: only when an evaluation starts
    from handkit.cli.common import build_trainer, filter_known_warnings, run_record, setup_run
    from handkit.inference import inference_path

    filter_known_warnings(bool(cfg.get("show_warnings")))
    if cfg.get("backend") is not None:
        return evaluate_backend_run(cfg)
    if OmegaConf.is_missing(cfg, "ckpt_path") or cfg.get("ckpt_path") is None:
        raise UsageError("handkit-eval needs ckpt_path=<runs/.../checkpoints/last.ckpt> (a training checkpoint), "
                         "or backend=mediapipe|handkit data=... to score a capture backend")
    ckpt = Path(cfg.ckpt_path)
    if not ckpt.is_file():
        raise UsageError(f"ckpt_path={ckpt}: checkpoint not found")
    execution = inference_path(cfg.inference.precision, cfg.inference.channels_last, "inference")
    if launched_rank() == 0:  # other DDP processes (trainer=ddp_cpu ...) leave the folder to rank 0
        log.info("run folder: %s", claim_run_dir(cfg.paths.output_dir, "handkit-eval"))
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
        run_cfg.trainer = cfg.trainer  # this evaluation's trainer (default: one process), not the run's
        run_cfg.trainer.precision = "32-true"  # the inference path below sets the network's dtype
    setup_run(run_cfg)
    datamodule, task = build(run_cfg)
    task.inference = execution
    datamodule.prepare_data()
    _check_split(datamodule.root, dataset_split)
    trainer = build_trainer(run_cfg, enable_checkpointing=False)
    trainer.test(task, datamodule=datamodule, ckpt_path=str(ckpt))  # the test loop scores data.splits.test
    summary = {"ckpt_path": str(ckpt.resolve()), "split": split, "dataset_split": dataset_split,
               "inference": execution.describe(),
               "model": OmegaConf.to_container(run_cfg.model, resolve=True),
               "data": OmegaConf.to_container(run_cfg.data, resolve=True),
               "codec": OmegaConf.to_container(run_cfg.task.codec, resolve=True),
               "loss": OmegaConf.to_container(run_cfg.task.get("loss", {}), resolve=True)}
    record = run_record(run_cfg, datamodule, task, split_stage_metrics(trainer.callback_metrics), summary, trainer)
    record["metrics"] = _renamed(record["metrics"], "test", split)
    record["curves"] = _renamed(record["curves"], "test", split)
    if trainer.is_global_zero:
        log.info("finished: %s", write_metrics(cfg.paths.output_dir, record))
    return record


def backend_metric(cfg: DictConfig) -> dict[str, Any]:
    """The pose3d protocol a backend is scored by: the pose3d task's default ``metric``
    (``conf/task/pose3d.yaml``, root joint and scale bone from ``data``) with the chosen protocol's keys
    over it (:func:`protocol_settings`: a detection protocol is refused, changed keys are named)."""
    metric = OmegaConf.load(Path(CONF_DIR) / "task" / "pose3d.yaml").metric
    with open_dict(metric):
        metric.root_joint = cfg.data.root_joint
        metric.scale_bone = cfg.data.scale_bone
    metric = OmegaConf.merge(metric, protocol_settings(cfg, "pose3d", metric))
    return OmegaConf.to_container(metric, resolve=True)


def evaluate_backend_run(cfg: DictConfig) -> dict:
    """``handkit-eval backend=<name>``: score a capture backend on one split (see the module notes)."""
    from handkit.capture.backends import create_backend, list_backends
    from handkit.capture.evaluate import BACKEND_LABELS, BACKEND_NOTES, evaluate_backend
    from handkit.data.datamodule import ensure_dataset

    name = str(cfg.backend)
    if name not in list_backends():
        raise ValueError(f"backend={name}: not a capture backend (registered: {list_backends()})")
    if not OmegaConf.is_missing(cfg, "ckpt_path") and cfg.get("ckpt_path") is not None:
        raise ValueError(f"backend={name} evaluates the backend, not a checkpoint; drop ckpt_path={cfg.ckpt_path}")
    if cfg.get("data") is None:
        raise ValueError(f"backend={name} needs a dataset: data=pose3d_folder data.root=DIR (a converted "
                         "unified-format dataset with 3D hand joints)")
    settings = _plain((cfg.get("backends") or {}).get(name)) or {}
    metric = backend_metric(cfg)
    split = str(cfg.split)
    dataset_split = _dataset_split(cfg, split)
    opts = _plain(cfg.get("backend_eval")) or {}
    log.info("run folder: %s", claim_run_dir(cfg.paths.output_dir, "handkit-eval"))
    root = ensure_dataset(cfg.data.root, _plain(cfg.data.get("synth")))
    _check_split(root, dataset_split)
    backend = create_backend(name, **settings)
    try:
        result = evaluate_backend(backend, root, dataset_split, metric,
                                  min_kp3d=int(cfg.data.get("min_kp3d", NUM_HAND_JOINTS)), **opts)
    finally:
        close = getattr(backend, "close", None)
        if close is not None:
            close()
    counts = result["counts"]
    stage: dict[str, float] = {}
    curves: dict[str, Any] = {}
    summary_extra: dict[str, Any] = {}
    if result["pose3d"] is not None:
        p3 = result["pose3d"]
        stage.update({k: v for k, v in p3.items() if isinstance(v, float)})
        curves[split] = {"thresholds_mm": p3["thresholds_mm"], "pck_curve": p3["pck_curve"]}
        summary_extra["pose3d_samples"] = p3["num_samples"]
        summary_extra["pose3d_points"] = p3["num_points"]
    if result["pose2d"] is not None:
        p2 = result["pose2d"]
        stage.update({k: v for k, v in p2.items() if isinstance(v, float)})
        summary_extra["pose2d_protocol"] = p2["protocol"]
        summary_extra["pck2d_per_joint"] = p2["pck2d_per_joint"]
        summary_extra["pose2d_points"] = p2["num_points"]
    stage.update({k: float(v) for k, v in counts.items()})
    label = BACKEND_LABELS.get(name, f"capture backend {name}")
    record = {
        "task": "Pose3DTask",
        "experiment": name,
        "method": getattr(backend, "name", name),
        "label": label,
        "backend": name,
        "dataset": str(root),
        "protocol": metric,
        "metrics": {split: {k: v for k, v in stage.items() if math.isfinite(v)}},
        "curves": curves,
        "speed": {"backend_ms_per_image": 1000.0 * result["seconds_per_image"], "threads": 1},
        "summary": {
            "evaluation": "capture backend",
            "method": getattr(backend, "name", name),
            "label": label,
            "note": BACKEND_NOTES.get(name, "a capture backend on the full image, its own detections"),
            "backend": name,
            "backend_settings": settings,
            "split": split,
            "dataset_split": dataset_split,
            "data": _plain(cfg.data),
            "counts": counts,
            "matching": result["matching"],
            "prediction": result["prediction"],
            **summary_extra,
        },
    }
    log.info("finished: %s", write_metrics(cfg.paths.output_dir, record))
    return record


@hydra_app("eval")
def main(cfg: DictConfig) -> None:
    """A failed evaluation leaves no run folder behind when it wrote nothing into it
    (:func:`handkit.outputs.discard_unused_run_dir`)."""
    exit_cleanly_on_sigterm()
    try:
        evaluate(cfg)
    except BaseException:
        if launched_rank() == 0 and discard_unused_run_dir(cfg.paths.output_dir, HydraConfig.get().job.name):
            log.info("removed the unused run folder %s", cfg.paths.output_dir)
        raise


if __name__ == "__main__":
    main()
