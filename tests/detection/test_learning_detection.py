"""Each detector learns on synthetic scenes: its test AP@0.5 rises well above the same network's
untrained AP within a CPU budget (a reduced size of the same code, the CPU preset)."""

import hydra
import pandas as pd
import pytest

from handkit.cli.common import setup_run
from handkit.cli.train import train
from handkit.config import build
from handkit.metrics.record import split_stage_metrics
from tests.conftest import compose_config

# minutes of training per detector: outside the default suite's budget; .ci/run runs it (-m slow)
pytestmark = pytest.mark.slow

STEPS = 300


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    from handkit.data.synth import generate_dataset

    return generate_dataset(tmp_path_factory.mktemp("learn") / "scenes", n=300, seed=21, kind="scenes", image_size=128, progress=False)


def _overrides(experiment, root):
    return [
        f"experiment={experiment}", "preset=cpu", f"data.root={root}", f"trainer.max_steps={STEPS}",
        f"trainer.val_check_interval={STEPS}", "trainer.log_every_n_steps=5", f"task.optimizer.milestones=[{STEPS - 30}]",
        "logger=csv", "~callbacks.progress",
    ]


def _untrained_test_ap50(cfg) -> float:
    setup_run(cfg)
    datamodule, task = build(cfg)
    trainer = hydra.utils.instantiate(cfg.trainer, logger=False, callbacks=[], enable_checkpointing=False,
                                      enable_progress_bar=False)
    trainer.test(task, datamodule=datamodule, verbose=False)
    return split_stage_metrics(trainer.callback_metrics)["test"]["hand_ap50"]


@pytest.mark.parametrize("experiment", ["det_centernet", "det_handdetnet", "det_duhandlocnet"])
def test_detector_ap50_rises_well_above_untrained(experiment, scenes, tmp_path):
    cfg = compose_config("train", _overrides(experiment, scenes), tmp_path / "untrained")
    before = _untrained_test_ap50(cfg)
    rec = train(compose_config("train", _overrides(experiment, scenes), tmp_path / "run"))
    after = rec["metrics"]["test"]["hand_ap50"]
    assert after > before + 0.2 and after > 0.25, (experiment, before, after)
    log = pd.read_csv(tmp_path / "run" / "csv" / "metrics.csv").dropna(subset=["train/loss"])
    first, last = log["train/loss"].iloc[:3].mean(), log["train/loss"].iloc[-5:].mean()
    assert last < 0.7 * first, (first, last)
    assert (tmp_path / "run" / "detections_test.png").is_file()
    assert rec["speed"]["fps_batch1"] > 0
    if experiment == "det_duhandlocnet":  # the body gives sides: per-side AP is measured
        assert rec["metrics"]["test"]["left_ap50"] > 0 and rec["metrics"]["test"]["right_ap50"] > 0
