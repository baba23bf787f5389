"""Teleop scenarios in the robot base frame: "move" reference paths, box carry and cup insertion
keyframes, and the ROBOT.md §5 success rules evaluated on a simulation log; :data:`TASKS` registers
the task scenarios (keyframes + success rule) by name.

Keyframes are a plain list ``[(t_s, {arm: ArmCommand}), ...]`` sorted by time: each entry is the robot-frame
TCP pose (m, wxyz) and the 6 Inspire commands (rad) an arm should have reached at ``t_s``. Between
keyframes position and hand commands are linear and the orientation is slerped
(:func:`interpolate_keyframes`); :func:`keyframe_frames` samples them at the control rate.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from handkit.rotations import slerp
from handkit.teleop.ik import mj_mat_to_quat
from handkit.teleop.robot import scene
from handkit.teleop.simlog import SimLog
from handkit.teleop.types import ArmCommand

if TYPE_CHECKING:
    from handkit.teleop.robot.model import RobotModel

Keyframes = list[tuple[float, dict[str, ArmCommand]]]
SHAPES = ("circle", "square", "figure8")

#: TCP orientation for side grasps (palm facing the object's side face, fingers forward +x, thumb up).
GRASP_MATRIX = {
    "right": np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]),
    "left": np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]),
}


def reference_path(shape: str, t: np.ndarray, period: float, radius: float = 0.1) -> np.ndarray:
    """In-plane offsets (T, 2) m (u lateral, v up) at times t (T,) s; offset 0 at t = 0, one loop per period.

    circle: radius r through the start point; square: side 2r at constant speed; figure8: u = r sin θ,
    v = (r/2) sin 2θ, with θ = 2π t / period.
    """
    if shape not in SHAPES:
        raise ValueError(f"reference_path: shape must be one of {SHAPES}, got {shape!r}")
    t = np.asarray(t, dtype=np.float64)
    theta = 2 * np.pi * t / period
    if shape == "circle":
        return radius * np.stack([np.cos(theta) - 1.0, np.sin(theta)], axis=-1)
    if shape == "figure8":
        return radius * np.stack([np.sin(theta), 0.5 * np.sin(2 * theta)], axis=-1)
    corners = radius * np.array([[0, 0], [0, 1], [-2, 1], [-2, -1], [0, -1], [0, 0]], dtype=np.float64)
    lengths = np.linalg.norm(np.diff(corners, axis=0), axis=1)
    s = np.mod(t / period, 1.0) * lengths.sum()
    edges = np.concatenate([[0.0], np.cumsum(lengths)])
    idx = np.clip(np.searchsorted(edges, s, side="right") - 1, 0, len(lengths) - 1)
    frac = ((s - edges[idx]) / lengths[idx])[..., None]
    return corners[idx] + frac * (corners[idx + 1] - corners[idx])


def move_targets(start: np.ndarray, arm: str, shape: str, t: np.ndarray, period: float,
                 radius: float = 0.1) -> np.ndarray:
    """TCP positions (T, 3) m for ``arm`` drawing ``shape`` in the vertical y-z plane from ``start`` (3,).

    Arms are mirrored: the left arm's lateral offset is the negated right arm's.
    """
    uv = reference_path(shape, t, period, radius)
    lateral = uv[..., 0] if arm == "right" else -uv[..., 0]
    return np.asarray(start, dtype=np.float64) + np.stack([np.zeros_like(lateral), lateral, uv[..., 1]], axis=-1)


def ideal_path(start: dict[str, ArmCommand], arms: Sequence[str], shape: str, period: float, radius: float,
               gain: np.ndarray, n_frames: int, frame_rate: float = 30.0) -> dict[str, np.ndarray]:
    """The ideal human-scaled robot path (F, 3) m of each of ``arms`` at the ``n_frames`` control
    frames of a move scenario: ``shape`` drawn from the arm's start position, scaled per axis by
    ``gain`` (3,) (the mapping's kp over the kp the pilot's stream was drawn for)."""
    t = np.arange(n_frames) / frame_rate
    return {a: start[a].pos + gain * move_targets(np.zeros(3), a, shape, t, period, radius) for a in arms}


def move_frames(start: dict[str, ArmCommand], shape: str, period: float, duration: float,
                frame_rate: float = 30.0, radius: float = 0.1) -> list[dict[str, ArmCommand]]:
    """Per-frame commands for every arm in ``start`` drawing ``shape``, orientation and hand held."""
    t = np.arange(round(duration * frame_rate)) / frame_rate
    paths = {a: move_targets(c.pos, a, shape, t, period, radius) for a, c in start.items()}
    return [{a: ArmCommand(pos=paths[a][k], quat=c.quat, hand=c.hand) for a, c in start.items()}
            for k in range(len(t))]


def interpolate_keyframes(keyframes: Keyframes, t: float) -> dict[str, ArmCommand]:
    """Commands at time t (s): linear in pos/hand, slerp in quat, held constant outside the keyframe span."""
    if not keyframes:
        raise ValueError("interpolate_keyframes: keyframes is empty")
    times = np.array([k[0] for k in keyframes])
    if np.any(np.diff(times) <= 0):
        raise ValueError(f"interpolate_keyframes: keyframe times must increase strictly, got {times}")
    i = int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1))
    if i == len(times) - 1:
        return dict(keyframes[i][1])
    s = float(np.clip((t - times[i]) / (times[i + 1] - times[i]), 0.0, 1.0))
    a, b = keyframes[i][1], keyframes[i + 1][1]
    return {arm: ArmCommand(pos=(1 - s) * a[arm].pos + s * b[arm].pos, quat=slerp(a[arm].quat, b[arm].quat, s),
                            hand=(1 - s) * a[arm].hand + s * b[arm].hand) for arm in a}


def keyframe_frames(keyframes: Keyframes, frame_rate: float = 30.0) -> list[dict[str, ArmCommand]]:
    """Sample ``keyframes`` at ``frame_rate`` Hz from t = 0 to the last keyframe time."""
    n = round(keyframes[-1][0] * frame_rate) + 1
    return [interpolate_keyframes(keyframes, k / frame_rate) for k in range(n)]


def _command(pos, quat, hand) -> ArmCommand:
    return ArmCommand(pos=np.asarray(pos, dtype=np.float64), quat=quat, hand=np.asarray(hand, dtype=np.float64))


#: Hand poses (INSPIRE_COMMANDS order): open, flat (fingers straight for the box) and a cup wrap
#: (four fingers curled around the cup's front, thumb left open above the rim).
HAND_OPEN = np.zeros(6)
HAND_FLAT = np.array([0.0, 0.0, 0.15, 0.15, 0.15, 0.15])
HAND_WRAP = np.array([0.0, 0.0, 1.4, 1.4, 1.4, 1.4])

BOX_LIFT = 0.10
BOX_TRANSLATE = np.array([0.0, 0.20, 0.0])
#: Palm pre-contact gap and squeeze depth past contact, m (ROBOT.md §5).
PRE_CONTACT_GAP = 0.005
BOX_SQUEEZE = 0.02


def box_carry_keyframes(start: dict[str, ArmCommand]) -> Keyframes:
    """Bimanual box carry from the ``start`` poses: approach, squeeze, lift 10 cm, translate 20 cm, set down, release.

    Palms face the box's ±y faces, TCP 2 cm behind the box centre at its mid-height, fingers forward.
    The squeeze presses the thumbs' proximal links (they stand ~3 cm proud of the palm) into the faces.
    """
    centre = scene.BOX_CENTER
    quat = {a: mj_mat_to_quat(GRASP_MATRIX[a]) for a in ("left", "right")}
    side = {"left": 1.0, "right": -1.0}

    def at(offset_y, lift, shift, hand):
        return {a: _command(centre + [-0.02, side[a] * (scene.BOX_HALF[1] + offset_y), lift] + shift, quat[a], hand)
                for a in ("left", "right")}

    zero = np.zeros(3)
    return [
        (0.0, dict(start)),
        (2.0, at(0.12, 0.0, zero, HAND_FLAT)),
        (3.0, at(PRE_CONTACT_GAP, 0.0, zero, HAND_FLAT)),
        (3.8, at(-BOX_SQUEEZE, 0.0, zero, HAND_FLAT)),
        (4.3, at(-BOX_SQUEEZE, 0.0, zero, HAND_FLAT)),
        (5.3, at(-BOX_SQUEEZE, BOX_LIFT, zero, HAND_FLAT)),
        (7.0, at(-BOX_SQUEEZE, BOX_LIFT, BOX_TRANSLATE, HAND_FLAT)),
        (9.5, at(-BOX_SQUEEZE, BOX_LIFT, BOX_TRANSLATE, HAND_FLAT)),
        (10.5, at(-BOX_SQUEEZE, 0.005, BOX_TRANSLATE, HAND_FLAT)),
        (11.3, at(0.06, 0.005, BOX_TRANSLATE, HAND_OPEN)),
    ]


CUP_LIFT = 0.10
#: TCP height above cup A's inner bottom while grasping, m (grip high so the hand clears cup B's rim).
CUP_GRIP_HEIGHT = 0.085
CUP_SQUEEZE = 0.012
#: The TCP grasps cup A this far behind its axis (-x); the closing fingers pull the cup onto the TCP's x.
CUP_GRASP_BACK = 0.01
#: Lateral distance TCP -> cup A axis once the wrap grasp has settled, m (measured in simulation).
CUP_IN_HAND_Y = 0.025
#: Final height of cup A's inner bottom above cup B's inner bottom, m.
CUP_SEAT_GAP = 0.015


def cup_insertion_keyframes(start: dict[str, ArmCommand]) -> Keyframes:
    """Right hand grasps cup A from its -y side (fingers wrap its front), lifts 10 cm, moves over cup B, descends
    until A's bottom is :data:`CUP_SEAT_GAP` above B's. Other arms hold their start pose.
    """
    quat = mj_mat_to_quat(GRASP_MATRIX["right"])
    a_base, b_base = scene.CUP_A_BASE, scene.CUP_B_BASE
    r = scene.CUP_A_RADIUS
    seat_z = b_base[2] + CUP_SEAT_GAP

    def at(base, dx, offset_y, z, hand):
        pos = np.array([base[0] + dx, base[1] - r - offset_y, z + CUP_GRIP_HEIGHT])
        return {**{a: c for a, c in start.items() if a != "right"}, "right": _command(pos, quat, hand)}

    table_z = a_base[2]
    lifted = table_z + CUP_LIFT
    return [
        (0.0, dict(start)),
        (2.0, at(a_base, -CUP_GRASP_BACK, 0.05, table_z, HAND_OPEN)),
        (3.0, at(a_base, -CUP_GRASP_BACK, PRE_CONTACT_GAP, table_z, HAND_OPEN)),
        (3.6, at(a_base, -CUP_GRASP_BACK, -CUP_SQUEEZE, table_z, HAND_OPEN)),
        (4.4, at(a_base, -CUP_GRASP_BACK, -CUP_SQUEEZE, table_z, HAND_WRAP)),
        (5.4, at(a_base, -CUP_GRASP_BACK, -CUP_SQUEEZE, lifted, HAND_WRAP)),
        (7.0, at(b_base, 0.0, CUP_IN_HAND_Y - r, lifted, HAND_WRAP)),
        (7.8, at(b_base, 0.0, CUP_IN_HAND_Y - r, lifted, HAND_WRAP)),
        (9.3, at(b_base, 0.0, CUP_IN_HAND_Y - r, seat_z, HAND_WRAP)),
        (10.0, at(b_base, 0.0, CUP_IN_HAND_Y - r, seat_z, HAND_WRAP)),
    ]


@dataclass(frozen=True)
class TaskResult:
    """Success by the ROBOT.md §5 rule, the time (s, log clock) it was met (nan if never) and worst-case details."""

    success: bool
    time_to_success: float
    details: dict[str, float]

    def scores(self) -> dict[str, bool | float | None]:
        """``{"success", "time_to_success_s"}`` for :func:`handkit.teleop.scoring.score_run` (None when never met)."""
        when = self.time_to_success
        return {"success": self.success, "time_to_success_s": float(when) if np.isfinite(when) else None}


def _tilt_deg(quat: np.ndarray) -> np.ndarray:
    """Angle (deg) between each body's z axis and world z for (N, 4) wxyz quats."""
    x, y = quat[:, 1], quat[:, 2]
    cos = 1.0 - 2.0 * (x * x + y * y)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _first_held(ok: np.ndarray, t: np.ndarray, hold_s: float) -> float:
    """Time at which ``ok`` has been true continuously for ``hold_s`` seconds (nan if never)."""
    start = None
    for i in range(len(ok)):
        if not ok[i]:
            start = None
            continue
        start = t[i] if start is None else start
        if t[i] - start >= hold_s - 1e-9:
            return float(t[i])
    return float("nan")


