"""Drawing on BGR uint8 images with cv2: boxes, side labels, hand and body skeletons, depth maps.

The ``draw_*`` functions draw in place and return the image, so calls chain (``draw_detections``
draws on a copy); ``colorize_depth``, ``depth_colorbar`` and ``detection_legend`` make new images. Keypoints are (J, 2) px arrays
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


def _fit_text_scale(lines: list[str], width: int, largest: float) -> float:
    """The largest font scale <= ``largest`` at which every line is at most ``width`` px wide."""
    widest = max(cv2.getTextSize(line, cv2.FONT_HERSHEY_SIMPLEX, 1.0, 1)[0][0] for line in lines)
    return max(0.2, min(largest, width / max(widest, 1)))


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


def depth_range(depth_mm: np.ndarray, max_mm: float | None = None) -> tuple[float, float] | None:
    """(near, far) mm of the colour scale of :func:`colorize_depth`: the nearest valid depth and the
    99th percentile (or ``max_mm``); None when no pixel has a depth (0 or non-finite = missing)."""
    d = np.asarray(depth_mm, np.float64)
    valid = d[np.isfinite(d) & (d > 0)]
    if valid.size == 0:
        return None
    return float(valid.min()), float(max_mm if max_mm is not None else np.percentile(valid, 99))


def _depth_colors(scaled: np.ndarray) -> np.ndarray:
    """Values 0 (near) .. 1 (far) -> BGR turbo colours, near = red."""
    return cv2.applyColorMap(((1 - np.clip(scaled, 0, 1)) * 255).astype(np.uint8), cv2.COLORMAP_TURBO)


def colorize_depth(depth_mm: np.ndarray, scale_mm: tuple[float, float] | None = None) -> np.ndarray:
    """Depth (mm, 0 = missing) -> BGR turbo colour map from ``scale_mm`` = (near, far) mm (default
    :func:`depth_range`), near = red, beyond far = far's colour; missing pixels black."""
    d = np.asarray(depth_mm, np.float64)
    valid = np.isfinite(d) & (d > 0)
    out = np.zeros((*d.shape, 3), np.uint8)
    scale_mm = scale_mm or depth_range(d)
    if scale_mm is None:
        return out
    near, far = scale_mm
    colored = _depth_colors((np.nan_to_num(d) - near) / max(far - near, 1e-6))
    out[valid] = colored[valid]
    return out


