"""Config values are checked where they enter: a ValueError naming the key, not a NaN loss or a
division by zero later in training."""

from __future__ import annotations

import hydra
import pytest

from tests.conftest import compose_config


@pytest.mark.parametrize("experiment, override, key", [
    ("pose3d_full", "data.batch_size=0", "data.batch_size"),
    ("pose3d_full", "data.augment.color_jitter=1.5", "data.augment.color_jitter"),
    ("det_handdetnet", "data.d_max=100", "data.d_max"),
    ("det_handdetnet", "data.num_workers=-2", "data.num_workers"),
])
def test_data_values_are_bounded(tmp_path, experiment, override, key):
    cfg = compose_config("train", [f"experiment={experiment}", "preset=cpu", override], tmp_path)
    with pytest.raises(Exception, match=key) as err:
        hydra.utils.instantiate(cfg.data, _convert_="all")
    assert isinstance(err.value, ValueError) or isinstance(err.value.__cause__, ValueError)


@pytest.mark.parametrize("experiment, override, key", [
    ("pose3d_full", "task.optimizer.lr=nan", "task.optimizer.lr"),
    ("pose3d_full", "task.optimizer.lr=-0.1", "task.optimizer.lr"),
    ("pose3d_full", "task.loss.lambda_dir=-1", "task.loss.lambda_dir"),
    ("pose3d_full", "task.codec.sigma=-1", "task.codec.sigma"),
    ("det_handdetnet", "task.codec.min_overlap=1.5", "task.codec.min_overlap"),
    ("det_handdetnet", "task.codec.radius_rule=exact", "task.codec.radius_rule"),
    ("det_duhandlocnet", "task.codec.body_sigma=0", "task.codec.body_sigma"),
    ("det_handdetnet", "task.loss.weights.lambda_size=inf", "task.loss.weights.lambda_size"),
    ("det_handdetnet", "task.optimizer.gamma=0", "task.optimizer.gamma"),
])
def test_task_values_are_bounded(tmp_path, experiment, override, key):
    cfg = compose_config("train", [f"experiment={experiment}", "preset=cpu", override], tmp_path)
    model = hydra.utils.instantiate(cfg.model, _convert_="all")
    with pytest.raises(Exception, match=key.replace(".", r"\.")):
        hydra.utils.instantiate(cfg.task, model=model, _convert_="all")
