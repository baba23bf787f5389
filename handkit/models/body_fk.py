"""DuHandLocNet's body forward kinematics (SPEC §2): the FK hand points of the body keypoints and
the handedness rule that labels each detected hand with the side of the nearest one."""

from __future__ import annotations

import torch

from handkit.skeleton import BODY_ARM_CHAINS, hand_point_from_arm


def fk_hand_points(body_points: torch.Tensor, ratio: float) -> torch.Tensor:
    """Body FK hand points: body_points (B, 10, 2) -> (B, 2, 2) [left, right] with
    ``P_hand = P_wrist + r (P_wrist - P_elbow)`` per side (skeleton.BODY_ARM_CHAINS)."""
    wrists = body_points[:, [BODY_ARM_CHAINS[s][0] for s in ("left", "right")]]
    elbows = body_points[:, [BODY_ARM_CHAINS[s][1] for s in ("left", "right")]]
    return hand_point_from_arm(wrists, elbows, ratio)


def assign_handedness(
    centers: torch.Tensor, class_sides: torch.Tensor, fk_points: torch.Tensor, gate_px: float
) -> torch.Tensor:
    """Handedness of detections: side = argmin_s ||c - P_s|| when that distance is under
    ``gate_px``, else the class head's side.

    centers (B, K, 2) px; class_sides (B, K) long (0 left, 1 right, -1 unknown); fk_points
    (B, 2, 2) px [left, right] (non-finite = missing). Returns (B, K) long.
    """
    dist = torch.linalg.vector_norm(centers[:, :, None, :] - fk_points[:, None, :, :], dim=-1)  # (B, K, 2)
    dist = torch.nan_to_num(dist, nan=float("inf"))
    nearest_dist, nearest = dist.min(-1)
    return torch.where(nearest_dist < gate_px, nearest, class_sides.long())