def depth_colorbar(height: int, width: int, scale_mm: tuple[float, float]) -> np.ndarray:
    """White (height, width) BGR strip: the :func:`colorize_depth` colours from near (top) to far
    (bottom) with their depths in mm at the top, middle and bottom, and black = "none" (no depth)."""
    near, far = scale_mm
    out = np.full((height, width, 3), 255, np.uint8)
    bar_w = max(4, width // 4)
    scale = _fit_text_scale([f"{far:.0f}", f"{near:.0f}", "  none"], width - bar_w - 6, 0.4)
    (_, text_h), base = cv2.getTextSize("0", cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    top, bottom = text_h + base + 6, height - text_h - base - 6  # room for "mm" above, "none" below

    def text(t: str, x: int, y: int) -> None:
        cv2.putText(out, t, (x, y), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 1, cv2.LINE_AA)

    if bottom - top >= 2:
        out[top:bottom, 2:2 + bar_w] = _depth_colors(np.linspace(0.0, 1.0, bottom - top)[:, None])  # (n, 1, 3)
    text("mm", 2, text_h + 2)
    text(f"{near:.0f}", bar_w + 4, top + text_h)
    text(f"{0.5 * (near + far):.0f}", bar_w + 4, (top + bottom + text_h) // 2)
    text(f"{far:.0f}", bar_w + 4, bottom)
    cv2.rectangle(out, (2, height - text_h - 2), (2 + text_h, height - 2), (0, 0, 0), -1)
    text("none", text_h + 5, height - 2)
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


def draw_dashed_box(img: np.ndarray, box, color, thickness: int = 1, dash: int = 4) -> np.ndarray:
    """Axis-aligned ``[x0, y0, x1, y1]`` px box in dashes of ``dash`` px (one polylines call)."""
    x0, y0, x1, y1 = (round(float(v)) for v in box)
    xs, ys = np.arange(x0, x1 + 1, 2 * dash), np.arange(y0, y1 + 1, 2 * dash)
    xe, ye = np.minimum(xs + dash, x1), np.minimum(ys + dash, y1)
    segments = np.concatenate([
        np.stack([np.stack([xs, np.full_like(xs, y)], 1), np.stack([xe, np.full_like(xs, y)], 1)], 1) for y in (y0, y1)
    ] + [
        np.stack([np.stack([np.full_like(ys, x), ys], 1), np.stack([np.full_like(ys, x), ye], 1)], 1) for x in (x0, x1)
    ]).astype(np.int32)
    cv2.polylines(img, segments, False, color, thickness, cv2.LINE_AA)
    return img


#: sides of :func:`draw_detections` (0 left, 1 right, -1 unknown / not predicted)
SIDE_OF_INDEX = {0: "left", 1: "right", -1: "unknown"}
#: images narrower than this are enlarged (by an integer factor) so labels and legend stay legible
FIGURE_MIN_WIDTH = 256


def detection_legend(width: int, score_thresh: float, with_truth: bool, with_points: bool = False) -> np.ndarray:
    """White BGR strip explaining :func:`draw_detections`: the side colours and L / R / ? tags, the
    solid detection boxes and their score threshold, the dashed ground truth (``with_truth``) and
    the crosses of the body-FK hand points (``with_points``)."""
    lines = [f"solid box + tag: detection, score >= {score_thresh:.2f}"]
    if with_truth:
        lines.append("dashed box: ground truth")
    if with_points:
        lines.append("cross: hand point from the body (FK)")
    lines.append("?: side unknown / not predicted")
    chips = [(SIDE_LETTERS[s], s, SIDE_COLORS[s]) for s in ("left", "right", "unknown")]
    scale = 0.95 * _fit_text_scale([*lines, "  ".join(f"{t}  {s}" for t, s, _ in chips) + "    "], width - 12, 0.45)
    (_, text_h), base = cv2.getTextSize("Ag", cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    step = text_h + base + 5
    out = np.full(((len(lines) + 1) * step + 4, width, 3), 255, np.uint8)
    x, y = 4, step
    for tag, side, color in chips:  # the tags as drawn on the boxes, then the side's name
        draw_label(out, tag, (x, y), color, scale=scale)
        x += cv2.getTextSize(tag, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)[0][0] + 6
        cv2.putText(out, side, (x, y - base), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 1, cv2.LINE_AA)
        x += cv2.getTextSize(side + "  ", cv2.FONT_HERSHEY_SIMPLEX, scale, 1)[0][0]
    for line in lines:
        y += step
        cv2.putText(out, line, (4, y - base), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 1, cv2.LINE_AA)
    return out


def draw_detections(
    rgb: np.ndarray, boxes: np.ndarray, scores: np.ndarray, sides: np.ndarray, score_thresh: float = 0.3,
    hand_points: np.ndarray | None = None, gt_boxes: np.ndarray | None = None, gt_sides: np.ndarray | None = None,
) -> np.ndarray:
    """BGR copy of an RGB image with the detections above ``score_thresh`` as solid boxes with an
    L / R / ? tag and score (sides 0 left, 1 right, -1 unknown or not predicted), the ground truth
    ``gt_boxes`` (M, 4) xyxy px as dashed boxes in the colours of ``gt_sides`` (M,), for DuHandLocNet
    its FK hand points (2, 2) px as crosses in the side colours, and a :func:`detection_legend` strip
    below. An image narrower than :data:`FIGURE_MIN_WIDTH` is enlarged by an integer factor first."""
    k = max(1, -(-FIGURE_MIN_WIDTH // rgb.shape[1]))
    img = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)
    if k > 1:
        img = cv2.resize(img, None, fx=k, fy=k, interpolation=cv2.INTER_NEAREST)
    if gt_boxes is not None:
        for box, side in zip(np.asarray(gt_boxes, np.float64) * k, gt_sides):
            draw_dashed_box(img, box, SIDE_COLORS[SIDE_OF_INDEX[int(side)]], thickness=1)
    for box, score, side in zip(np.asarray(boxes, np.float64) * k, scores, sides):
        if score >= score_thresh:
            draw_hand_instance(img, box, SIDE_OF_INDEX[int(side)], score=float(score), thickness=1)
    if hand_points is not None:
        for p, side in zip(np.asarray(hand_points, np.float64) * k, ("left", "right")):
            if np.isfinite(p).all():
                cv2.drawMarker(img, _pt(p), SIDE_COLORS[side], cv2.MARKER_CROSS, 10, 2)
    legend = detection_legend(img.shape[1], score_thresh, gt_boxes is not None, hand_points is not None)
    return np.concatenate([img, legend], axis=0)
