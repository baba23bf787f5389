"""The optimiser recipe the papers' tasks share (SPEC §7): Adam with step drops of the lr."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch


def adam_multistep(parameters: Iterable[torch.nn.Parameter], optim: dict[str, Any]) -> dict[str, Any]:
    """Lightning ``configure_optimizers`` dict: Adam (``lr``, ``weight_decay``) and a MultiStepLR
    dropping by ``gamma`` at ``milestones``, counted in ``interval`` units (``epoch`` or ``step``)."""
    opt = torch.optim.Adam(parameters, lr=optim["lr"], weight_decay=optim.get("weight_decay", 0.0))
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, milestones=list(optim["milestones"]), gamma=optim["gamma"])
    return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": optim.get("interval", "epoch")}}
