"""``handkit-train``: fit a task from the composed Hydra config, test it, write ``metrics.json``.

    handkit-train experiment=pose3d_full preset=cpu
    handkit-train -m experiment=pose3d_baseline,pose3d_cascade,pose3d_bone,pose3d_full preset=cpu
    handkit-train experiment=pose3d_full ckpt_path=runs/.../checkpoints/last.ckpt   # resume
"""

from __future__ import annotations

import time

import hydra
from omegaconf import DictConfig, OmegaConf

from handkit.cli.common import build_trainer, run_record, setup_run
from handkit.config import CONF_DIR, build, register_resolvers
from handkit.metrics.record import split_stage_metrics, write_metrics
from handkit.outputs import claim_run_dir, exit_cleanly_on_sigterm

register_resolvers()


def train(cfg: DictConfig) -> dict:
    """Fit, validate (and test) the best checkpoint, write the metrics record into ``paths.output_dir``."""
    out_dir = claim_run_dir(cfg.paths.output_dir, "handkit-train")
    (out_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    setup_run(cfg)
    datamodule, task = build(cfg)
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
    record = run_record(cfg, datamodule, task, metrics, summary)
    write_metrics(out_dir, record)
    return record


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="train")
def main(cfg: DictConfig) -> None:
    exit_cleanly_on_sigterm()
    train(cfg)


if __name__ == "__main__":
    main()
