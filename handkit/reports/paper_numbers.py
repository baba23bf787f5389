"""The papers' reported figures (SPEC §7): the "paper" rows of the comparison tables.

These are the published numbers, kept as references to compare against; handkit's own numbers
always come from metrics files.
"""

#: Paper A, Fig. 9: the "3D PCK" of the 3DHandPoseNet ablation, trained and tested on FreiHAND. The paper
#: names 3D PCK and its AUC over 20-50 mm as its metrics but not which one (or which threshold) Fig. 9 shows.
POSE3D_ABLATION_FIG9: dict[str, float] = {
    "pose3d_baseline": 0.893,
    "pose3d_cascade": 0.929,
    "pose3d_bone": 0.938,
    "pose3d_full": 0.955,
}
#: What the Fig. 9 numbers measure (the tables' column name for them).
POSE3D_ABLATION_FIG9_METRIC = "paper A Fig. 9: 3D PCK (FreiHAND, threshold not stated)"
POSE3D_ABLATION_LABELS: dict[str, str] = {
    "pose3d_baseline": "baseline (2 HG + res + 2 FC)",
    "pose3d_cascade": "+cascade",
    "pose3d_bone": "+bone loss",
    "pose3d_full": "3DHandPoseNet (cascade + bone)",
}

#: Detectors compared in paper A Table 1 / paper B Tables III-IV, in the papers' row order.
DETECTOR_ROWS: tuple[str, ...] = (
    "Faster R-CNN", "SSD", "RetinaNet", "YOLOv3", "YOLOv4", "CornerNet", "CenterNet", "HandDetNet", "DuHandLocNet",
)
#: Egohands AP@[.50:.95] (paper A Table 1 = paper B Table III).
EGOHANDS_AP: dict[str, float] = dict(zip(DETECTOR_ROWS, (0.730, 0.716, 0.768, 0.730, 0.732, 0.774, 0.781, 0.798, 0.797)))
#: Frames/s on 2x TITAN RTX (paper B Table III; DuHandLocNet not timed there).
EGOHANDS_FPS: dict[str, float] = dict(zip(DETECTOR_ROWS[:-1], (6, 67, 14, 77, 46, 73, 94, 92)))
#: Oxford Hands AP@[.50:.95] (paper B Table IV; paper A Table 1 gives CenterNet .438).
OXFORD_AP: dict[str, float] = dict(zip(DETECTOR_ROWS, (0.426, 0.392, 0.421, 0.437, 0.402, 0.437, 0.445, 0.446, 0.448)))
#: handkit experiment -> the detector row it reproduces.
DETECTOR_EXPERIMENTS: dict[str, str] = {
    "det_centernet": "CenterNet",
    "det_handdetnet": "HandDetNet",
    "det_duhandlocnet": "DuHandLocNet",
}
#: Paper A Table 2: DuHandLocNet AP@0.5 on DualHands per side and side-agnostic.
DUALHANDS_AP50: dict[str, float] = {"left": 0.9843, "right": 0.9786, "hand": 0.9863}
#: Paper B Table V: HandDetNet on 3MHand per input, (AP@[.50:.95], AP@.5, AP@.75).
FUSION_AP: dict[str, tuple[float, float, float]] = {
    "rgb": (0.736, 0.976, 0.887),
    "depth": (0.653, 0.956, 0.722),
    "fusion1": (0.731, 0.974, 0.866),
    "fusion2": (0.708, 0.954, 0.836),
    "fusion3": (0.745, 0.977, 0.879),
}
FUSION_LABELS: dict[str, str] = {
    "rgb": "RGB", "depth": "Depth", "fusion1": "Fusion 1 (0.5 RGB + 0.5 D)", "fusion2": "Fusion 2 (D, G, B)",
    "fusion3": "Fusion 3 (HSV, V = D)",
}

#: Paper B, Table B-VIII (SPEC §6-7): circle-tracking test of the teleoperation system.
TELEOP_TABLE_B8: dict[str, float] = {
    "track_mean_mm": 9.3,
    "latency_ms": 680.0,
}
#: What each teleop error measures (SPEC §6-7, ROBOT.md §5), for the tables' column notes. The
#: paper's figure comes from its real system: a pilot's hand seen by the camera drives the robot on
#: the circle-tracking test, so it covers the whole chain (SPEC §6 "Evaluation"); SPEC does not
#: say more precisely against which reference path it was taken.
TELEOP_MEASURES: dict[str, str] = {
    "paper": (
        "mean tracking error and delay of the paper's real robot on its circle-tracking test, end to end "
        "from the pilot's hand (camera, perception, mapping, robot)"
    ),
    "ours_servo": (
        "our simulated robot's TCP against its commanded target, ||target - actual TCP|| after the warm-up, "
        "pooled over the arms: IK residual + servo / simulation error only, blind to the pilot's hand"
    ),
    "ours_e2e": (
        "our simulated robot's TCP against the pilot's ideal human-scaled path at the control frames after the "
        "warm-up, pooled over the arms (perception + mapping + IK + servo), and the best-fit shift between the "
        "two (0-500 ms grid)"
    ),
}
#: Paper B, teleoperation tasks: every trial succeeded within this many seconds.
TELEOP_TASK_LIMITS_S: dict[str, float] = {
    "box_carry": 100.0,
    "cup_insertion": 90.0,
}