def box_carry_success(log: SimLog, lift: float = BOX_LIFT, hold_s: float = 2.0,
                      max_slip: float = 0.010, max_tilt_deg: float = 10.0) -> TaskResult:
    """Box carry rule (ROBOT.md §5): the box rises >= 80 % of the hand lift, slips < 10 mm relative to the hands'
    midpoint (since lift-off) and tilts < 10°, all held for ``hold_s`` seconds.

    The hand lift is the smaller of the commanded ``lift`` (m) and the hands' achieved rise since lift-off.
    """
    t, box, box_q = log.t, log.objects["box"].pos, log.objects["box"].quat
    hands = 0.5 * (log.arms["left"].pos_actual + log.arms["right"].pos_actual)
    rise = box[:, 2] - box[0, 2]
    lifted = np.flatnonzero(rise > 0.005)
    if len(lifted) == 0:
        return TaskResult(False, float("nan"), {"max_rise_m": float(rise.max())})
    hand_base = hands[lifted[0], 2] - rise[lifted[0]]
    hand_lift = min(lift, float(np.max(hands[lifted[0]:, 2]) - hand_base))
    offset = box - hands
    slip = np.linalg.norm(offset - offset[lifted[0]], axis=1)
    slip[: lifted[0]] = 0.0
    tilt = _tilt_deg(box_q)
    ok = (rise >= 0.8 * hand_lift) & (slip < max_slip) & (tilt < max_tilt_deg)
    when = _first_held(ok, t, hold_s)
    up = rise >= 0.8 * hand_lift
    details = {"max_rise_m": float(rise.max()), "hand_lift_m": hand_lift,
               "slip_m": float(slip[up].max()) if up.any() else float("nan"),
               "tilt_deg": float(tilt[up].max()) if up.any() else float("nan")}
    return TaskResult(bool(np.isfinite(when)), when, details)


