"""Per-frame robot arm command shared by the teleop mapping, the simulator and scoring.

Frames and units (shared teleop contract): robot base frame in metres, MuJoCo world
(x forward, y left, z up); quaternions are (w, x, y, z); Inspire finger commands in radians.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Order of the 6 Inspire hand commands (SPEC §6 f4: rθ1, bθ1, bθ5, bθ9, bθ13, bθ17).
INSPIRE_COMMANDS = ("thumb_rotation", "thumb_bend", "index", "middle", "ring", "little")
#: Lower command limit per entry of :data:`INSPIRE_COMMANDS`, rad (0 = open).
INSPIRE_LOWER = np.zeros(6)
#: Upper command limit per entry of :data:`INSPIRE_COMMANDS`, rad.
INSPIRE_UPPER = np.array([1.30, 0.68, 1.62, 1.62, 1.62, 1.62])
INSPIRE_LOWER.flags.writeable = False
INSPIRE_UPPER.flags.writeable = False


@dataclass(frozen=True)
class ArmCommand:
    """Target for one arm at one control frame.

    pos (3,) m in the robot base frame; quat (4,) unit quaternion wxyz of the TCP;
    hand (6,) rad in :data:`INSPIRE_COMMANDS` order; hold True when the mapping repeated the
    previous command because the hand was missing / invalid.
    """

    pos: np.ndarray
    quat: np.ndarray
    hand: np.ndarray
    hold: bool = False

    def __post_init__(self):
        for name, size in (("pos", 3), ("quat", 4), ("hand", 6)):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.shape != (size,):
                raise ValueError(f"ArmCommand.{name}: expected shape ({size},), got {value.shape}")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"ArmCommand.{name}: contains non-finite values {value}")
            value = value.copy()
            value.flags.writeable = False
            object.__setattr__(self, name, value)
        object.__setattr__(self, "hold", bool(self.hold))
