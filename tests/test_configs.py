"""Every experiment composes with both presets, and its objects instantiate."""

from pathlib import Path

import pytest
import torch

from handkit.cli.common import CONF_DIR, build
from tests.conftest import compose_config

EXPERIMENTS = sorted(p.stem for p in (Path(CONF_DIR) / "experiment").glob("*.yaml"))


@pytest.mark.parametrize("preset", ["cpu", "paper"])
@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_experiment_composes_and_builds(experiment, preset, tmp_path, synth_crops):
    cfg = compose_config("train", [f"experiment={experiment}", f"preset={preset}", f"data.root={synth_crops}"], tmp_path)
    assert cfg.experiment_name == experiment
    datamodule, task = build(cfg)
    if preset == "paper":
        assert cfg.data.input_size == 256 and cfg.model.channels == 256 and cfg.data.batch_size == 8
        assert list(cfg.task.optimizer.milestones) == [30, 60] and cfg.trainer.max_epochs == 100
        return
    datamodule.setup("fit")
    batch = next(iter(datamodule.train_dataloader()))
    out = task.model(batch["image"][:2])
    assert out["joints3d"].shape == (2, 21, 3)
    assert ("part_joints3d" in out) == bool(cfg.model.cascade)
    assert torch.isfinite(out["joints3d"]).all()


def test_ablation_configs_differ_only_in_cascade_and_bone(tmp_path):
    flags = {}
    for exp in ["pose3d_baseline", "pose3d_cascade", "pose3d_bone", "pose3d_full"]:
        cfg = compose_config("train", [f"experiment={exp}"], tmp_path)
        flags[exp] = (cfg.model.cascade, cfg.task.loss.use_bone_loss)
    assert flags == {
        "pose3d_baseline": (False, False),
        "pose3d_cascade": (True, False),
        "pose3d_bone": (False, True),
        "pose3d_full": (True, True),
    }
