"""The full 3DHandPoseNet learns on synthetic crops: its loss falls and it beats the mean pose
on held-out data (a few hundred CPU steps at a reduced size of the same code)."""

import pandas as pd
import pytest

from handkit.cli.train import train
from tests.conftest import compose_config


@pytest.mark.slow  # a minute or more of training: .ci/run runs it (-m slow)
def test_full_model_beats_mean_pose_on_held_out_synth(tmp_path_factory):
    from handkit.data.synth import generate_dataset

    root = generate_dataset(
        tmp_path_factory.mktemp("learn") / "crops", n=1500, seed=11, kind="crops", image_size=64, max_tilt_deg=40, progress=False
    )
    out = tmp_path_factory.mktemp("run")
    overrides = [
        "experiment=pose3d_full",
        "preset=cpu",
        f"data.root={root}",
        "trainer.max_steps=300",
        "trainer.log_every_n_steps=1",
        "trainer.val_check_interval=150",
        "task.optimizer.milestones=[250]",
        "logger=csv",
        "~callbacks.progress",
    ]
    rec = train(compose_config("train", overrides, out))
    test, ref = rec["metrics"]["test"], rec["metrics"]["test/mean_pose"]
    assert test["auc_20_50"] > ref["auc_20_50"] + 0.05, (test, ref)
    assert test["mean_epe_mm"] < ref["mean_epe_mm"] - 3.0, (test, ref)
    log = pd.read_csv(out / "csv" / "metrics.csv").dropna(subset=["train/loss"])
    first, last = log["train/loss"].iloc[:5].mean(), log["train/loss"].iloc[-20:].mean()
    assert last < 0.6 * first, (first, last)


@pytest.mark.slow  # two 150-step trainings: 100 s on one core at 1 thread (measured); .ci/run runs it (-m slow)
def test_converge_preset_learns_2d_joints_far_faster_than_the_smoke_preset(tmp_path_factory):
    """The same 150 steps of batch 16 on the same tiny set: preset=cpu_converge's heatmaps peak several
    times higher and its 2D joints land much nearer than preset=cpu's, whose sigma-1 targets on 16x16
    maps a network first answers with nearly flat maps (conf/preset_task/cpu_converge_pose3d.yaml).
    Measured (seeds 0 / 1): heatmap peak 0.074 / 0.079 against 0.45 / 0.42, 2D EPE 17.2 / 16.6 against
    10.2 / 10.2 px (64 px images), PCK@0.2 0.23 / 0.23 against 0.45 / 0.49."""
    from handkit.data.synth import generate_dataset

    root = generate_dataset(
        tmp_path_factory.mktemp("learn2d") / "crops", n=400, seed=5, kind="crops", image_size=64, max_tilt_deg=40,
        progress=False,
    )
    val = {}
    for preset in ("cpu", "cpu_converge"):
        overrides = [
            "experiment=pose3d_full", f"preset={preset}", f"data.root={root}", "data.batch_size=16",
            "trainer.max_steps=150", "trainer.val_check_interval=150", "task.optimizer.milestones=[1000]",
            "test_after_fit=false", "logger=csv", "~callbacks.progress",
        ]
        val[preset] = train(compose_config("train", overrides, tmp_path_factory.mktemp(preset)))["metrics"]["val"]
    smoke, conv = val["cpu"], val["cpu_converge"]
    assert conv["heatmap_peak"] > 3.0 * smoke["heatmap_peak"], (conv, smoke)
    assert conv["epe2d_px"] < 0.75 * smoke["epe2d_px"], (conv, smoke)
    assert conv["pck2d@0.2_bbox"] > smoke["pck2d@0.2_bbox"] + 0.15, (conv, smoke)
