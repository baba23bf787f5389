"""Training losses, one function per loss of the papers, named after the paper's symbol.

Sections: 3DHandPoseNet (paper A, SPEC §4) — L_FE, L_Ca, L_PR, L_len, L_dir, L_pose.
Every loss returns a scalar tensor averaged over the batch (B) unless stated otherwise.
Optional ``joint_mask`` (B, 21) {0, 1} marks annotated joints; masked joints contribute zero.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from handkit.skeleton import HAND_BONES, HAND_PARTS, bone_vectors

#: Below this squared length a vector is treated as zero (length 0, zero gradient).
_SQ_EPS = 1e-12
#: Floor on the bone length when normalising a bone to a unit direction.
_DIR_EPS = 1e-6

_BONE_PARENTS = [p for p, _ in HAND_BONES]
_BONE_CHILDREN = [c for _, c in HAND_BONES]


def _safe_norm(v: torch.Tensor) -> torch.Tensor:
    """Euclidean norm over the last dim; exactly 0 (with zero, finite gradient) at the origin."""
    sq = (v * v).sum(-1)
    nonzero = sq > _SQ_EPS
    return torch.where(
        nonzero, torch.sqrt(torch.where(nonzero, sq, torch.ones_like(sq))), torch.zeros_like(sq)
    )


def _bone_mask(joint_mask: torch.Tensor | None, like: torch.Tensor) -> torch.Tensor:
    """(B, 21) joint mask -> (B, 20) bone mask (both ends annotated); all ones for None."""
    if joint_mask is None:
        return torch.ones(like.shape[:2], dtype=like.dtype, device=like.device)
    m = joint_mask.to(like.dtype)
    return m[:, _BONE_CHILDREN] * m[:, _BONE_PARENTS]


# --------------------------------------------------------------------------- 3DHandPoseNet (paper A)
def heatmap_mse_loss(
    pred: torch.Tensor, target: torch.Tensor, joint_mask: torch.Tensor | None = None
) -> torch.Tensor:
    """Heatmap squared error ``1/B Σ_b Σ_n Σ_uv (Ĥ_n(u,v) − H_n(u,v))²``.

    pred, target (B, J, h, w); joint_mask (B, J). Summed over joints and pixels (as L_FE in
    SPEC §4), averaged over the batch.
    """
    if pred.shape != target.shape:
        raise ValueError(f"heatmap shapes differ: {tuple(pred.shape)} vs {tuple(target.shape)}")
    per_joint = ((pred - target) ** 2).sum(dim=(-2, -1))  # (B, J)
    if joint_mask is not None:
        per_joint = per_joint * joint_mask.to(per_joint.dtype)
    return per_joint.sum(1).mean()


def feature_extraction_loss(
    heatmaps: list[torch.Tensor], target: torch.Tensor, joint_mask: torch.Tensor | None = None
) -> torch.Tensor:
    """L_FE with intermediate supervision: ``Σ_stacks heatmap_mse_loss(Ĥ_stack, H)``.

    heatmaps: one (B, 21, h, w) per hourglass stack; target (B, 21, h, w).
    """
    return sum(heatmap_mse_loss(h, target, joint_mask) for h in heatmaps)


def cascade_loss(
    part_heatmaps: dict[str, torch.Tensor],
    target_heatmaps: torch.Tensor,
    joint_mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """L_Ca = Σ_s L_Cs, L_Cs the heatmap squared error over part s's joints.

    part_heatmaps: part -> (B, |s|, h', w') (parts of skeleton.HAND_PARTS); target_heatmaps
    (B, 21, h, w), area-averaged (adaptive average pooling) to (h', w') when they differ.
    """
    total = target_heatmaps.new_zeros(())
    for part, pred in part_heatmaps.items():
        idx = list(HAND_PARTS[part])
        target = target_heatmaps[:, idx]
        if target.shape[-2:] != pred.shape[-2:]:
            target = F.adaptive_avg_pool2d(target, pred.shape[-2:])
        total = total + heatmap_mse_loss(pred, target, None if joint_mask is None else joint_mask[:, idx])
    return total


def pose_regression_loss(
    joints3d: torch.Tensor,
    part_joints3d: dict[str, torch.Tensor] | None,
    target: torch.Tensor,
    joint_mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """L_PR = Σ_{s ∈ {A, P, F1..F5}} L_Rs,  L_Rs = 1/|s| Σ_{j∈s} ||Ĵ_j − J_j||², batch mean.

    joints3d (B, 21, 3) is the entire hand A; part_joints3d part -> (B, |s|, 3) (None for the
    baseline, then only s = A); target (B, 21, 3). |s| is the part size (masked joints add 0).
    """

    def part_term(pred: torch.Tensor, idx: list[int]) -> torch.Tensor:
        sq = ((pred - target[:, idx]) ** 2).sum(-1)  # (B, |s|)
        if joint_mask is not None:
            sq = sq * joint_mask[:, idx].to(sq.dtype)
        return sq.sum(1).mean() / len(idx)

    total = part_term(joints3d, list(range(joints3d.shape[1])))
    for part, pred in (part_joints3d or {}).items():
        total = total + part_term(pred, list(HAND_PARTS[part]))
    return total


def bone_length_loss(
    pred: torch.Tensor, target: torch.Tensor, joint_mask: torch.Tensor | None = None
) -> torch.Tensor:
    """L_len = Σ_bones | ||b̂_ij|| − ||b_ij|| |, over skeleton.HAND_BONES, batch mean.

    pred, target (B, 21, 3); a bone counts when both its joints are annotated.
    """
    diff = (_safe_norm(bone_vectors(pred)) - _safe_norm(bone_vectors(target))).abs()
    return (diff * _bone_mask(joint_mask, diff)).sum(1).mean()


def bone_direction_loss(
    pred: torch.Tensor, target: torch.Tensor, joint_mask: torch.Tensor | None = None
) -> torch.Tensor:
    """L_dir = Σ_bones || b̂_ij/||b̂_ij|| − b_ij/||b_ij|| ||, over skeleton.HAND_BONES, batch mean.

    pred, target (B, 21, 3). Directions are ``b / max(||b||, 1e-6)`` (a zero bone has a zero
    direction and a finite gradient); the outer norm is exactly zero for identical directions.
    """
    d_pred = F.normalize(bone_vectors(pred), dim=-1, eps=_DIR_EPS)
    d_target = F.normalize(bone_vectors(target), dim=-1, eps=_DIR_EPS)
    dist = _safe_norm(d_pred - d_target)
    return (dist * _bone_mask(joint_mask, dist)).sum(1).mean()


def pose3d_total_loss(
    outputs: dict,
    target_heatmaps: torch.Tensor,
    target_joints3d: torch.Tensor,
    *,
    use_bone_loss: bool,
    lambda_hm: float = 0.1,
    lambda_pr: float = 1.0,
    lambda_len: float = 0.001,
    lambda_dir: float = 0.1,
    joint_mask: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """L_pose = λ_hm (L_FE + L_Ca) + λ_pr L_PR + λ_len L_len + λ_dir L_dir  (SPEC §4).

    outputs: :class:`handkit.models.pose3dnet.Pose3DNet` output dict (``part_*`` keys present
    for the cascade variant: L_Ca and the part terms of L_PR are used only then).
    target_heatmaps (B, 21, h, w) at the stacks' resolution; target_joints3d (B, 21, 3) root-
    relative, normalised by the reference bone — the bone losses act on these normalised units.
    Default λ are the paper's (0.1, 1, 0.001, 0.1); paper A does not say whether its joints were in
    mm or normalised units when choosing them, so they are configs.

    Returns ``loss_fe``, ``loss_pr``, ``loss_ca`` (cascade), ``loss_len`` / ``loss_dir``
    (use_bone_loss) — the unweighted terms — and ``loss``, the weighted total.
    """
    terms = {"loss_fe": feature_extraction_loss(outputs["heatmaps"], target_heatmaps, joint_mask)}
    heatmap_total = terms["loss_fe"]
    if "part_heatmaps" in outputs:
        terms["loss_ca"] = cascade_loss(outputs["part_heatmaps"], target_heatmaps, joint_mask)
        heatmap_total = heatmap_total + terms["loss_ca"]
    terms["loss_pr"] = pose_regression_loss(
        outputs["joints3d"], outputs.get("part_joints3d"), target_joints3d, joint_mask
    )
    total = lambda_hm * heatmap_total + lambda_pr * terms["loss_pr"]
    if use_bone_loss:
        terms["loss_len"] = bone_length_loss(outputs["joints3d"], target_joints3d, joint_mask)
        terms["loss_dir"] = bone_direction_loss(outputs["joints3d"], target_joints3d, joint_mask)
        total = total + lambda_len * terms["loss_len"] + lambda_dir * terms["loss_dir"]
    terms["loss"] = total
    return terms
