"""The lightning-hydra-template conventions of handkit-train: ``debug=`` configs, experiment-tracker
loggers (W&B and Aim run where installed; the MLflow run is in test_train_app.py) and the Optuna sweep
of ``hparams_search=`` (where the plugin is installed). Each run is a couple of CPU steps."""

from __future__ import annotations

import importlib.util
import logging
import logging.config

import pytest
import yaml
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import OmegaConf, open_dict

from handkit.cli.train import main as train_main
from handkit.cli.train import train
from handkit.config import CONF_DIR
from handkit.metrics.record import read_metrics
from tests.app_runner import kept_logging, run_app
from tests.conftest import compose_config
from tests.test_train_eval_report import TINY

QUICK = ["experiment=pose3d_baseline", "test_after_fit=false", *TINY]


# ------------------------------------------------------------------ debug=
def test_debug_fdr_through_the_app_fills_its_log_file(tmp_path, synth_crops, monkeypatch):
    """fast_dev_run as the console script runs it (one training and one validation batch here); the run
    folder is said at start and end, and train.log gets handkit's and Lightning's lines (once each)."""
    monkeypatch.chdir(tmp_path)
    run = tmp_path / "fdr"
    argv = ["handkit-train", "debug=fdr", f"hydra.run.dir={run}", f"data.root={synth_crops}", *QUICK]
    assert run_app(train_main, argv) == 0
    assert read_metrics(run)["summary"]["global_step"] == 1 and not list(run.glob("checkpoints/step*.ckpt"))
    log = (run / "train.log").read_text()
    assert f"[handkit.cli.train][INFO] - run folder: {run}" in log and f"finished: {run}" in log
    assert log.count("`Trainer.fit` stopped") == 1 and "[lightning.pytorch.utilities.rank_zero]" in log


def test_job_logging_leaves_lightning_no_console_handler_of_its_own(tmp_path):
    """Lightning's loggers carry their own console handlers (lines printed twice, and not in the log
    file); the apps' job logging drops them and lets the lines propagate to the root's handlers."""
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose("train", return_hydra_config=True)
    GlobalHydra.instance().clear()
    with open_dict(cfg):
        cfg.hydra.runtime.output_dir = str(tmp_path)
        cfg.hydra.job.name = "train"
    with kept_logging():
        logging.config.dictConfig(OmegaConf.to_container(cfg.hydra.job_logging, resolve=True))
        for name in ("lightning", "lightning.pytorch", "lightning.fabric"):
            assert logging.getLogger(name).handlers == [] and logging.getLogger(name).propagate, name
        logging.getLogger("lightning.pytorch.utilities.rank_zero").info("GPU available: False")
        for h in logging.getLogger().handlers:
            h.flush()
        log = (tmp_path / "train.log").read_text()
        assert "[lightning.pytorch.utilities.rank_zero][INFO] - GPU available: False" in log


@pytest.mark.parametrize("debug, extra", [
    ("overfit", ["trainer.overfit_batches=2", "trainer.max_epochs=1", "trainer.check_val_every_n_epoch=1"]),
    ("limit", ["trainer.max_epochs=1", "trainer.limit_train_batches=2"]),
    ("profiler", ["+trainer.limit_train_batches=2", "+trainer.limit_val_batches=1"]),
])
def test_debug_configs_run_a_couple_of_steps_on_the_cpu_preset(tmp_path, synth_crops, debug, extra):
    out = tmp_path / debug
    cfg = compose_config("train", [f"data.root={synth_crops}", *QUICK, f"debug={debug}", *extra], out)
    assert cfg.show_warnings and cfg.trainer.accelerator == "cpu" and cfg.trainer.detect_anomaly
    record = train(cfg)
    assert record["summary"]["global_step"] == 2
    assert 0.0 <= read_metrics(out)["metrics"]["val"]["auc_20_50"] <= 1.0
    if debug == "profiler":
        assert "Action" in (out / "fit-profile.txt").read_text()


def test_debug_runs_land_beside_the_real_runs(tmp_path):
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose("train", ["debug=fdr", "experiment=pose3d_full", "paths.root_dir=/r"], return_hydra_config=True)
    GlobalHydra.instance().clear()
    HydraConfig.instance().set_config(cfg)
    run_dir = str(cfg.hydra.run.dir)
    assert run_dir.startswith("/r/runs/debug/") and run_dir.endswith("_fdr_pose3d_full")


