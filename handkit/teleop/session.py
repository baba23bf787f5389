"""One teleop session (SPEC §6, ROBOT.md §5): the robot (with a task scene), its DLS IK, the arms'
start commands and the mapping; :meth:`Session.run` drives a pilot's hand stream through
mapping -> IK -> physics and returns the :class:`~handkit.teleop.simlog.SimLog`.

Used by ``handkit-teleop`` (:mod:`handkit.teleop.run`) and ``benchmarks/bench_teleop.py``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from handkit.capture.records import HandRecord
from handkit.teleop.ik import DLSIK
from handkit.teleop.mapping import MappingConfig, TeleopMapper
from handkit.teleop.robot import RobotModel, build_robot
from handkit.teleop.sim import FRAME_RATE, initial_commands, simulate
from handkit.teleop.simlog import SimLog
from handkit.teleop.types import ArmCommand


@dataclasses.dataclass(frozen=True)
class Session:
    """A built ``robot``, its ``ik``, the ``start`` command of every arm (the TCP pose at the init
    pose, hand open: the targets before any command) and the ``mapping``."""

    robot: RobotModel
    ik: DLSIK
    start: dict[str, ArmCommand]
    mapping: MappingConfig

    def mapper(self) -> TeleopMapper:
        """A fresh mapper whose arms start at their :attr:`start` commands."""
        return TeleopMapper(self.mapping, initial={a: self.start[a] for a in self.mapping.arms})

    def run(self, frames: Iterable[Sequence[HandRecord]], frame_rate: float = FRAME_RATE,
            mapper: TeleopMapper | None = None) -> SimLog:
        """Map ``frames`` (the hand records of each control frame, drawn lazily) with ``mapper``
        (default a fresh :meth:`mapper`; pass one to read its statistics afterwards) and simulate
        them at ``frame_rate`` frames/s; the log's counts gain the mapper's as ``mapping_<name>``."""
        mapper = mapper if mapper is not None else self.mapper()
        log = simulate(self.robot, (mapper.step(f) for f in frames), ik=self.ik, frame_rate=frame_rate)
        return log.with_counts({f"mapping_{k}": v for k, v in mapper.counts.items()})


def build_session(robot: str = "baxter_inspire", scene: str | None = None, mapping: MappingConfig | None = None,
                  ik_options: Mapping[str, Any] | None = None) -> Session:
    """Build ``robot`` with ``scene`` (None, or a task name of :data:`handkit.teleop.scenarios.TASKS`),
    a :class:`DLSIK` with the keyword ``ik_options`` (damping, max_step, iterations), the start
    commands, and ``mapping`` (default: every arm of the robot, default gains). Raises when the
    mapping names an arm the robot lacks."""
    model = build_robot(robot, scene)
    mapping = mapping if mapping is not None else MappingConfig(arms=model.arms)
    unknown = set(mapping.arms) - set(model.arms)
    if unknown:
        raise ValueError(f"mapping.arms: {sorted(unknown)} not on robot {model.name} (arms {model.arms})")
    ik = DLSIK(model, **(ik_options or {}))
    return Session(model, ik, initial_commands(model, ik), mapping)
