"""Train-time augmentation: the albumentations pipelines (geometric + photometric) and their config.

Albumentations moves pixels, boxes and keypoints together; a horizontal flip also mirrors the
hand's anatomy, so :func:`apply_pipeline` reports it and callers swap left/right side labels and
negate x of 3D joints (the mirror through the camera's y-z plane).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import albumentations as A
import cv2
import numpy as np


@dataclasses.dataclass(frozen=True)
class AugmentConfig:
    """Train-time augmentation strengths (0 disables a transform)."""

    hflip: float = 0.0
    scale: float = 0.1
    shift: float = 0.05
    color_jitter: float = 0.8
    noise: float = 0.2
    blur: float = 0.1


def _photometric_ops(cfg: AugmentConfig) -> list[A.BasicTransform]:
    ops: list[A.BasicTransform] = []
    if cfg.color_jitter > 0:
        ops.append(A.ColorJitter(0.3, 0.3, 0.3, 0.05, p=cfg.color_jitter))
    if cfg.noise > 0:
        ops.append(A.GaussNoise(std_range=(0.02, 0.06), p=cfg.noise))
    if cfg.blur > 0:
        ops.append(A.GaussianBlur(blur_limit=(3, 5), p=cfg.blur))
    return ops


def build_photometric_pipeline(cfg: AugmentConfig) -> A.Compose:
    """Albumentations pipeline of ``cfg``'s pixel-only transforms (colour jitter, noise, blur) for
    uint8 HxWx3 images; geometry (flip, zoom, shift) is left to the caller's affine."""
    return A.Compose(_photometric_ops(cfg))


def build_pipeline(cfg: AugmentConfig | None, boxes: bool = False) -> A.Compose:
    """Albumentations pipeline for uint8 HxWx3 images with keypoints (xy px), optionally boxes.

    ``cfg=None`` gives the identity pipeline used at evaluation.
    """
    ops: list[A.BasicTransform] = []
    if cfg is not None:
        if cfg.hflip > 0:
            ops.append(A.HorizontalFlip(p=cfg.hflip))
        if cfg.scale > 0 or cfg.shift > 0:
            ops.append(
                A.Affine(
                    scale=(1 - cfg.scale, 1 + cfg.scale),
                    keep_ratio=True,  # one zoom for both axes: the crop stays a similarity of the 3D hand
                    translate_percent=(-cfg.shift, cfg.shift),
                    # a constant (black) border, as crop_hand's. Not a reflecting one: for a reflecting
                    # border albumentations (2.x) returns every keypoint once per reflected tile as well
                    # (N x tiles rows), which silently scrambled the joints (see apply_pipeline)
                    border_mode=cv2.BORDER_CONSTANT,
                    fill=0,
                    p=1.0,
                )
            )
        ops += _photometric_ops(cfg)
    return A.Compose(
        ops,
        keypoint_params=A.KeypointParams(format="xy", remove_invisible=False),
        bbox_params=A.BboxParams(format="pascal_voc", label_fields=["box_labels"], clip=True) if boxes else None,
        save_applied_params=True,
    )


def apply_pipeline(pipeline: A.Compose, image: np.ndarray, keypoints: np.ndarray, **targets: Any) -> tuple[dict, bool]:
    """Run ``pipeline``; returns (albumentations result, whether a horizontal flip was applied).

    keypoints: (N, 2) px; NaN rows are carried through as NaN.
    """
    kp = np.asarray(keypoints, np.float32).reshape(-1, 2)
    bad = ~np.isfinite(kp).all(axis=1)
    out = pipeline(image=image, keypoints=np.where(bad[:, None], 0.0, kp), **targets)
    moved = np.asarray(out["keypoints"], np.float32)
    if len(moved) != len(kp):  # e.g. reflected copies of each keypoint (a reflecting border): never reshape them
        raise ValueError(f"apply_pipeline: the pipeline returned {len(moved)} keypoints for {len(kp)}; its "
                         "transforms must map each keypoint to exactly one (no reflecting border, "
                         "remove_invisible=False)")
    out["keypoints"] = moved.reshape(len(kp), -1)[:, :2].copy()
    out["keypoints"][bad] = np.nan
    flipped = any(name == "HorizontalFlip" for name, _ in out.get("applied_transforms", []))
    return out, flipped
