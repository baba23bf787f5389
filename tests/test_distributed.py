"""Distributed runs give the numbers of one process: the evaluation gathers the whole split across DDP
ranks (handkit.tasks.gather), without the sampler's padding repeats; a run trained by 2 CPU
processes (trainer=ddp_cpu, gloo) has the test metrics of its checkpoint scored by one process
(handkit-eval trainer=cpu); the DDP preset fits the machine; and the sweep launchers (joblib,
submitit's local executor) run a sweep."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from torch.utils.data import DistributedSampler

from handkit.config import compose_config
from handkit.tasks.gather import SampleStore

BIN = Path(sys.executable).parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _gather_worker(rank: int, world: int, port: int, n: int, out: str) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    dist.init_process_group("gloo", rank=rank, world_size=world)
    try:
        # the sampler Lightning uses for val / test under DDP: shards padded with repeats to equal length
        indices = list(DistributedSampler(range(n), num_replicas=world, rank=rank, shuffle=False))
        store = SampleStore()
        for start in range(0, len(indices), 2):  # batches of 2
            idx = indices[start:start + 2]
            store.add(torch.tensor(idx), value=np.array([[10.0 * i, -i] for i in idx]),
                      ragged=[np.arange(i) for i in idx])
        got = store.collect()
        if rank == 0:  # plain JSON back to the test process (nothing to unpickle)
            Path(out).write_text(json.dumps({"index": got["index"].tolist(), "value": got["value"].tolist(),
                                             "ragged": [len(r) for r in got["ragged"]], "local": len(store)}))
    finally:
        dist.destroy_process_group()


@pytest.mark.parametrize("world, n", [(2, 7), (3, 8)])
def test_sample_store_gathers_each_sample_once_in_split_order(tmp_path, world, n):
    out = tmp_path / "gathered.json"
    mp.start_processes(_gather_worker, args=(world, _free_port(), n, str(out)), nprocs=world, start_method="spawn")
    got = json.loads(out.read_text())
    assert got["local"] == -(-n // world)  # each shard padded to ceil(n / world) samples
    np.testing.assert_array_equal(got["index"], np.arange(n))  # the repeats dropped, in split order
    np.testing.assert_array_equal(got["value"], [[10.0 * i, -i] for i in range(n)])
    assert got["ragged"] == list(range(n))  # each sample's variable-length entry kept with it


def test_sample_store_in_one_process_is_the_concatenation():
    store = SampleStore()
    store.add([0, 1], x=torch.tensor([[1.0], [2.0]]), name=["a", "b"])
    store.add(np.array([2]), x=np.array([[3.0]]), name=["c"])
    got = store.collect()
    np.testing.assert_array_equal(got["index"], [0, 1, 2])
    np.testing.assert_array_equal(got["x"], [[1.0], [2.0], [3.0]])
    assert got["name"] == ["a", "b", "c"]
    with pytest.raises(ValueError, match="field 'x' holds 1 samples, the batch 2"):
        store.add([3, 4], x=np.zeros((1, 1)))


# ------------------------------------------------------------------ presets
def test_ddp_presets_fit_the_machine(tmp_path):
    cpu = compose_config("train", ["trainer=ddp_cpu"])
    assert (cpu.trainer.accelerator, cpu.trainer.strategy, cpu.trainer.devices) == ("cpu", "ddp", 2)
    assert cpu.trainer.sync_batchnorm is False and cpu.trainer.precision == "32-true"
    ddp = compose_config("train", ["trainer=ddp"])
    gpu = torch.cuda.is_available()
    assert ddp.trainer.accelerator == ("gpu" if gpu else "cpu") and ddp.trainer.sync_batchnorm is gpu
    assert ddp.trainer.precision == ("16-mixed" if gpu else "32-true") and ddp.trainer.devices == (-1 if gpu else 2)
    # handkit-eval has a trainer of its own, one process by default, whatever the run trained with
    ev = compose_config("eval", ["ckpt_path=x.ckpt"])
    assert ev.trainer.devices == 1 and ev.trainer.get("strategy", "auto") == "auto"
    assert compose_config("eval", ["ckpt_path=x.ckpt", "trainer=cpu"]).trainer.accelerator == "cpu"


# ------------------------------------------------------------------ 2-process training = 1-process evaluation
POSE = ["experiment=pose3d_baseline", "data.input_size=32", "data.batch_size=4", "model.channels=8",
        "model.part_channels=8", "model.fc_hidden=16", "model.hourglass_depth=2"]
DETECTION = ["experiment=det_duhandlocnet", "data.input_size=64", "data.batch_size=4", "model.head_channels=8"]


def _app(app: str, args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    done = subprocess.run([str(BIN / f"handkit-{app}"), *args], cwd=cwd, capture_output=True, text=True, timeout=400,
                          check=False)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return done


@pytest.mark.slow
@pytest.mark.parametrize("task", ["pose", "detection"])
def test_ddp_run_scores_like_one_process(tmp_path, synth_crops, synth_scenes, task):
    data, over = (synth_crops, POSE) if task == "pose" else (synth_scenes, DETECTION)
    run, ev = tmp_path / "ddp", tmp_path / "eval"
    done = _app("train", [*over, "preset=cpu", "trainer=ddp_cpu", "trainer.devices=2", f"data.root={data}",
                          "trainer.max_steps=4", "trainer.max_epochs=-1", "trainer.val_check_interval=2",
                          "logger=csv", "~callbacks.progress", f"hydra.run.dir={run}"], tmp_path)
    assert "sync_dist=True" not in done.stderr  # every epoch-level value is synced or gathered
    trained = json.loads((run / "metrics.json").read_text())
    assert trained["reproducibility"]["world_size"] == 2
    ckpt = next((run / "checkpoints").glob("*.ckpt"))
    _app("eval", ["trainer=cpu", f"ckpt_path={ckpt}", f"hydra.run.dir={ev}"], tmp_path)
    single = json.loads((ev / "metrics.json").read_text())
    assert single["reproducibility"]["world_size"] == 1
    # the metrics of the split, not of a shard; `loss` is the batch-mean objective (batches group
    # samples differently across ranks), not one of them
    a = {k: v for k, v in trained["metrics"]["test"].items() if k != "loss"}
    b = {k: v for k, v in single["metrics"]["test"].items() if k != "loss"}
    assert a.keys() == b.keys() and len(a) >= 5
    for key, value in a.items():
        assert value == pytest.approx(b[key], abs=1e-6), key
    # one metrics file, one config, written by rank 0; rank 1 only logged
    written = sorted(p.name for p in run.iterdir() if p.suffix in (".json", ".yaml") and not p.name.startswith("."))
    assert written == ["config.yaml", "metrics.json"]
    assert (run / "train_ddp_process_1.log").is_file()


# ------------------------------------------------------------------ launchers
SWEEP = [*POSE, "preset=cpu", "trainer.max_steps=2", "trainer.val_check_interval=2", "logger=csv",
         "~callbacks.progress", "test_after_fit=false", "seed=0,1"]


@pytest.mark.slow
@pytest.mark.parametrize("launcher", ["joblib", "submitit_local"])
def test_a_sweep_runs_through_the_launcher(tmp_path, synth_crops, launcher):
    pytest.importorskip({"joblib": "hydra_plugins.hydra_joblib_launcher",
                         "submitit_local": "hydra_plugins.hydra_submitit_launcher"}[launcher])
    sweep = tmp_path / "sweep"
    extra = ["hydra.launcher.n_jobs=2"] if launcher == "joblib" else ["hydra.launcher.timeout_min=10"]
    _app("train", ["-m", f"hydra/launcher={launcher}", *extra, f"hydra.sweep.dir={sweep}",
                   f"data.root={synth_crops}", *SWEEP], tmp_path)
    runs = sorted(sweep.glob("*/metrics.json"))
    records = [json.loads(p.read_text()) for p in runs]
    assert sorted(r["reproducibility"]["seed"] for r in records) == [0, 1]
    assert records[0]["metrics"]["val"] != records[1]["metrics"]["val"]  # two jobs, two seeds
    if launcher == "submitit_local":
        assert (sweep / ".submitit").is_dir()  # submitit's own job folders: the SLURM code path


def test_the_slurm_launcher_config_composes():
    """hydra/launcher=slurm (conf/hydra/launcher/slurm.yaml over the plugin's submitit_slurm): one
    SLURM task per device, the nodes of the trainer (a cluster itself is not reachable here)."""
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from handkit.config import CONF_DIR

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose("train", overrides=["hydra/launcher=slurm", "trainer=ddp", "trainer.devices=4",
                                          "trainer.num_nodes=2"], return_hydra_config=True)
    GlobalHydra.instance().clear()
    launcher = cfg.hydra.launcher
    assert launcher._target_.endswith("submitit_launcher.SlurmLauncher")
    assert (launcher.nodes, launcher.tasks_per_node, launcher.gpus_per_node) == (2, 4, 4)
