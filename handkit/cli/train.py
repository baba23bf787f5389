"""``handkit-train``: fit a task from the composed Hydra config, test it, write ``metrics.json``.

    handkit-train experiment=pose3d_full preset=cpu
    handkit-train -m experiment=pose3d_baseline,pose3d_cascade,pose3d_bone,pose3d_full preset=cpu
    handkit-train experiment=pose3d_full ckpt_path=runs/.../checkpoints/last.ckpt   # resume
    handkit-train experiment=pose3d_full init_from=runs/.../checkpoints/last.ckpt   # fine-tune: weights only
    handkit-train hparams_search=pose3d_optuna experiment=pose3d_full preset=cpu   # Optuna (the [optuna] extra)

``main`` returns ``optimized_metric`` (default ``task.monitor``) of the best checkpoint's validation, the
value a Hydra sweeper (``hparams_search=...``) optimises.
"""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from handkit.cli.app import hydra_app, launched_rank, preflight_train
from handkit.config import build, register_resolvers
from handkit.metrics.record import split_stage_metrics, write_metrics
from handkit.outputs import claim_run_dir, exit_cleanly_on_sigterm

register_resolvers()
log = logging.getLogger(__name__)

#: measured in reports/perf.md ("Training step"): 3DHandPoseNet at 256 px, batch 8, 2 CPU cores
PAPER_STEP_ON_CPU = "5-9 s"


def cpu_cost_note(cfg: DictConfig) -> str | None:
    """A warning for a run whose trainer expects an accelerator (``trainer.accelerator`` not ``cpu``, as
    ``preset=paper``) on a machine without one: what it will train, and ``preset=cpu``; else None."""
    import torch

    if str(cfg.trainer.accelerator) == "cpu" or torch.cuda.is_available() or torch.backends.mps.is_available():
        return None
    limit = f"{cfg.trainer.max_steps} steps" if cfg.trainer.max_steps > 0 else f"{cfg.trainer.max_epochs} epochs"
    synth = cfg.data.get("synth")
    first = ""
    if synth is not None and not (Path(cfg.data.root).is_dir() and any(Path(cfg.data.root).iterdir())):
        first = f", after generating {synth.n} synthetic images of {synth.image_size} px"
    return (f"no GPU found: this run trains on the CPU at its preset's sizes ({cfg.data.input_size} px input, "
            f"batch {cfg.data.batch_size}, {limit}{first}). One training step of 3DHandPoseNet at paper size "
            f"takes {PAPER_STEP_ON_CPU} on 2 CPU cores (reports/perf.md): days to weeks in all. For a run in "
            "minutes add preset=cpu (e.g. handkit-train experiment=pose3d_full preset=cpu).")


def optimized_metric(cfg: DictConfig, record: dict) -> float | None:
    """The value ``main`` returns: ``cfg.optimized_metric`` (``stage/name``, e.g. ``val/auc_20_50``) of the
    record's metrics; NaN (a failed trial for Optuna) when the run has no finite value for it."""
    name = cfg.get("optimized_metric")
    if name is None:
        return None
    stage, _, key = str(name).rpartition("/")
    if stage not in record["metrics"]:
        raise ValueError(f"optimized_metric={name}: the run has no {stage!r} metrics "
                         f"(its stages: {sorted(record['metrics'])})")
    if key not in record["metrics"][stage]:
        log.warning("optimized_metric=%s: no finite value in the run's %s metrics (%s); returning NaN",
                    name, stage, ", ".join(sorted(record["metrics"][stage])))
        return math.nan
    return float(record["metrics"][stage][key])


def train(cfg: DictConfig) -> dict:
    """Fit, validate (and test) the best checkpoint, write the metrics record into ``paths.output_dir``."""
    preflight_train(cfg)  # a missing dataset, checkpoint or logger package: one line, before any work
    from handkit.checkpoints import init_from_checkpoint  # torch and Lightning: only when a run starts
    from handkit.cli.common import build_trainer, filter_known_warnings, run_record, setup_run

    filter_known_warnings(bool(cfg.get("show_warnings")))
    out_dir = Path(cfg.paths.output_dir).expanduser().resolve()
    if launched_rank() == 0:  # the other DDP processes leave the run folder and its files to rank 0
        claim_run_dir(out_dir, "handkit-train")
        log.info("run folder: %s", out_dir)
        note = cpu_cost_note(cfg)
        if note:
            log.warning(note)
        (out_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    setup_run(cfg)
    datamodule, task = build(cfg)
    if cfg.get("init_from"):
        init_from_checkpoint(task.model, cfg.init_from)
        log.info("network weights from %s (init_from: optimiser, schedule and step start afresh)", cfg.init_from)
    trainer = build_trainer(cfg)
    start = time.perf_counter()
    trainer.fit(task, datamodule=datamodule, ckpt_path=cfg.get("ckpt_path"))
    fit_s = time.perf_counter() - start
    best = (trainer.checkpoint_callback.best_model_path if trainer.checkpoint_callback else "") or None
    trainer.validate(task, datamodule=datamodule, ckpt_path=best)
    metrics = split_stage_metrics(trainer.callback_metrics)
    if cfg.get("test_after_fit", True):
        trainer.test(task, datamodule=datamodule, ckpt_path=best)
        metrics.update(split_stage_metrics(trainer.callback_metrics))
    summary = {
        "global_step": int(trainer.global_step),
        "epochs": int(trainer.current_epoch),
        "fit_seconds": round(fit_s, 2),
        "parameters": int(sum(p.numel() for p in task.parameters())),
        "model": OmegaConf.to_container(cfg.model, resolve=True),
        "data": OmegaConf.to_container(cfg.data, resolve=True),
        "codec": OmegaConf.to_container(cfg.task.codec, resolve=True),
        "loss": OmegaConf.to_container(cfg.task.get("loss", {}), resolve=True),
    }
    record = run_record(cfg, datamodule, task, metrics, summary, trainer)
    if trainer.is_global_zero:
        write_metrics(out_dir, record)
        log.info("finished: %s (metrics.json, checkpoints/)", out_dir)
    return record


@hydra_app("train")
def main(cfg: DictConfig) -> float | None:
    exit_cleanly_on_sigterm()
    return optimized_metric(cfg, train(cfg))


if __name__ == "__main__":
    main()
