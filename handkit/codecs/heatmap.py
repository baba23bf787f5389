"""Keypoint heatmap codec: Gaussian heatmaps of peak 1 (encode); soft-argmax (decode, differentiable)
and the peak with its sub-pixel Gaussian fit (:func:`decode_heatmap_peaks`, the evaluation decode).

A keypoint at input pixel ``u`` lands at heatmap pixel ``(u + 0.5) / stride - 0.5`` (pixel centres
at integer coordinates on both grids, :mod:`handkit.codecs.heatmap_grid`), so encode and decode
invert each other exactly.
"""

from __future__ import annotations

import torch

from handkit.codecs.heatmap_grid import from_heatmap_coords, to_heatmap_coords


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


def decode_heatmap_peaks(heatmaps: torch.Tensor, stride: float, floor: float = 1e-6) -> tuple[torch.Tensor, torch.Tensor]:
    """Keypoints of heatmaps by their peak: (B, J, h, w) -> ((B, J, 2) input px, (B, J) peak values).

    The argmax cell, refined per axis by the vertex of the parabola through the log of the peak and
    its two neighbours (values floored at ``floor``): exact for a Gaussian of any sigma, so the
    :func:`encode_heatmaps` target of a keypoint decodes back to it (to float rounding) wherever its
    peak cell is not on the border. The offset is 0 where the log is not concave there (a flat or
    one-sided peak) or the peak is on the border, and at most half a cell otherwise. Mapped back
    through :func:`from_heatmap_coords`. Unlike :func:`soft_argmax_2d` it does not depend on the
    maps' scale (a soft-argmax over all cells of maps peaking at 1 drifts to the map centre), so it is
    how predicted heatmaps are scored; not differentiable.
    """
    h, w = heatmaps.shape[-2:]
    hm = heatmaps.detach().float()
    peak, flat = hm.flatten(-2).max(-1)
    iy, ix = torch.div(flat, w, rounding_mode="floor"), flat % w
    logs = hm.clamp(min=floor).log()

    def offset(axis_values: torch.Tensor, i: torch.Tensor, n: int) -> torch.Tensor:
        # axis_values (..., n): the log-heatmap row (x) or column (y) through the peak
        lo, hi = (i - 1).clamp(min=0), (i + 1).clamp(max=n - 1)
        left, mid, right = (axis_values.gather(-1, k[..., None])[..., 0] for k in (lo, i, hi))
        curv = left - 2 * mid + right
        ok = (i > 0) & (i < n - 1) & (curv < 0)
        d = torch.where(ok, 0.5 * (left - right) / torch.where(ok, curv, torch.ones_like(curv)), torch.zeros_like(curv))
        return d.clamp(-0.5, 0.5)

    row = logs.gather(-2, iy[..., None, None].expand(*iy.shape, 1, w))[..., 0, :]  # (B, J, w)
    col = logs.gather(-1, ix[..., None, None].expand(*ix.shape, h, 1))[..., 0]  # (B, J, h)
    xy = torch.stack([ix.float() + offset(row, ix, w), iy.float() + offset(col, iy, h)], dim=-1)
    return from_heatmap_coords(xy, stride), peak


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