# ------------------------------------------------------------------ logger=
@pytest.mark.parametrize("name, target", [("mlflow", "lightning.pytorch.loggers.MLFlowLogger"),
                                          ("wandb", "lightning.pytorch.loggers.WandbLogger"),
                                          ("aim", "aim.pytorch_lightning.AimLogger")])
def test_tracker_logger_configs_compose_beside_the_csv_log(tmp_path, name, target):
    cfg = compose_config("train", ["preset=cpu", f"logger={name}"], tmp_path / "run")
    assert set(cfg.logger) == {"csv", name} and cfg.logger[name]._target_ == target
    where = {"mlflow": ["tracking_uri", "artifact_location"], "wandb": ["save_dir"], "aim": ["repo"]}[name]
    for key in where:  # the tracker's files stay in the run folder
        assert str(tmp_path / "run") in str(cfg.logger[name][key])


@pytest.mark.parametrize("name, offline", [("wandb", ["logger.wandb.offline=true"]), ("aim", [])])
def test_wandb_and_aim_log_a_run_where_installed(tmp_path, synth_crops, monkeypatch, name, offline):
    if importlib.util.find_spec(name) is None:
        pytest.skip(f"{name} is not installed (the config is composed in the test above)")
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "run"
    train(compose_config("train", [f"data.root={synth_crops}", *QUICK, "trainer.max_steps=2", f"logger={name}",
                                   *offline], out))
    assert (out / ("wandb" if name == "wandb" else ".aim")).is_dir()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # nothing in the working folder


# ------------------------------------------------------------------ hparams_search=
def test_an_optuna_search_runs_two_trials_and_keeps_the_best(tmp_path, synth_crops, monkeypatch):
    try:  # a namespace package: find_spec of the submodule raises when no Hydra plugin is installed
        missing = importlib.util.find_spec("hydra_plugins.hydra_optuna_sweeper") is None
    except ModuleNotFoundError:
        missing = True
    if missing:
        pytest.skip('the Optuna sweeper plugin is not installed (pip install -e ".[optuna]")')
    monkeypatch.chdir(tmp_path)
    sweep = tmp_path / "sweep"
    argv = ["handkit-train", "hparams_search=pose3d_optuna", "hydra.sweeper.n_trials=2", f"hydra.sweep.dir={sweep}",
            f"data.root={synth_crops}", *QUICK, "trainer.max_steps=2"]
    assert run_app(train_main, argv) == 0
    trials = [read_metrics(d)["metrics"]["val"]["auc_20_50"] for d in sorted(sweep.glob("*_pose3d_baseline"))]
    assert len(trials) == 2
    result = yaml.safe_load((sweep / "optimization_results.yaml").read_text())
    assert result["best_value"] == pytest.approx(max(trials))
    assert set(result["best_params"]) == {"task.optimizer.lr", "task.loss.lambda_hm", "task.loss.lambda_dir",
                                          "task.loss.lambda_len"}


def test_the_optimiser_is_a_key_adam_or_sgd_with_momentum(tmp_path):
    import torch

    from handkit.tasks.optim import check_optimizer, multistep_optimizer

    base = {"lr": 0.01, "weight_decay": 0.0, "milestones": [2], "gamma": 0.1, "interval": "step"}
    params = [torch.nn.Parameter(torch.zeros(2))]
    sgd = multistep_optimizer(params, {**base, "name": "sgd", "momentum": 0.9})["optimizer"]
    assert isinstance(sgd, torch.optim.SGD) and sgd.defaults["momentum"] == 0.9
    assert isinstance(multistep_optimizer(params, base)["optimizer"], torch.optim.Adam)  # the default
    with pytest.raises(ValueError, match="task.optimizer.name must be one of"):
        check_optimizer({**base, "name": "lamb"})
    with pytest.raises(ValueError, match="task.optimizer.momentum"):
        check_optimizer({**base, "name": "sgd", "momentum": 1.5})
    paper = compose_config("train", ["experiment=cls_handclasnet"], tmp_path)
    cpu = compose_config("train", ["experiment=cls_handclasnet", "preset=cpu"], tmp_path)
    assert paper.task.optimizer.name == "sgd" and cpu.task.optimizer.name == "adam"
