"""Training losses, one function per loss of the papers, named after the paper's symbol.

Sections: 3DHandPoseNet (paper A, SPEC §4) — L_FE, L_Ca, L_PR, L_len, L_dir, L_pose; detection
(SPEC §2) — L_ce / L_co, L_size, L_off, L_hm, L_b and the detectors' total; gestures (SPEC §5) —
the HandClasNet stream / fused cross-entropy.
Every loss returns a scalar tensor averaged over the batch (B) unless stated otherwise.
Optional ``joint_mask`` (B, 21) {0, 1} marks annotated joints; masked joints contribute zero.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from handkit.codecs.heatmap import decode_heatmaps, windowed_soft_argmax
from handkit.models.body_fk import fk_hand_points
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
    kp3d_norm: torch.Tensor,
    part_kp3d_norm: dict[str, torch.Tensor] | None,
    target: torch.Tensor,
    joint_mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """L_PR = Σ_{s ∈ {A, P, F1..F5}} L_Rs,  L_Rs = 1/|s| Σ_{j∈s} ||Ĵ_j − J_j||², batch mean.

    kp3d_norm (B, 21, 3) is the entire hand A; part_kp3d_norm part -> (B, |s|, 3) (None for the
    baseline, then only s = A); target (B, 21, 3). |s| is the part size (masked joints add 0).
    """

    def part_term(pred: torch.Tensor, idx: list[int]) -> torch.Tensor:
        sq = ((pred - target[:, idx]) ** 2).sum(-1)  # (B, |s|)
        if joint_mask is not None:
            sq = sq * joint_mask[:, idx].to(sq.dtype)
        return sq.sum(1).mean() / len(idx)

    total = part_term(kp3d_norm, list(range(kp3d_norm.shape[1])))
    for part, pred in (part_kp3d_norm or {}).items():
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
    target_kp3d_norm: torch.Tensor,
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
    target_heatmaps (B, 21, h, w) at the stacks' resolution; target_kp3d_norm (B, 21, 3) root-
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
        outputs["kp3d_norm"], outputs.get("part_kp3d_norm"), target_kp3d_norm, joint_mask
    )
    total = lambda_hm * heatmap_total + lambda_pr * terms["loss_pr"]
    if use_bone_loss:
        terms["loss_len"] = bone_length_loss(outputs["kp3d_norm"], target_kp3d_norm, joint_mask)
        terms["loss_dir"] = bone_direction_loss(outputs["kp3d_norm"], target_kp3d_norm, joint_mask)
        total = total + lambda_len * terms["loss_len"] + lambda_dir * terms["loss_dir"]
    terms["loss"] = total
    return terms


# --------------------------------------------------------------------------- detection (SPEC §2)
#: Default weights of detection_total_loss: CenterNet's 0.1 / 1 for size / offset, unit otherwise.
DETECTION_LOSS_WEIGHTS: dict[str, float] = {
    "lambda_size": 0.1,
    "lambda_offset": 1.0,
    "lambda_corner": 1.0,
    "lambda_body": 1.0,
    "lambda_bio": 1.0,
}


def center_focal_loss(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """CenterNet focal loss L_ce (SPEC §2), α = 2, β = 4, also L_co for the corner heatmaps.

    logits (B, C, h, w) predicted heatmap before the sigmoid (Y = sigmoid(logits)); target Ŷ
    (B, C, h, w) Gaussian-splatted, 1 exactly at the N hand cells:
    ``-1/N Σ [(1-Y)^2 log Y if Ŷ = 1 else (1-Ŷ)^4 Y^2 log(1-Y)]``, N = number of Ŷ = 1 cells in
    the batch (the sum itself when N = 0).
    """
    if logits.shape != target.shape:
        raise ValueError(f"center_focal_loss: logits {tuple(logits.shape)} and target {tuple(target.shape)} differ")
    prob = torch.sigmoid(logits)
    pos = target == 1
    pos_term = (1 - prob) ** 2 * F.logsigmoid(logits)
    neg_term = (1 - target) ** 4 * prob**2 * F.logsigmoid(-logits)
    loss = -torch.where(pos, pos_term, neg_term).sum()
    return loss / pos.sum().clamp(min=1)


def _gathered_l1(pred: torch.Tensor, target: torch.Tensor, index: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``1/N Σ_k |pred[:, :, index_k] − target_k|_1`` over the N masked hands.

    pred (B, 2, h, w) map; target (B, M, 2); index (B, M) flat cells; mask (B, M) bool.
    """
    bsz, ch = pred.shape[:2]
    at_cells = pred.flatten(2).gather(2, index[:, None, :].expand(bsz, ch, index.shape[1])).transpose(1, 2)
    m = mask.to(pred.dtype)[..., None]
    return ((at_cells - target).abs() * m).sum() / m.sum().clamp(min=1)


