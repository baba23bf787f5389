"""Target encoders and decoders: keypoint Gaussian heatmaps, CenterNet targets and peak decoding,
soft-argmax, the body FK hand points and handedness assignment.

Pixel convention: 0-based, pixel centres at integer coordinates. A keypoint at input pixel ``u``
lands at heatmap pixel ``(u + 0.5) / stride - 0.5``. CenterNet box targets follow CenterNet's own
convention instead (SPEC §2): a box point ``p`` lies at ``p / S`` output cells, in cell
``floor(p / S)``; :func:`decode_centernet` inverts exactly that.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from handkit.skeleton import BODY_ARM_CHAINS, hand_point_from_arm


def to_heatmap_coords(uv: np.ndarray, stride: float) -> np.ndarray:
    """(..., 2) input px -> heatmap px for an output ``stride`` times smaller."""
    return (uv + 0.5) / stride - 0.5


def gaussian_heatmaps(points: np.ndarray, valid: np.ndarray, size: tuple[int, int], sigma: float) -> np.ndarray:
    """Unnormalised Gaussians (peak 1) at ``points``.

    points: (J, 2) heatmap px (x, y); valid: (J,) bool; size: (h, w). Returns (J, h, w) float32, zero
    for invalid joints.
    """
    h, w = size
    xs = np.arange(w, dtype=np.float32)
    ys = np.arange(h, dtype=np.float32)
    pts = np.asarray(points, np.float32)
    gx = np.exp(-((xs[None, :] - pts[:, :1]) ** 2) / (2 * sigma**2))  # (J, w)
    gy = np.exp(-((ys[None, :] - pts[:, 1:2]) ** 2) / (2 * sigma**2))  # (J, h)
    maps = gy[:, :, None] * gx[:, None, :]
    maps[~np.asarray(valid, bool)] = 0.0
    return maps.astype(np.float32)


def from_heatmap_coords(xy, stride: float):
    """(..., 2) heatmap px -> input px; inverse of :func:`to_heatmap_coords` (numpy or torch)."""
    return (xy + 0.5) * stride - 0.5


# --------------------------------------------------------------------------- CenterNet (SPEC §2)
RADIUS_RULES = ("original", "corrected")


def gaussian_radius(h, w, min_overlap: float = 0.7, rule: str = "original") -> torch.Tensor:
    """Gaussian radius of a box of size ``h`` x ``w`` (output cells; floats or tensors) such that a
    box with corners displaced by the radius keeps IoU >= ``min_overlap`` (CornerNet/CenterNet).

    Three cases, each a quadratic a r^2 + b r + c in r: one corner in / one out, both in (box
    shrinks), both out (box grows). ``rule="original"`` is CenterNet's code, which takes
    ``(-b + sqrt(b^2 - 4ac)) / 2`` in all three (the larger root in the first two cases, and no
    division by a in any); ``"corrected"`` takes each case's bounding root: the smaller
    ``(-b - sqrt(b^2 - 4ac)) / (2a)`` in the first two, the positive ``(-b + sqrt(.)) / (2a)`` in
    the third. Returns the minimum of the three (float tensor, not rounded; the encoder floors it).
    """
    if rule not in RADIUS_RULES:
        raise ValueError(f"gaussian_radius rule must be one of {RADIUS_RULES}, got {rule!r}")
    h = torch.as_tensor(h, dtype=torch.float32)
    w = torch.as_tensor(w, dtype=torch.float32)
    mo = min_overlap
    b1, c1 = h + w, w * h * (1 - mo) / (1 + mo)
    sq1 = torch.sqrt(b1**2 - 4 * c1)
    b2, c2 = 2 * (h + w), (1 - mo) * w * h
    sq2 = torch.sqrt(b2**2 - 16 * c2)
    a3, b3, c3 = 4 * mo, -2 * mo * (h + w), (mo - 1) * w * h
    sq3 = torch.sqrt(b3**2 - 4 * a3 * c3)
    if rule == "original":
        r1, r2, r3 = (b1 + sq1) / 2, (b2 + sq2) / 2, (b3 + sq3) / 2
    else:
        r1, r2, r3 = (b1 - sq1) / 2, (b2 - sq2) / 8, (b3 + sq3) / (2 * a3)
    return torch.minimum(torch.minimum(r1, r2), r3)


def _splat_gaussians(
    cells: torch.Tensor, radius: torch.Tensor, channels: torch.Tensor, mask: torch.Tensor,
    num_channels: int, out_hw: tuple[int, int],
) -> torch.Tensor:
    """Max-splat one truncated Gaussian per point (CenterNet's draw_umich_gaussian, vectorised).

    cells (B, N, 2) long (x, y) output cells; radius (B, N) long; channels (B, N) long target
    channel; mask (B, N) bool. Each Gaussian has peak 1 at its cell, sigma = (2r + 1) / 6, and is
    zero outside the (2r + 1)^2 window. Returns (B, num_channels, h, w) float32.
    """
    h, w = out_hw
    bsz, n = mask.shape
    sigma = ((2 * radius + 1).float() / 6)[..., None]  # (B, N, 1)
    r = radius[..., None]
    dx = torch.arange(w, device=cells.device) - cells[..., :1]  # (B, N, w)
    dy = torch.arange(h, device=cells.device) - cells[..., 1:]  # (B, N, h)
    gx = torch.exp(-(dx.float() ** 2) / (2 * sigma**2)) * (dx.abs() <= r)
    gy = torch.exp(-(dy.float() ** 2) / (2 * sigma**2)) * (dy.abs() <= r)
    g = gy[..., :, None] * gx[..., None, :] * mask[..., None, None]  # (B, N, h, w)
    out = torch.zeros(bsz, num_channels, h * w, device=cells.device)
    index = torch.where(mask, channels, 0)[..., None].expand(bsz, n, h * w)
    return out.scatter_reduce(1, index, g.flatten(2), reduce="amax").view(bsz, num_channels, h, w)


def encode_centernet_targets(
    boxes: torch.Tensor,
    labels: torch.Tensor,
    valid: torch.Tensor,
    num_classes: int,
    out_hw: tuple[int, int],
    stride: int,
    radius_rule: str = "original",
    min_overlap: float = 0.7,
) -> dict[str, torch.Tensor]:
    """CenterNet training targets for a batch of up to M hands per image (SPEC §2).

    boxes (B, M, 4) xyxy input px; labels (B, M) long class; valid (B, M) bool. Boxes are clipped
    to the output extent; a hand counts (``mask``) when valid, finite, with positive width and
    height.
    Returns ``center`` (B, C, h, w) Gaussian heatmaps (max over hands, peak 1 at each hand's
    cell), ``corners`` (B, 4, h, w) (top-left, top-right, bottom-left, bottom-right, the hand's
    radius), ``size`` (B, M, 2) w, h in output cells, ``offset`` (B, M, 2) sub-cell center offset,
    ``index`` (B, M) long flat cell y * w + x, ``mask`` (B, M) bool, ``centers`` (B, M, 2) float
    centers in output cells. Entries of masked-out hands are 0.
    """
    if boxes.ndim != 3 or boxes.shape[-1] != 4:
        raise ValueError(f"encode_centernet_targets: boxes must be (B, M, 4), got {tuple(boxes.shape)}")
    if labels.shape != boxes.shape[:2] or valid.shape != boxes.shape[:2]:
        raise ValueError(f"encode_centernet_targets: labels {tuple(labels.shape)} and valid "
                         f"{tuple(valid.shape)} must be (B, M) = {tuple(boxes.shape[:2])}")
    h, w = out_hw
    valid = valid.bool() & torch.isfinite(boxes).all(-1)
    limits = boxes.new_tensor([w, h, w, h], dtype=torch.float32)
    b = torch.where(valid[..., None], boxes.float() / stride, 0.0)
    b = torch.minimum(b.clamp(min=0), limits)
    size = b[..., 2:] - b[..., :2]
    mask = valid & (size > 0).all(-1)
    bad = mask & ((labels < 0) | (labels >= num_classes))
    if bad.any():
        raise ValueError(f"encode_centernet_targets: labels must be in [0, {num_classes}) for valid "
                         f"hands, got {labels[bad].tolist()}")
    hi = torch.tensor([w - 1, h - 1], device=boxes.device)

    def to_cells(points: torch.Tensor) -> torch.Tensor:
        return torch.minimum(points.floor().long().clamp(min=0), hi)

    centers = (b[..., :2] + b[..., 2:]) / 2
    cells = to_cells(centers)
    radius = gaussian_radius(size[..., 1].ceil(), size[..., 0].ceil(), min_overlap, radius_rule)
    radius = radius.floor().long().clamp(min=0)
    m = mask[..., None]
    corner_points = torch.stack(
        [b[..., [0, 1]], b[..., [2, 1]], b[..., [0, 3]], b[..., [2, 3]]], dim=2
    )  # (B, M, 4, 2)
    bsz, n = mask.shape
    corner_channels = torch.arange(4, device=boxes.device).expand(bsz, n, 4)
    return {
        "center": _splat_gaussians(cells, radius, labels.long(), mask, num_classes, out_hw),
        "corners": _splat_gaussians(
            to_cells(corner_points).view(bsz, n * 4, 2), radius.repeat_interleave(4, dim=1),
            corner_channels.reshape(bsz, n * 4), mask.repeat_interleave(4, dim=1), 4, out_hw,
        ),
        "size": size * m,
        "offset": (centers - cells) * m,
        "index": (cells[..., 1] * w + cells[..., 0]) * mask,
        "mask": mask,
        "centers": centers * m,
    }


def body_heatmap_targets(
    keypoints: torch.Tensor, visible: torch.Tensor, out_hw: tuple[int, int], stride: float, sigma: float
) -> torch.Tensor:
    """SimpleBaseline body targets: keypoints (B, k, 2) input px, visible (B, k) bool ->
    (B, k, h, w) float32 Gaussians of peak 1 (``sigma`` heatmap px) at :func:`to_heatmap_coords`,
    zero for invisible keypoints (whose coordinates may be NaN)."""
    if keypoints.ndim != 3 or keypoints.shape[-1] != 2 or visible.shape != keypoints.shape[:2]:
        raise ValueError(f"body_heatmap_targets: keypoints must be (B, k, 2) and visible (B, k), got "
                         f"{tuple(keypoints.shape)} and {tuple(visible.shape)}")
    h, w = out_hw
    vis = visible.bool() & torch.isfinite(keypoints).all(-1)
    pts = to_heatmap_coords(torch.where(vis[..., None], keypoints.float(), 0.0), stride)
    gx = torch.exp(-((torch.arange(w, device=pts.device) - pts[..., :1]) ** 2) / (2 * sigma**2))
    gy = torch.exp(-((torch.arange(h, device=pts.device) - pts[..., 1:]) ** 2) / (2 * sigma**2))
    return gy[..., :, None] * gx[..., None, :] * vis[..., None, None]


def decode_centernet(
    center: torch.Tensor, size: torch.Tensor, offset: torch.Tensor, stride: int, k: int = 100,
    from_logits: bool = True,
) -> dict[str, torch.Tensor]:
    """CenterNet decoding (SPEC §2): 3x3 max-pool peaks, top-K over classes x cells, no NMS.

    center (B, C, h, w) logits (``from_logits``) or probabilities; size, offset (B, 2, h, w) in
    output cells. Box of a peak at cell (x, y): ``(x+ox-w/2, y+oy-h/2, x+ox+w/2, y+oy+h/2) * S``.
    Returns ``boxes`` (B, K, 4) input px, ``scores`` (B, K) probabilities, ``classes`` (B, K) long,
    ``centers`` (B, K, 2) input px; K = min(k, C h w). Tensor ops only (traces / exports to ONNX).
    """
    heat = torch.sigmoid(center) if from_logits else center
    bsz, c, h, w = heat.shape
    peaks = heat * (F.max_pool2d(heat, 3, stride=1, padding=1) == heat)
    scores, flat = peaks.flatten(1).topk(min(k, c * h * w), dim=1)
    classes = torch.div(flat, h * w, rounding_mode="floor")
    cell = flat - classes * (h * w)
    y = torch.div(cell, w, rounding_mode="floor")
    x = cell - y * w
    index = cell[:, None, :].expand(bsz, 2, cell.shape[1])
    wh = size.flatten(2).gather(2, index).transpose(1, 2)  # (B, K, 2)
    off = offset.flatten(2).gather(2, index).transpose(1, 2)
    centers = torch.stack([x, y], dim=-1).to(off.dtype) + off
    boxes = torch.cat([centers - wh / 2, centers + wh / 2], dim=-1) * stride
    return {"boxes": boxes, "scores": scores, "classes": classes, "centers": centers * stride}


def soft_argmax_2d(heatmaps: torch.Tensor, beta: float = 1.0) -> torch.Tensor:
    """Differentiable argmax: (..., h, w) -> (..., 2) expected (x, y) heatmap px under
    ``softmax(beta * heatmap)`` over all pixels."""
    h, w = heatmaps.shape[-2:]
    prob = torch.softmax(beta * heatmaps.flatten(-2), dim=-1).unflatten(-1, (h, w))
    xs = torch.arange(w, dtype=prob.dtype, device=prob.device)
    ys = torch.arange(h, dtype=prob.dtype, device=prob.device)
    return torch.stack([(prob.sum(-2) * xs).sum(-1), (prob.sum(-1) * ys).sum(-1)], dim=-1)


def windowed_soft_argmax(
    heatmaps: torch.Tensor, cells: torch.Tensor, channels: torch.Tensor, radius: int, beta: float = 1.0
) -> torch.Tensor:
    """Soft-argmax restricted to the (2r+1)^2 window around given cells (for L_b, SPEC §2).

    heatmaps (B, C, h, w); cells (B, M, 2) long (x, y); channels (B, M) long. Window pixels
    outside the map are excluded. Returns (B, M, 2) expected (x, y) heatmap px under
    ``softmax(beta * heatmap)`` over the window.
    """
    h, w = heatmaps.shape[-2:]
    d = torch.arange(-radius, radius + 1, device=cells.device)
    dy, dx = torch.meshgrid(d, d, indexing="ij")
    px = cells[..., :1] + dx.flatten()  # (B, M, W)
    py = cells[..., 1:] + dy.flatten()
    inside = (px >= 0) & (px < w) & (py >= 0) & (py < h)
    flat = channels[..., None] * (h * w) + py.clamp(0, h - 1) * w + px.clamp(0, w - 1)
    values = heatmaps.flatten(1).gather(1, flat.flatten(1)).view_as(flat)
    prob = torch.softmax((beta * values).masked_fill(~inside, float("-inf")), dim=-1)
    return torch.stack([(prob * px).sum(-1), (prob * py).sum(-1)], dim=-1)


def fk_hand_points(body_points: torch.Tensor, ratio: float) -> torch.Tensor:
    """Body FK hand points (SPEC §2): body_points (B, 10, 2) -> (B, 2, 2) [left, right] with
    ``P_hand = P_wrist + r (P_wrist - P_elbow)`` per side (skeleton.BODY_ARM_CHAINS)."""
    wrists = body_points[:, [BODY_ARM_CHAINS[s][0] for s in ("left", "right")]]
    elbows = body_points[:, [BODY_ARM_CHAINS[s][1] for s in ("left", "right")]]
    return hand_point_from_arm(wrists, elbows, ratio)


def assign_handedness(
    centers: torch.Tensor, class_sides: torch.Tensor, fk_points: torch.Tensor, gate_px: float
) -> torch.Tensor:
    """Handedness of detections (SPEC §2): side = argmin_s ||c - P_s|| when that distance is under
    ``gate_px``, else the class head's side.

    centers (B, K, 2) px; class_sides (B, K) long (0 left, 1 right, -1 unknown); fk_points
    (B, 2, 2) px [left, right] (non-finite = missing). Returns (B, K) long.
    """
    dist = torch.linalg.vector_norm(centers[:, :, None, :] - fk_points[:, None, :, :], dim=-1)  # (B, K, 2)
    dist = torch.nan_to_num(dist, nan=float("inf"))
    nearest_dist, nearest = dist.min(-1)
    return torch.where(nearest_dist < gate_px, nearest, class_sides.long())