def cup_insertion_success(log: SimLog, arm: str = "right", max_offset: float = 0.01,
                          max_angle_deg: float = 10.0, min_depth_frac: float = 0.5,
                          max_drop: float = 0.02) -> TaskResult:
    """Cup insertion rule (ROBOT.md §5): cup A's axis within 1 cm and 10° of cup B's, A descended to >= 50 % of
    B's depth, and no drop (A never moved > ``max_drop`` m relative to the hand after lift-off)."""
    t = log.t
    a_pos, a_q = log.objects["cup_a"].pos, log.objects["cup_a"].quat
    b_pos = log.objects["cup_b"].pos
    hand = log.arms[arm].pos_actual
    lifted = np.flatnonzero(a_pos[:, 2] - a_pos[0, 2] > 0.01)
    if len(lifted) == 0:
        return TaskResult(False, float("nan"), {"max_rise_m": float(np.max(a_pos[:, 2] - a_pos[0, 2]))})
    rel = a_pos - hand
    drift = np.linalg.norm(rel - rel[lifted[0]], axis=1)
    drift[: lifted[0]] = 0.0
    dropped = np.maximum.accumulate(drift) > max_drop
    offset = np.linalg.norm(a_pos[:, :2] - b_pos[:, :2], axis=1)
    angle = _tilt_deg(a_q)
    rim = b_pos[:, 2] + scene.CUP_B_DEPTH
    depth = (rim - (a_pos[:, 2] - scene.CUP_A_BOTTOM)) / scene.CUP_B_DEPTH
    ok = (offset < max_offset) & (angle < max_angle_deg) & (depth >= min_depth_frac) & ~dropped
    hit = np.flatnonzero(ok)
    when = float(t[hit[0]]) if len(hit) else float("nan")
    details = {"final_offset_m": float(offset[-1]), "final_depth_frac": float(depth[-1]),
               "final_angle_deg": float(angle[-1]), "max_drift_m": float(drift.max())}
    return TaskResult(len(hit) > 0, when, details)


@dataclass(frozen=True)
class Task:
    """A task scenario: its ``name`` (also the name of its scene), the robot ``keyframes`` script
    from the arms' start commands, its ROBOT.md §5 ``success`` rule and the ``arms`` the script drives."""

    name: str
    keyframes: Callable[[dict[str, ArmCommand]], Keyframes]
    success: Callable[[SimLog], TaskResult]
    arms: tuple[str, ...]

    def keyframes_for(self, robot: RobotModel, start: dict[str, ArmCommand]) -> Keyframes:
        """:attr:`keyframes` from ``start``; raises when ``robot`` lacks one of :attr:`arms`."""
        if not set(self.arms) <= set(robot.arms):
            need = " and ".join(f"a {a}" for a in self.arms)
            raise ValueError(f"scenario={self.name} needs {need} arm; robot {robot.name} has {robot.arms}")
        return self.keyframes(start)


#: Task scenarios by name.
TASKS: dict[str, Task] = {t.name: t for t in (
    Task("box_carry", box_carry_keyframes, box_carry_success, ("left", "right")),
    Task("cup_insertion", cup_insertion_keyframes, cup_insertion_success, ("right",)),
)}
