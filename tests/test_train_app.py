"""The first run of handkit-train / handkit-eval as a user meets it: the run folder said at start and
end, a warning before a paper-size run on a CPU, steps counted as steps (progress bar, checkpoint
names), the known-harmless library warnings hidden unless asked for, the monitored metric returned for
a sweeper, logger=mlflow's local store, and no empty folder left by a failed evaluation."""

from __future__ import annotations

import logging
import math
import signal
import warnings

import lightning as L
import pytest
import torch
from torch.utils.data import DataLoader, TensorDataset

from handkit.cli import eval as eval_app
from handkit.cli.callbacks import RunCheckpoint, StepProgressBar
from handkit.cli.common import KNOWN_WARNINGS, filter_known_warnings
from handkit.cli.train import cpu_cost_note, optimized_metric, train
from handkit.outputs import MARKER, discard_unused_run_dir
from tests.app_runner import run_app
from tests.conftest import compose_config
from tests.test_train_eval_report import TINY


class Linear(L.LightningModule):
    """y = w x on random data: 4 batches an epoch."""

    def __init__(self):
        super().__init__()
        self.net = torch.nn.Linear(2, 1)

    def training_step(self, batch, batch_idx):
        return self.net(batch[0]).pow(2).mean()

    def train_dataloader(self):
        return DataLoader(TensorDataset(torch.randn(8, 2)), batch_size=2)

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.01)


def _fit(tmp_path, **limits):
    bar = StepProgressBar()
    ckpt = RunCheckpoint(dirpath=tmp_path, auto_insert_metric_name=False)  # as conf/callbacks/default.yaml
    trainer = L.Trainer(callbacks=[bar, ckpt], logger=False, enable_model_summary=False, **limits)
    trainer.fit(Linear())
    return [(t.description, t.total, t.completed) for t in bar.progress.tasks], sorted(p.name for p in tmp_path.iterdir())


def test_a_step_limited_run_counts_steps_of_the_total_and_names_checkpoints_by_step(tmp_path):
    bars, files = _fit(tmp_path / "steps", max_epochs=-1, max_steps=6)  # 1.5 epochs of 4 batches
    assert bars == [("Steps", 6, 6)]
    assert files == ["step000006.ckpt"]
    bars, files = _fit(tmp_path / "epochs", max_epochs=2)  # epoch-limited: Lightning's epoch bar
    assert bars[0][0].startswith("Epoch 1/1") and bars[0][1:] == (4, 4)
    assert files == ["epoch001.ckpt"]


def test_train_says_where_the_run_goes_logs_to_mlflow_and_returns_the_monitored_metric(tmp_path, synth_crops,
                                                                                      caplog, monkeypatch):
    from mlflow.tracking import MlflowClient  # the test extra has it

    monkeypatch.chdir(tmp_path)  # nothing may land in the working folder
    out = tmp_path / "run"
    cfg = compose_config("train", ["experiment=pose3d_baseline", f"data.root={synth_crops}", "trainer.max_steps=2",
                                   "test_after_fit=false", *TINY, "logger=mlflow"], out)
    with caplog.at_level(logging.INFO, logger="handkit"):
        record = train(cfg)
    said = [r.getMessage() for r in caplog.records if r.name == "handkit.cli.train"]
    assert said[0] == f"run folder: {out}" and said[-1].startswith(f"finished: {out}")
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["last.ckpt", "step000002.ckpt"]
    # logger=mlflow: an SQLite store in the run folder (offline), beside the CSV log
    client = MlflowClient(tracking_uri=f"sqlite:///{out / 'mlflow.db'}")
    (run,) = client.search_runs([client.get_experiment_by_name("handkit").experiment_id])
    assert run.data.tags["mlflow.runName"] == "pose3d_baseline"
    assert run.data.metrics["val/auc_20_50"] == pytest.approx(record["metrics"]["val"]["auc_20_50"])
    assert (out / "csv" / "metrics.csv").is_file() and sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    # what main() hands a sweeper: task.monitor of the best checkpoint's validation
    assert cfg.optimized_metric == "val/auc_20_50"
    value = optimized_metric(cfg, record)
    assert isinstance(value, float) and value == record["metrics"]["val"]["auc_20_50"] and 0.0 <= value <= 1.0
    cfg.optimized_metric = "val/no_such_metric"
    assert math.isnan(optimized_metric(cfg, record))  # a failed trial, not a crashed sweep
    cfg.optimized_metric = "test/auc_20_50"  # test_after_fit=false: no test metrics at all
    with pytest.raises(ValueError, match="optimized_metric=test/auc_20_50: the run has no 'test' metrics"):
        optimized_metric(cfg, record)