def size_l1_loss(pred: torch.Tensor, target: torch.Tensor, index: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """L_size = 1/N Σ_k |ŵ_k − w_k| + |ĥ_k − h_k| at the GT center cells (SPEC §2).

    pred (B, 2, h, w) output cells; target (B, M, 2); index (B, M) long; mask (B, M) bool.
    (CenterNet's code averages over the 2N coordinates instead, i.e. half of this.)
    """
    return _gathered_l1(pred, target, index, mask)


def offset_l1_loss(pred: torch.Tensor, target: torch.Tensor, index: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """L_off = 1/N Σ_k |O_p̃k − (p_k/S − p̃_k)| at the GT center cells (SPEC §2); shapes as
    :func:`size_l1_loss`."""
    return _gathered_l1(pred, target, index, mask)


def body_heatmap_loss(pred: torch.Tensor, target: torch.Tensor, visible: torch.Tensor | None = None) -> torch.Tensor:
    """L_hm = 1/k Σ_j ||h_j − ĥ_j||² (SPEC §2), the norm taken as the per-pixel mean (SimpleBaseline's
    MSE): pred, target (B, k, h, w); visible (B, k) masks unannotated keypoints; mean over B and k."""
    if pred.shape != target.shape:
        raise ValueError(f"body_heatmap_loss: pred {tuple(pred.shape)} and target {tuple(target.shape)} differ")
    per_joint = ((pred - target) ** 2).mean(dim=(-2, -1))  # (B, k)
    if visible is not None:
        per_joint = per_joint * visible.to(per_joint.dtype)
    return per_joint.mean()


def biological_constraint_loss(
    center_logits: torch.Tensor,
    body_heatmaps: torch.Tensor,
    index: torch.Tensor,
    labels: torch.Tensor,
    sides: torch.Tensor,
    mask: torch.Tensor,
    stride: int,
    *,
    fk_ratio: float,
    window: int,
    body_beta: float,
    body_stride: float | None = None,
) -> torch.Tensor:
    """L_b = 1/N Σ_k ||c_k − P_{s_k}|| / D (SPEC §2), differentiable through both heatmaps.

    center_logits (B, C, h, w); body_heatmaps (B, 10, h', w'); index (B, M) flat GT center cells;
    labels (B, M) class channel of each hand; sides (B, M) long 0 left / 1 right (-1 unknown:
    not counted); mask (B, M) bool. c_k: soft-argmax of the center logits over the (2·window+1)²
    cells around hand k's GT cell (softmax of the logits), at the cell middle ``(x + 0.5) S`` px.
    P_s: :func:`fk_hand_points` of the body keypoints soft-argmaxed with ``body_beta``. D: the input
    image diagonal ``S sqrt(h² + w²)``. N: the counted hands (0 -> loss 0). ``body_stride``: input
    px per body heatmap px (default ``stride``; larger when the body net sees a downscaled image).
    """
    h, w = center_logits.shape[-2:]
    cells = torch.stack([index % w, torch.div(index, w, rounding_mode="floor")], dim=-1)
    keep = mask & (sides >= 0)
    channels = torch.where(keep, labels, 0).long()
    centers = (windowed_soft_argmax(center_logits, cells, channels, window) + 0.5) * stride  # (B, M, 2) px
    body_px = decode_heatmaps(body_heatmaps, stride if body_stride is None else body_stride, body_beta)
    hand_px = fk_hand_points(body_px, fk_ratio)  # (B, 2, 2)
    target = hand_px.gather(1, sides.clamp(min=0).long()[..., None].expand(*sides.shape, 2))  # (B, M, 2)
    dist = torch.linalg.vector_norm(centers - target, dim=-1)
    diagonal = stride * (h**2 + w**2) ** 0.5
    k = keep.to(dist.dtype)
    return (dist * k).sum() / k.sum().clamp(min=1) / diagonal


def detection_total_loss(
    outputs: dict[str, torch.Tensor],
    targets: dict[str, torch.Tensor],
    weights: dict[str, float] | None = None,
    stride: int = 4,
    body: dict[str, float] | None = None,
) -> dict[str, torch.Tensor]:
    """Detector loss ``L_ce + λ_s L_size + λ_o L_off [+ λ_co L_co] [+ λ_hm L_hm + λ_b L_b]`` (SPEC §2).

    outputs: a detector's dict (``center``, ``size``, ``offset``; ``corners`` and ``body`` when
    present add their terms). targets: :func:`handkit.codecs.centernet.encode_centernet_targets`'s
    dict plus, for ``body``, ``body_heatmaps`` (B, 10, h, w), ``body_visible`` (B, 10),
    ``labels`` (B, M) and ``sides`` (B, M). weights: keys of DETECTION_LOSS_WEIGHTS (defaults
    for missing ones). stride: the model's output stride. body: the keyword arguments
    ``fk_ratio``, ``window``, ``body_beta`` [, ``body_stride``] of :func:`biological_constraint_loss`
    (the model's ``fk_ratio`` / ``body_beta`` / ``body_stride``), required when ``outputs`` has ``body``.
    Returns the unweighted terms ``loss_center``, ``loss_size``, ``loss_offset`` [, ``loss_corner``]
    [, ``loss_body``, ``loss_bio``] and ``loss``, the weighted total.
    """
    unknown = set(weights or {}) - set(DETECTION_LOSS_WEIGHTS)
    if unknown:
        raise ValueError(f"detection_total_loss: unknown weights {sorted(unknown)}; known {sorted(DETECTION_LOSS_WEIGHTS)}")
    lam = {**DETECTION_LOSS_WEIGHTS, **(weights or {})}
    index, mask = targets["index"], targets["mask"]
    terms = {
        "loss_center": center_focal_loss(outputs["center"], targets["center"]),
        "loss_size": size_l1_loss(outputs["size"], targets["size"], index, mask),
        "loss_offset": offset_l1_loss(outputs["offset"], targets["offset"], index, mask),
    }
    total = terms["loss_center"] + lam["lambda_size"] * terms["loss_size"] + lam["lambda_offset"] * terms["loss_offset"]
    if "corners" in outputs:
        terms["loss_corner"] = center_focal_loss(outputs["corners"], targets["corners"])
        total = total + lam["lambda_corner"] * terms["loss_corner"]
    if "body" in outputs:
        if body is None:
            raise ValueError("detection_total_loss: outputs have 'body' heatmaps but no body settings "
                             "(fk_ratio, window, body_beta) were given")
        terms["loss_body"] = body_heatmap_loss(outputs["body"], targets["body_heatmaps"], targets["body_visible"])
        terms["loss_bio"] = biological_constraint_loss(
            outputs["center"], outputs["body"], index, targets["labels"], targets["sides"], mask, stride, **body
        )
        total = total + lam["lambda_body"] * terms["loss_body"] + lam["lambda_bio"] * terms["loss_bio"]
    terms["loss"] = total
    return terms


# --------------------------------------------------------------------------- gestures (SPEC §5)
def gesture_classification_loss(outputs: dict, labels: torch.Tensor, joint: bool = False) -> dict[str, torch.Tensor]:
    """HandClasNet loss: cross-entropy of each stream on the labels, ``L = Σ_s CE(z_s, y)``
    (``loss_<stream>`` terms), or with ``joint`` the negative log-likelihood of the fused
    probabilities, ``L = -log P(y | x)`` with ``P ∝ Π_s softmax(z_s)`` (``loss_fused``).

    Paper B trains the two EfficientNets as separate classifiers and multiplies their
    probabilities only at inference, which is the per-stream loss (the default); the joint loss
    trains the streams through the fusion. outputs: :class:`handkit.models.handclasnet.HandClasNet`'s
    dict; labels (B,) long class indices. Returns the terms and ``loss``, their sum.
    """
    if joint:
        terms = {"loss_fused": F.nll_loss(outputs["log_prob"], labels)}
    else:
        terms = {f"loss_{s}": F.cross_entropy(z.float(), labels) for s, z in outputs["logits"].items()}
    terms["loss"] = sum(terms.values())
    return terms
