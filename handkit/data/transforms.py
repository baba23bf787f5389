"""Image geometry shared by training and capture: hand crops, the mirror of a crop, the network's
input tensor, and the 2x3 affines (square crop, letterbox, zoom/shift, mirror) that detection
composes into one exact warp. NumPy and OpenCV only (the albumentations pipelines of training are
:mod:`handkit.data.augment`)."""

from __future__ import annotations

import cv2
import numpy as np

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], np.float32)


def square_crop_affine(box_xyxy: np.ndarray, out_size: int, enlarge: float) -> np.ndarray:
    """2x3 affine mapping a square of side ``enlarge * max(w, h)`` centred on the box to out_size²."""
    x0, y0, x1, y1 = (float(v) for v in box_xyxy)
    side = max(x1 - x0, y1 - y0, 1.0) * enlarge
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    s = out_size / side
    # pixel-centre convention: crop pixel c covers source [cx - side/2 + (c + 0.5)/s]
    tx = -(cx - side / 2) * s - 0.5 + 0.5 * s
    ty = -(cy - side / 2) * s - 0.5 + 0.5 * s
    return np.array([[s, 0.0, tx], [0.0, s, ty]], np.float32)


def warp_points(affine: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply a 2x3 affine to (N, 2) points."""
    return pts @ affine[:, :2].T + affine[:, 2]


def invert_affine(affine: np.ndarray) -> np.ndarray:
    """The inverse of a 2x3 affine (e.g. crop px -> image px of a :func:`crop_hand` affine); (..., 2, 3)."""
    a = np.asarray(affine, np.float64)
    m = np.linalg.inv(a[..., :2])
    return np.concatenate([m, -(m @ a[..., 2:])], axis=-1)


def letterbox_affine(width: int, height: int, size: int) -> np.ndarray:
    """2x3 affine fitting a width x height image into size² (longer side = size, centred, aspect kept).

    Pixel-centre convention (as cv2.warpAffine): the image's edges -0.5 and width - 0.5 map to the
    edges of the fitted area.
    """
    s = size / max(width, height)
    tx = (size - s * width) / 2 + 0.5 * s - 0.5
    ty = (size - s * height) / 2 + 0.5 * s - 0.5
    return np.array([[s, 0.0, tx], [0.0, s, ty]], np.float64)


def warp_rgbd(rgb: np.ndarray, depth: np.ndarray | None, affine: np.ndarray,
              size: int) -> tuple[np.ndarray, np.ndarray | None]:
    """A frame warped by ``affine`` (2, 3) image px -> input px into ``size``² with a black border:
    rgb (H, W, 3) uint8 bilinear; depth (H, W) mm nearest, as float32 (the border reads 0 =
    invalid), or None. The detector's input geometry, in training and at capture time."""
    image = cv2.warpAffine(rgb, affine, (size, size), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    if depth is not None:
        depth = cv2.warpAffine(np.asarray(depth).astype(np.float32), affine, (size, size), flags=cv2.INTER_NEAREST,
                               borderMode=cv2.BORDER_CONSTANT)
    return image, depth


def zoom_shift_affine(size: int, scale: float, shift_x: float, shift_y: float) -> np.ndarray:
    """2x3 affine of a size² image: zoom by ``scale`` about its centre, then shift by (px, px)."""
    c = (size - 1) / 2
    return np.array([[scale, 0.0, c - scale * c + shift_x], [0.0, scale, c - scale * c + shift_y]], np.float64)


def hflip_affine(size: int) -> np.ndarray:
    """2x3 affine of the horizontal mirror of a size² image: x -> size - 1 - x."""
    return np.array([[-1.0, 0.0, size - 1.0], [0.0, 1.0, 0.0]], np.float64)


def compose_affines(*affines: np.ndarray) -> np.ndarray:
    """2x3 affine applying ``affines`` in the given order (first one first)."""
    out = np.eye(3)
    for a in affines:
        out = np.vstack([a, [0.0, 0.0, 1.0]]) @ out
    return out[:2]


def warp_boxes(affine: np.ndarray, boxes_xyxy: np.ndarray) -> np.ndarray:
    """(N, 4) xyxy boxes -> the xyxy extent of their 4 warped corners, (N, 4)."""
    b = np.asarray(boxes_xyxy, np.float64).reshape(-1, 4)
    corners = b[:, [[0, 1], [2, 1], [0, 3], [2, 3]]]  # (N, 4, 2)
    warped = warp_points(affine, corners.reshape(-1, 2)).reshape(-1, 4, 2)
    return np.concatenate([warped.min(axis=1), warped.max(axis=1)], axis=1)


def crop_hand(image: np.ndarray, kp2d: np.ndarray, box_xyxy: np.ndarray, out_size: int, enlarge: float):
    """Square hand crop resized to out_size²; returns (crop uint8, kp2d in crop px, 2x3 affine)."""
    affine = square_crop_affine(box_xyxy, out_size, enlarge)
    crop = cv2.warpAffine(image, affine, (out_size, out_size), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    return crop, warp_points(affine, kp2d), affine


def mirror_crop(image: np.ndarray, kp2d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal mirror of an image and its (N, 2) px keypoints: x -> W - 1 - x."""
    kp = kp2d.copy()
    kp[:, 0] = image.shape[1] - 1 - kp[:, 0]
    return np.ascontiguousarray(image[:, ::-1]), kp


def to_tensor_image(image: np.ndarray) -> np.ndarray:
    """uint8 HxWx3 RGB -> float32 3xHxW, ImageNet-normalised."""
    x = (image.astype(np.float32) / 255.0 - IMAGENET_MEAN) / IMAGENET_STD
    return np.ascontiguousarray(x.transpose(2, 0, 1))
