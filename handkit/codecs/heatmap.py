"""Keypoint heatmap codec: Gaussian heatmaps of peak 1 (encode) and soft-argmax (decode).

A keypoint at input pixel ``u`` lands at heatmap pixel ``(u + 0.5) / stride - 0.5`` (pixel centres
at integer coordinates on both grids), so encode and decode invert each other exactly.
"""

from __future__ import annotations

import torch


def to_heatmap_coords(uv, stride: float):
    """(..., 2) input px -> heatmap px for an output ``stride`` times smaller (numpy or torch)."""
    return (uv + 0.5) / stride - 0.5


def from_heatmap_coords(xy, stride: float):
    """(..., 2) heatmap px -> input px; inverse of :func:`to_heatmap_coords` (numpy or torch)."""
    return (xy + 0.5) * stride - 0.5


def encode_heatmaps(
    keypoints: torch.Tensor, visible: torch.Tensor, out_hw: tuple[int, int], stride: float, sigma: float
) -> torch.Tensor:
    """Heatmap targets: keypoints (B, J, 2) input px, visible (B, J) bool -> (B, J, h, w) float32
    unnormalised Gaussians (peak 1, ``sigma`` heatmap px) at :func:`to_heatmap_coords`, zero for
    invisible or non-finite keypoints (whose coordinates may be NaN)."""
    if keypoints.ndim != 3 or keypoints.shape[-1] != 2 or visible.shape != keypoints.shape[:2]:
        raise ValueError(f"encode_heatmaps: keypoints must be (B, J, 2) and visible (B, J), got "
                         f"{tuple(keypoints.shape)} and {tuple(visible.shape)}")
    h, w = out_hw
    vis = visible.bool() & torch.isfinite(keypoints).all(-1)
    pts = to_heatmap_coords(torch.where(vis[..., None], keypoints.float(), 0.0), stride)
    gx = torch.exp(-((torch.arange(w, device=pts.device) - pts[..., :1]) ** 2) / (2 * sigma**2))
    gy = torch.exp(-((torch.arange(h, device=pts.device) - pts[..., 1:]) ** 2) / (2 * sigma**2))
    return gy[..., :, None] * gx[..., None, :] * vis[..., None, None]


def soft_argmax_2d(heatmaps: torch.Tensor, beta: float = 1.0) -> torch.Tensor:
    """Differentiable argmax: (..., h, w) -> (..., 2) expected (x, y) heatmap px under
    ``softmax(beta * heatmap)`` over all pixels."""
    h, w = heatmaps.shape[-2:]
    prob = torch.softmax(beta * heatmaps.flatten(-2), dim=-1).unflatten(-1, (h, w))
    xs = torch.arange(w, dtype=prob.dtype, device=prob.device)
    ys = torch.arange(h, dtype=prob.dtype, device=prob.device)
    return torch.stack([(prob.sum(-2) * xs).sum(-1), (prob.sum(-1) * ys).sum(-1)], dim=-1)


def decode_heatmaps(heatmaps: torch.Tensor, stride: float, beta: float) -> torch.Tensor:
    """Keypoints of heatmaps: (B, J, h, w) -> (B, J, 2) input px, the :func:`soft_argmax_2d` of
    sharpness ``beta`` mapped back through :func:`from_heatmap_coords`."""
    return from_heatmap_coords(soft_argmax_2d(heatmaps, beta), stride)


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
