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
