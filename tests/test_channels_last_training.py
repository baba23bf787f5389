"""``task.channels_last=true``: the network's weights and inputs are NHWC while fitting, and
it computes what the NCHW run computes: with one seed the first step's loss is the same up to
convolution rounding (later steps drift apart: Adam's normalised update amplifies rounding in tiny
gradients, so runs are compared where the maths is the same, not after training)."""

from __future__ import annotations

from typing import ClassVar

import lightning as L
import pytest
import torch
from hydra.errors import InstantiationException

from handkit.cli.train import train
from handkit.tasks.base import HandTask
from tests.conftest import compose_config
from tests.test_train_eval_report import TINY

QUICK = ["experiment=pose3d_full", "test_after_fit=false", *TINY, "trainer.max_steps=4",
         "trainer.val_check_interval=4", "+callbacks.layout._target_=tests.test_channels_last_training.LayoutProbe"]


class LayoutProbe(L.Callback):
    """Records, at every training batch, whether the network's input and each 4-D weight are
    NHWC, and each step's training loss."""

    seen: ClassVar[list[tuple[bool, bool]]] = []
    losses: ClassVar[list[float]] = []

    def on_fit_start(self, trainer, pl_module: HandTask) -> None:
        self.inputs: list[bool] = []
        pl_module.model.register_forward_pre_hook(lambda module, args: self.inputs.append(_nhwc(args[0])))

    def on_train_batch_end(self, trainer, pl_module: HandTask, outputs, batch, batch_idx: int) -> None:
        weights = [p for p in pl_module.model.parameters() if p.ndim == 4 and p.shape[-1] > 1]
        LayoutProbe.seen.append((self.inputs[-1], all(_nhwc(w) for w in weights)))
        LayoutProbe.losses.append(float(outputs["loss"]))


def _nhwc(t: torch.Tensor) -> bool:
    return t.is_contiguous(memory_format=torch.channels_last) and not t.is_contiguous()


def test_channels_last_training_runs_nhwc_and_computes_what_nchw_computes(tmp_path, synth_crops):
    losses = {}
    for layout in ("false", "true"):
        LayoutProbe.seen, LayoutProbe.losses = [], []
        cfg = compose_config("train", [f"data.root={synth_crops}", *QUICK, f"task.channels_last={layout}"],
                             tmp_path / layout)
        assert 0.0 <= train(cfg)["metrics"]["val"]["auc_20_50"] <= 1.0
        expected = (layout == "true", layout == "true")
        assert len(LayoutProbe.seen) == 4 and all(s == expected for s in LayoutProbe.seen), LayoutProbe.seen
        losses[layout] = LayoutProbe.losses
    assert losses["true"][0] == pytest.approx(losses["false"][0], rel=1e-5)
    assert losses["true"] != losses["false"]  # the layout did change the arithmetic


def test_channels_last_must_be_a_boolean(tmp_path):
    cfg = compose_config("train", [*QUICK, "task.channels_last=yes"], tmp_path)
    with pytest.raises(InstantiationException, match="task.channels_last must be true or false, got 'yes'"):
        train(cfg)
