"""CenterNet target codec (SPEC §2): centre / corner Gaussian heatmaps, box sizes and sub-cell
offsets (encode), and 3x3 max-pool peak decoding with top-K (decode).

CenterNet's own convention (not the keypoint heatmaps'): a box point ``p`` lies at ``p / S`` output
cells, in cell ``floor(p / S)``; :func:`decode_centernet` inverts exactly that.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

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
