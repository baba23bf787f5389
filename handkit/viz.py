"""Drawing on BGR uint8 images with cv2: boxes, side labels, hand and body skeletons, depth maps.

Every function draws in place and returns the image, so calls chain. Keypoints are (J, 2) px arrays
in the image's own coordinates; joints with state 0 (or non-finite values) are left out, as are
bones touching them. Colours are BGR tuples.
"""

from __future__ import annotations

import cv2
import numpy as np

from handkit.skeleton import BODY_BONES, FINGER_BASES, FINGER_NAMES, FINGER_TIPS, HAND_BONES, NUM_HAND_JOINTS

#: One colour per finger (thumb .. little), BGR; the wrist and palm bones take the finger's colour.
FINGER_COLORS: dict[str, tuple[int, int, int]] = {
    "thumb": (60, 60, 230),
    "index": (40, 200, 240),
    "middle": (80, 200, 60),
    "ring": (230, 160, 40),
    "little": (200, 60, 200),
}
WRIST_COLOR = (255, 255, 255)
SIDE_COLORS: dict[str, tuple[int, int, int]] = {
    "left": (255, 140, 0),
    "right": (0, 90, 255),
    "unknown": (160, 160, 160),
}
SIDE_LETTERS: dict[str, str] = {"left": "L", "right": "R", "unknown": "?"}
BODY_COLOR = (0, 220, 220)


#: Finger of each hand joint, base to tip (None for the wrist).
JOINT_FINGER: tuple[str | None, ...] = tuple(
    next((f for f, b, t in zip(FINGER_NAMES, FINGER_BASES, FINGER_TIPS) if b <= j <= t), None)
    for j in range(NUM_HAND_JOINTS)
)


def joint_color(j: int) -> tuple[int, int, int]:
    finger = JOINT_FINGER[j]
    return WRIST_COLOR if finger is None else FINGER_COLORS[finger]


def _annotated(kp: np.ndarray, state: np.ndarray | None) -> np.ndarray:
    ok = np.isfinite(kp).all(axis=-1)
    if state is not None:
        ok &= np.asarray(state) > 0
    return ok


def _pt(p: np.ndarray) -> tuple[int, int]:
    return round(float(p[0])), round(float(p[1]))


def draw_box(img: np.ndarray, box, color=(0, 255, 0), thickness: int = 2) -> np.ndarray:
    """Axis-aligned ``[x0, y0, x1, y1]`` px box."""
    x0, y0, x1, y1 = (float(v) for v in box)
    cv2.rectangle(img, _pt((x0, y0)), _pt((x1, y1)), color, thickness, cv2.LINE_AA)
    return img


def draw_label(
    img: np.ndarray, text: str, org, color=(0, 255, 0), scale: float = 0.4, text_color=(0, 0, 0)
) -> np.ndarray:
    """Text on a filled ``color`` background whose bottom-left corner is ``org`` (kept inside the image)."""
    (w, h), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    x = int(np.clip(org[0], 0, max(img.shape[1] - w - 2, 0)))
    y = int(np.clip(org[1], h + base + 1, img.shape[0] - 1))
    cv2.rectangle(img, (x, y - h - base - 1), (x + w + 2, y), color, -1)
    cv2.putText(img, text, (x + 1, y - base), cv2.FONT_HERSHEY_SIMPLEX, scale, text_color, 1, cv2.LINE_AA)
    return img


def draw_hand(
    img: np.ndarray, kp2d, state=None, *, thickness: int = 2, radius: int = 2, color=None
) -> np.ndarray:
    """21-joint hand skeleton, each finger in its colour (or all in ``color``); annotated joints only."""
    kp = np.asarray(kp2d, np.float64).reshape(NUM_HAND_JOINTS, 2)
    ok = _annotated(kp, state)
    for p, c in HAND_BONES:
        if ok[p] and ok[c]:
            cv2.line(img, _pt(kp[p]), _pt(kp[c]), color or joint_color(c), thickness, cv2.LINE_AA)
    for j in np.flatnonzero(ok):
        cv2.circle(img, _pt(kp[j]), radius, color or joint_color(j), -1, cv2.LINE_AA)
    return img


