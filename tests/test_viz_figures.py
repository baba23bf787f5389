"""The figures people read: the preview's depth colour bar (mm) and the detection examples with the
ground truth and a legend (handkit.viz, data_tools.preview, DetectionTask._draw_examples)."""

from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import torch

from data_tools.cli import main
from data_tools.preview import colorbar_width
from handkit import viz
from handkit.data.transforms import IMAGENET_MEAN, IMAGENET_STD
from handkit.tasks.detection import DetectionTask
from tests.test_validate import make_records, write_dataset

RIGHT, LEFT, UNKNOWN = viz.SIDE_COLORS["right"], viz.SIDE_COLORS["left"], viz.SIDE_COLORS["unknown"]


def _has(img: np.ndarray, color, tol: int = 30) -> bool:
    """Some pixel within ``tol`` of ``color`` (lines are anti-aliased)."""
    return bool((np.abs(img.reshape(-1, 3).astype(int) - color).max(axis=1) <= tol).any())


def test_colorbar_runs_from_near_to_far_in_the_depth_colours():
    scale_mm = (500.0, 1500.0)
    bar = viz.depth_colorbar(128, 40, scale_mm)
    column = bar[:, 3]  # inside the colour column
    coloured = np.flatnonzero(np.ptp(column.astype(int), axis=1) > 30)  # not the white / grey / black text
    top, bottom = column[coloured[0]], column[coloured[-1]]
    near, far = viz.colorize_depth(np.array([[500.0, 1500.0]]), scale_mm)[0]
    assert np.abs(top.astype(int) - near).max() <= 3 and np.abs(bottom.astype(int) - far).max() <= 3
    assert (bar[:, 12:] < 100).any()  # the mm labels beside the column
    depth = viz.colorize_depth(np.array([[0.0, 500.0, 4000.0]]), scale_mm)[0]
    assert (depth[0] == 0).all() and (depth[2] == far).all()  # missing -> black, beyond far -> far's colour
    assert viz.depth_range(np.array([[0.0, 700.0, 900.0]])) == (700.0, np.percentile([700.0, 900.0], 99))
    assert viz.depth_range(np.zeros((2, 2))) is None


def test_preview_depth_tile_ends_in_its_colour_bar(tmp_path: Path):
    samples, instances, bodies = make_records()
    root = write_dataset(tmp_path / "tiny", samples, instances, bodies)
    H, W = cv2.imread(str(root / samples[0]["depth_path"]), cv2.IMREAD_UNCHANGED).shape
    ramp = np.linspace(600, 1400, W)[None].repeat(H, 0).astype(np.uint16)
    for s in samples:
        cv2.imwrite(str(root / s["depth_path"]), ramp)
    out = tmp_path / "grid.png"
    assert main(["preview", str(root), "--out", str(out), "--n", "1", "--size", "64", "--depth"]) == 0
    img = cv2.imread(str(out))
    bar = img[:, 128:]
    assert bar.shape[1] == colorbar_width(64)
    expected = viz.depth_colorbar(64, colorbar_width(64), viz.depth_range(ramp))
    assert np.abs(bar.astype(int) - expected).mean() < 3  # PNG round trip of the same bar


def test_detections_figure_draws_truth_dashed_and_a_legend():
    rgb = np.full((64, 80, 3), 40, np.uint8)
    boxes = np.array([[5.0, 5.0, 30.0, 30.0], [40.0, 10.0, 70.0, 50.0]])
    out = viz.draw_detections(rgb, boxes, np.array([0.9, 0.1]), np.array([1, -1]), score_thresh=0.3,
                              gt_boxes=np.array([[42.0, 12.0, 72.0, 52.0]]), gt_sides=np.array([0]))
    k = -(-viz.FIGURE_MIN_WIDTH // 80)  # small inputs are enlarged for legibility
    assert out.shape[1] == 80 * k and out.shape[0] > 64 * k
    image, legend = out[: 64 * k], out[64 * k:]
    assert _has(image, RIGHT)  # the detection above the threshold
    assert not _has(image, UNKNOWN)  # the one below it is not drawn
    edge = image[12 * k, 42 * k: 72 * k]  # the top edge of the left-hand truth box: dashed
    on = (np.abs(edge.astype(int) - LEFT).max(axis=1) < 60)
    assert 0.3 < on.mean() < 0.8
    assert (legend == 255).mean() > 0.5 and all(_has(legend, c) for c in (LEFT, RIGHT, UNKNOWN))
    without = viz.draw_detections(rgb, boxes, np.array([0.9, 0.1]), np.array([1, -1]))
    assert without.shape[0] < out.shape[0]  # no truth: no "dashed box" line


def test_task_examples_draw_the_valid_truth_only():
    rgb = np.full((2, 256, 256, 3), 0.3, np.float32)
    images = torch.from_numpy(((rgb - IMAGENET_MEAN) / IMAGENET_STD).transpose(0, 3, 1, 2).astype(np.float32))
    dets = {"boxes": np.zeros((2, 1, 4)), "scores": np.zeros((2, 1)), "sides": np.full((2, 1), -1)}
    gt = np.array([[[20, 20, 100, 100], [150, 150, 200, 200]]] * 2, np.float64)
    sides = np.array([[1, 0], [1, 0]])
    valid = np.array([[True, False], [False, False]])
    task = SimpleNamespace(metric_args={"figure_score": 0.5}, _examples=[])
    DetectionTask._draw_examples(task, images, dets, gt, sides, valid)
    first, second = (img[:256] for img in task._examples)
    assert _has(first, RIGHT) and not _has(first, LEFT)  # the padded / invalid box is not drawn
    assert not _has(second, RIGHT) and not _has(second, LEFT)
