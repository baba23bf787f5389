"""Heatmap pixels <-> input pixels for an output ``stride`` times smaller than the input, pixel
centres at integer coordinates on both grids (NumPy arrays or torch tensors alike: the capture
chain uses it without torch)."""

from __future__ import annotations


def to_heatmap_coords(uv, stride: float):
    """(..., 2) input px -> heatmap px."""
    return (uv + 0.5) / stride - 0.5


def from_heatmap_coords(xy, stride: float):
    """(..., 2) heatmap px -> input px; inverse of :func:`to_heatmap_coords`."""
    return (xy + 0.5) * stride - 0.5