def draw_body(
    img: np.ndarray, kp2d, state=None, *, color=BODY_COLOR, thickness: int = 2, radius: int = 3
) -> np.ndarray:
    """Upper-body skeleton (skeleton.BODY_BONES); other keypoint sets get their points only."""
    kp = np.asarray(kp2d, np.float64).reshape(-1, 2)
    ok = _annotated(kp, state)
    bones = BODY_BONES if len(kp) > max(max(b) for b in BODY_BONES) else ()
    for a, b in bones:
        if ok[a] and ok[b]:
            cv2.line(img, _pt(kp[a]), _pt(kp[b]), color, thickness, cv2.LINE_AA)
    for j in np.flatnonzero(ok):
        cv2.circle(img, _pt(kp[j]), radius, color, -1, cv2.LINE_AA)
    return img


def draw_hand_instance(
    img: np.ndarray, box, side: str, kp2d=None, state=None, *, score: float | None = None, thickness: int = 2
) -> np.ndarray:
    """Box in the side's colour, an L / R / ? label (with score if given) and the hand skeleton."""
    color = SIDE_COLORS.get(side, SIDE_COLORS["unknown"])
    draw_box(img, box, color, thickness)
    label = SIDE_LETTERS.get(side, "?") + ("" if score is None else f" {score:.2f}")
    draw_label(img, label, (box[0], box[1] - 1), color)
    if kp2d is not None:
        draw_hand(img, kp2d, state, thickness=max(1, thickness - 1))
    return img


def colorize_depth(depth_mm: np.ndarray, max_mm: float | None = None) -> np.ndarray:
    """Depth (mm, 0 = missing) -> BGR turbo colour map, near = red; missing pixels black."""
    d = np.asarray(depth_mm, np.float64)
    valid = np.isfinite(d) & (d > 0)
    out = np.zeros((*d.shape, 3), np.uint8)
    if not valid.any():
        return out
    lo = float(d[valid].min())
    hi = float(max_mm if max_mm is not None else np.percentile(d[valid], 99))
    scaled = np.clip((d - lo) / max(hi - lo, 1e-6), 0, 1)
    colored = cv2.applyColorMap(((1 - scaled) * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
    out[valid] = colored[valid]
    return out


def letterbox(img: np.ndarray, width: int, height: int, fill=(0, 0, 0)) -> tuple[np.ndarray, float, np.ndarray]:
    """Fit ``img`` into width x height keeping aspect: (canvas, scale, offset) with p' = p * scale + offset."""
    h, w = img.shape[:2]
    scale = min(width / w, height / h)
    nw, nh = max(1, round(w * scale)), max(1, round(h * scale))
    resized = cv2.resize(img, (nw, nh), interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    if resized.ndim == 2:
        resized = cv2.cvtColor(resized, cv2.COLOR_GRAY2BGR)
    canvas = np.full((height, width, 3), fill, np.uint8)
    ox, oy = (width - nw) // 2, (height - nh) // 2
    canvas[oy : oy + nh, ox : ox + nw] = resized
    return canvas, scale, np.array([ox, oy], np.float64)


def grid(tiles: list[np.ndarray], cols: int, fill=(0, 0, 0)) -> np.ndarray:
    """Equal-size tiles, row-major, into one image of ceil(len / cols) rows."""
    h, w = tiles[0].shape[:2]
    rows = -(-len(tiles) // cols)
    out = np.full((rows * h, cols * w, 3), fill, np.uint8)
    for i, tile in enumerate(tiles):
        r, c = divmod(i, cols)
        out[r * h : (r + 1) * h, c * w : (c + 1) * w] = tile
    return out


def draw_detections(
    rgb: np.ndarray, boxes: np.ndarray, scores: np.ndarray, sides: np.ndarray, score_thresh: float = 0.3,
    hand_points: np.ndarray | None = None,
) -> np.ndarray:
    """BGR copy of an RGB image with the detections above ``score_thresh``: box and L / R / ? label with
    score (sides 0 left, 1 right, -1 unknown) and, for DuHandLocNet, its FK hand points (2, 2) px as
    crosses in the side colours."""
    img = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)
    names = {0: "left", 1: "right", -1: "unknown"}
    for box, score, side in zip(boxes, scores, sides):
        if score >= score_thresh:
            draw_hand_instance(img, box, names[int(side)], score=float(score), thickness=1)
    if hand_points is not None:
        for p, side in zip(hand_points, ("left", "right")):
            if np.isfinite(p).all():
                cv2.drawMarker(img, _pt(p), SIDE_COLORS[side], cv2.MARKER_CROSS, 10, 2)
    return img
