"""``handkit-eval``: evaluate a checkpoint on one split and write the same ``metrics.json``.

    handkit-eval ckpt_path=runs/train/<run>/checkpoints/last.ckpt
    handkit-eval ckpt_path=... data=pose3d_folder data.root=/data/freihand_unified split=test
The run's saved ``config.yaml`` (in the run folder above ``checkpoints/``) rebuilds the network;
``data=...`` swaps the dataset, ``protocol.*`` overrides the task's metric settings.
"""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf, open_dict

from handkit.cli.common import CONF_DIR, build, build_trainer, register_resolvers, run_record, setup_run
from handkit.metrics.record import split_stage_metrics, write_metrics

register_resolvers()


def run_config_of(ckpt_path: Path) -> Path:
    for folder in ckpt_path.resolve().parents:
        if (folder / "config.yaml").is_file():
            return folder / "config.yaml"
    raise FileNotFoundError(f"{ckpt_path}: no config.yaml in any folder above the checkpoint")


def evaluate(cfg: DictConfig) -> dict:
    ckpt = Path(cfg.ckpt_path)
    if not ckpt.is_file():
        raise FileNotFoundError(f"{ckpt}: checkpoint not found")
    run_cfg = OmegaConf.load(run_config_of(ckpt))
    with open_dict(run_cfg):
        if cfg.get("data") is not None:
            run_cfg.data = cfg.data
        chosen = {k: v for k, v in (cfg.get("protocol") or {}).items() if v is not None}
        run_cfg.task.metric = OmegaConf.merge(run_cfg.task.metric, chosen)
        run_cfg.seed = cfg.seed
        run_cfg.paths = cfg.paths
        run_cfg.logger = None
        run_cfg.callbacks = {}
    setup_run(run_cfg)
    datamodule, task = build(run_cfg)
    trainer = build_trainer(run_cfg, enable_checkpointing=False)
    run = trainer.validate if cfg.split == "val" else trainer.test
    run(task, datamodule=datamodule, ckpt_path=str(ckpt))
    summary = {"ckpt_path": str(ckpt.resolve()), "split": cfg.split,
               "model": OmegaConf.to_container(run_cfg.model, resolve=True),
               "data": OmegaConf.to_container(run_cfg.data, resolve=True),
               "loss": OmegaConf.to_container(run_cfg.task.get("loss", {}), resolve=True)}
    record = run_record(run_cfg, datamodule, task, split_stage_metrics(trainer.callback_metrics), summary)
    write_metrics(cfg.paths.output_dir, record)
    return record


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="eval")
def main(cfg: DictConfig) -> None:
    evaluate(cfg)


if __name__ == "__main__":
    main()