def test_a_paper_size_run_on_a_cpu_only_machine_says_what_it_costs(tmp_path, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.setattr(torch.backends.mps, "is_available", lambda: False)
    note = cpu_cost_note(compose_config("train", [f"data.root={tmp_path / 'absent'}"], tmp_path / "run"))
    assert "256 px input, batch 8, 100 epochs, after generating 20000 synthetic images" in note
    assert "add preset=cpu" in note and "reports/perf.md" in note
    assert cpu_cost_note(compose_config("train", ["preset=cpu"], tmp_path / "run")) is None
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert cpu_cost_note(compose_config("train", [], tmp_path / "run")) is None


def test_known_library_warnings_are_hidden_unless_asked_for(caplog):
    samples = {
        UserWarning: "The 'train_dataloader' does not have many workers which may be a bottleneck. Consider ...",
        FutureWarning: "`isinstance(treespec, LeafSpec)` is deprecated, use `isinstance(treespec, TreeSpec)` ...",
    }
    assert {c for _, c in KNOWN_WARNINGS} >= set(samples)
    lightning = logging.getLogger("lightning.pytorch.utilities.rank_zero")
    mlflow = logging.getLogger("lightning.pytorch.loggers.mlflow")
    for show in (False, True):
        with warnings.catch_warnings(record=True) as seen, caplog.at_level(logging.INFO):
            warnings.simplefilter("always")
            filter_known_warnings(show)
            for category, message in samples.items():
                warnings.warn(message, category)
            warnings.warn("a warning handkit does not know", UserWarning)
            lightning.info("\N{ELECTRIC LIGHT BULB} Tip: For seamless cloud logging ...")
            mlflow.warning("Experiment with name handkit not found. Creating it.")
            lightning.info("GPU available: False, used: False")
        assert len(seen) == (3 if show else 1) and "does not know" in str(seen[-1].message)
        lines = [r.getMessage() for r in caplog.records if r.name.startswith("lightning")]
        assert len(lines) == (3 if show else 1) and lines[-1].startswith("GPU available")
        caplog.clear()


def test_a_failed_eval_leaves_no_run_folder_and_never_removes_a_users_files(tmp_path):
    run = tmp_path / "eval_run"
    argv = ["handkit-eval", f"ckpt_path={tmp_path / 'missing.ckpt'}", f"hydra.run.dir={run}"]
    assert run_app(eval_app.main, argv) == 2  # a usage error: one line, exit code 2
    assert not run.exists()
    mine = tmp_path / "my_folder"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    assert run_app(eval_app.main, [*argv[:2], f"hydra.run.dir={mine}"]) == 2
    assert (mine / "notes.txt").read_text() == "mine"


def test_only_a_run_folder_holding_nothing_but_hydras_files_is_discarded(tmp_path):
    def hydra_run(name: str):
        run = tmp_path / name
        (run / ".hydra").mkdir(parents=True)
        for f in ("config.yaml", "hydra.yaml", "overrides.yaml"):
            (run / ".hydra" / f).write_text("{}")
        (run / "eval.log").write_text("")
        (run / MARKER).write_text("{}")
        return run

    assert discard_unused_run_dir(hydra_run("failed"), "eval") and not (tmp_path / "failed").exists()
    scored = hydra_run("scored")
    (scored / "metrics.json").write_text("{}")
    extra = hydra_run("extra")
    (extra / ".hydra" / "mine.txt").write_text("")
    other_log = hydra_run("other_log")
    (other_log / "train.log").write_text("")
    for run in (scored, extra, other_log):
        assert not discard_unused_run_dir(run, "eval") and run.is_dir()


def test_init_from_starts_a_new_run_from_a_checkpoints_network_and_refuses_another_network(tmp_path, synth_crops):
    from handkit.checkpoints import load_run_network

    def fit(name, *extra):
        cfg = compose_config("train", ["experiment=pose3d_baseline", f"data.root={synth_crops}", "test_after_fit=false",
                                       *TINY, *extra], tmp_path / name)
        return train(cfg)

    fit("first", "trainer.max_steps=3", "task.optimizer.lr=0.05")
    first = tmp_path / "first" / "checkpoints" / "last.ckpt"
    record = fit("tuned", "trainer.max_steps=1", "task.optimizer.lr=1e-6", f"init_from={first}")
    assert record["summary"]["global_step"] == 1  # a new run: its own step count, not a resume at step 3
    start = dict(load_run_network(first)[0].named_parameters())
    tuned = dict(load_run_network(tmp_path / "tuned" / "checkpoints" / "last.ckpt")[0].named_parameters())
    fit("scratch", "trainer.max_steps=1", "task.optimizer.lr=1e-6", "seed=1")  # the same step from a random init
    scratch = dict(load_run_network(tmp_path / "scratch" / "checkpoints" / "last.ckpt")[0].named_parameters())
    assert max((tuned[k] - start[k]).abs().max().item() for k in start) < 1e-4
    assert max((scratch[k] - start[k]).abs().max().item() for k in start) > 1e-2
    with pytest.raises(ValueError, match=r"init_from: .*last.ckpt holds a different network .*other shape"):
        fit("wider", "trainer.max_steps=1", f"init_from={first}", "model.channels=16")
    with pytest.raises(ValueError, match="give one"):
        fit("both", "trainer.max_steps=1", f"init_from={first}", f"ckpt_path={first}")


class Validated(Linear):
    """Linear with a validation metric that only gets worse: the best checkpoint is the first one."""

    def validation_step(self, batch, batch_idx):
        self.log("val/score", -float(self.global_step))

    def val_dataloader(self):
        return DataLoader(TensorDataset(torch.randn(2, 2)), batch_size=2)


def _steps_in(path):
    return torch.load(path, map_location="cpu", weights_only=False)["global_step"]


def test_last_ckpt_holds_the_last_step_not_the_best_one(tmp_path):
    ckpt = RunCheckpoint(dirpath=tmp_path, auto_insert_metric_name=False, save_last=True, save_top_k=1,
                         monitor="val/score", mode="max")
    trainer = L.Trainer(callbacks=[ckpt], logger=False, enable_model_summary=False, enable_progress_bar=False,
                        max_epochs=-1, max_steps=7, val_check_interval=3, check_val_every_n_epoch=None)
    trainer.fit(Validated())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["last.ckpt", "step000003.ckpt"]  # best: the first
    assert _steps_in(tmp_path / "step000003.ckpt") == 3
    assert _steps_in(tmp_path / "last.ckpt") == 7  # the run's end, after its last validation at step 6


class Interrupted(Linear):
    def training_step(self, batch, batch_idx):
        if self.global_step == 5:
            raise KeyboardInterrupt
        return super().training_step(batch, batch_idx)


def test_ctrl_c_leaves_a_last_ckpt_at_the_step_reached(tmp_path):
    ckpt = RunCheckpoint(dirpath=tmp_path, auto_insert_metric_name=False, save_last=True)
    trainer = L.Trainer(callbacks=[ckpt], logger=False, enable_model_summary=False, enable_progress_bar=False,
                        max_epochs=-1, max_steps=200)
    sigint = signal.getsignal(signal.SIGINT)
    try:
        with pytest.raises(SystemExit):  # Lightning's graceful shutdown after Ctrl-C
            trainer.fit(Interrupted())
    finally:
        signal.signal(signal.SIGINT, sigint)  # Lightning ignores further Ctrl-C after the first
    assert _steps_in(tmp_path / "last.ckpt") == 5  # resumable with ckpt_path=.../last.ckpt


def test_outside_a_terminal_the_progress_is_logged_as_lines(tmp_path, monkeypatch, caplog):
    monkeypatch.setattr(StepProgressBar, "in_terminal", staticmethod(lambda: False))
    bar = StepProgressBar(log_every_percent=50)
    trainer = L.Trainer(callbacks=[bar], logger=False, enable_model_summary=False, enable_checkpointing=False,
                        max_epochs=-1, max_steps=6)
    with caplog.at_level(logging.INFO, logger="handkit.progress"):
        trainer.fit(Linear())
    lines = [r.getMessage() for r in caplog.records if r.name == "handkit.progress"]
    assert [line.split(",")[0] for line in lines] == ["step 3/6 (50%)", "step 6/6 (100%)"]
    assert "s/step" in lines[0] and "left" in lines[0] and "left" not in lines[1]


def test_progress_line_reads_as_a_person_expects():
    from handkit.cli.callbacks import progress_line

    assert progress_line(300, 3000, 2.1, {"train/loss": 2.3125, "lr": 1e-3}) == (
        "step 300/3000 (10%), train/loss 2.312, 2.10 s/step, about 1:34:30 left")
    assert progress_line(0, -1, None, {}) == "step 0"


def test_a_run_that_cannot_start_says_why_in_one_line_before_any_work(tmp_path, capsys):
    from handkit.cli import train as train_app

    def error_of(*overrides):
        assert run_app(train_app.main, ["handkit-train", *overrides, f"hydra.run.dir={tmp_path / 'run'}"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: ")
        return err[0]

    assert "did you mean trainer.max_steps" in error_of("trainer.max_step=10")
    assert "the config has no setting 'taks'; did you mean task?" in error_of("taks.optimizer.lr=1")
    assert "data.root=" in error_of("data=pose3d_folder", f"data.root={tmp_path / 'absent'}")
    assert "init_from=" in error_of("preset=cpu", f"init_from={tmp_path / 'none.ckpt'}")
    assert not (tmp_path / "run" / "config.yaml").exists()  # nothing was built or written
