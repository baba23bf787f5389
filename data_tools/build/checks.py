"""Checks on a dataset about to be written: the candidate samples / instances / bodies tables (and
manifest) of a 3MHand or DualHands build, before :func:`handkit.data.schema.write_tables`.

:func:`run_checks` returns a :class:`Finding` per problem, each naming the check
(:data:`CHECKS`) and the frame (``sample_id``; the instance too where one hand is at fault), and
:func:`raise_if_failed` turns the errors into one :class:`ChecksFailed`. Which checks run:

=================== ========== ================================================================
check               kinds      a finding when
=================== ========== ================================================================
sample_unique       both       a sample_id occurs twice
instance_sample     both       a hand's sample_id is not in the samples table
split_unique        both       a sample_id occurs in two splits
image_split         both       one image_path occurs in two splits
subject_split       both       a subject has frames in two splits (unless ``allow_subject_overlap``)
manifest_splits     both       the manifest's ``splits`` counts differ from the samples table
box_inside          both       a box is not finite, empty, or leaves the image (beyond ``box_tolerance_px``)
box_size            both       a box covers less than ``min_box_area_fraction`` or more than
                               ``max_box_area_fraction`` of the image area
review_pending      both       (warning) a hand still has review_state ``proposed``
side_known          dualhands  a hand's side is not left / right
hands_per_person    dualhands  a person (owner, else body_id, else the frame) has two left or two right hands
side_geometry       both       a hand linked to a body (body_id) with both wrists annotated lies nearer
                               the other side's wrist than its own side's
gesture_label       3mhand     a hand has no gesture, per hand or on its frame
gesture_class       both       a gesture is outside the class set (when ``classes`` is given)
depth_at_hand       3mhand     the hand's median depth in its box (the nearest surface's, as the gesture
                               crop gates it) lies outside ``working_range_mm``, or
                               no pixel in the box has depth (needs ``image_root``; frames whose depth is
                               not registered to colour are skipped)
=================== ========== ================================================================

Subjects are ``samples.extra["subject"]``, else ``samples.sequence``
(:func:`data_tools.build.sheet.sample_meta`). Side geometry uses the body keypoint indices of
:data:`handkit.skeleton.BODY_ARM_CHAINS` (wrists of the ``handkit_upper10`` format) and the
distance from each wrist to the box (0 inside it; ties broken by the distance to the box centre).
"""

from __future__ import annotations

import dataclasses
import json
from collections import Counter, defaultdict
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from data_tools.build.sheet import resolve_classes, sample_meta
from handkit.checks import check_number
from handkit.data.depth import load_depth_mm
from handkit.data.gesture_crop import hand_median_depth
from handkit.data.schema import column_array, path_under
from handkit.hand.gestures import ClassSet
from handkit.skeleton import BODY_ARM_CHAINS, BODY_FORMAT, SIDE_SWAP

#: Depth gate (mm) behind the box's nearest surface over which the hand's median depth is taken.
HAND_GATE_MM = 200.0
KINDS = ("3mhand", "dualhands")
CHECKS = (
    "sample_unique", "instance_sample", "split_unique", "image_split", "subject_split", "manifest_splits",
    "box_inside", "box_size", "review_pending", "side_known", "hands_per_person", "side_geometry",
    "gesture_label", "gesture_class", "depth_at_hand",
)
#: Findings that are warnings (the rest are errors).
WARNING_CHECKS = frozenset({"review_pending"})


@dataclasses.dataclass(frozen=True)
class Finding:
    """One failed check: ``check`` (:data:`CHECKS`), the frame (``sample_id``, None for a
    table-level finding), the hand (``instance_id``) when one is at fault, and the message (which
    names the frame itself)."""

    check: str
    sample_id: str | None
    message: str
    instance_id: int | None = None
    severity: str = "error"

    def __str__(self) -> str:
        return f"[{self.check}] {self.message}"


class ChecksFailed(ValueError):
    """The candidate dataset failed checks; ``findings`` holds them all, the message the first ones."""

    SHOWN = 20

    def __init__(self, findings: Sequence[Finding], what: str = "the dataset"):
        self.findings = list(findings)
        counts = Counter(f.check for f in self.findings)
        head = f"{what}: {len(self.findings)} check finding(s) (" + ", ".join(f"{c} {n}" for c, n in counts.items()) + ")"
        lines = [str(f) for f in self.findings[: self.SHOWN]]
        if len(self.findings) > self.SHOWN:
            lines.append(f"... and {len(self.findings) - self.SHOWN} more")
        super().__init__(head + ":\n  " + "\n  ".join(lines))


@dataclasses.dataclass(frozen=True)
class CheckSettings:
    """Thresholds of the checks (validated on construction; ValueError naming the setting)."""

    min_box_area_fraction: float = 0.0005
    max_box_area_fraction: float = 0.25
    box_tolerance_px: float = 1.0
    working_range_mm: tuple[float, float] = (200.0, 2000.0)

    def __post_init__(self):
        lo = check_number("min_box_area_fraction", self.min_box_area_fraction, 0.0, 1.0)
        hi = check_number("max_box_area_fraction", self.max_box_area_fraction, 0.0, 1.0, lo_open=True)
        if lo >= hi:
            raise ValueError(f"min_box_area_fraction {lo} must be below max_box_area_fraction {hi}")
        check_number("box_tolerance_px", self.box_tolerance_px, 0.0, 1e4)
        near, far = (check_number("working_range_mm", v, 0.0, 65535.0) for v in self.working_range_mm)
        if near >= far:
            raise ValueError(f"working_range_mm must be (near, far) with near < far, got {self.working_range_mm!r}")


def raise_if_failed(findings: Iterable[Finding], what: str = "the dataset") -> None:
    """Raise :class:`ChecksFailed` with every error finding (warnings alone pass)."""
    errors = [f for f in findings if f.severity == "error"]
    if errors:
        raise ChecksFailed(errors, what)


def _col(tab: pa.Table | None, name: str, n: int) -> list[Any]:
    if tab is None or name not in tab.column_names:
        return [None] * n
    return tab.column(name).to_pylist()


def _box_distance(p: np.ndarray, box: np.ndarray) -> tuple[float, float]:
    """(distance from p to the box, 0 inside; distance to its centre)."""
    dx = max(box[0] - p[0], 0.0, p[0] - box[2])
    dy = max(box[1] - p[1], 0.0, p[1] - box[3])
    c = np.array([(box[0] + box[2]) / 2, (box[1] + box[3]) / 2])
    return float(np.hypot(dx, dy)), float(np.linalg.norm(p - c))


def _registered(K: np.ndarray | None, Kd: np.ndarray | None, T: np.ndarray | None) -> bool:
    if T is not None and np.isfinite(T).all() and not np.allclose(T, np.eye(4)):
        return False
    return Kd is None or K is None or not np.isfinite(Kd).all() or np.allclose(K, Kd)


def run_checks(
    samples: pa.Table,
    instances: pa.Table,
    bodies: pa.Table | None = None,
    manifest: dict[str, Any] | None = None,
    *,
    kind: str,
    image_root: str | Path | None = None,
    classes: str | ClassSet | Iterable[str] | None = None,
    allow_subject_overlap: bool = False,
    settings: CheckSettings | None = None,
) -> list[Finding]:
    """Every finding of the checks in the module table on the candidate tables.

    ``kind``: 3mhand / dualhands; ``image_root``: the folder ``depth_path`` is relative to (None:
    ``depth_at_hand`` is skipped); ``classes``: the gesture class set (a name, a ClassSet or labels);
    ``allow_subject_overlap``: a subject may have frames in several splits (DualHands' 1:1 frame split).
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    cfg = settings or CheckSettings()
    labels = resolve_classes(classes)
    out: list[Finding] = []

    def add(check: str, sid: str | None, msg: str, inst: int | None = None) -> None:
        out.append(Finding(check, sid, msg, inst, "warning" if check in WARNING_CHECKS else "error"))

    n = samples.num_rows
    sids = samples.column("sample_id").to_pylist()
    splits = samples.column("split").to_pylist()
    paths = _col(samples, "image_path", n)
    widths, heights = _col(samples, "image_width", n), _col(samples, "image_height", n)
    s_gesture = _col(samples, "gesture", n)
    meta = sample_meta(samples)

    # --- samples and splits
    first_row: dict[str, int] = {}
    for i, sid in enumerate(sids):
        if sid in first_row:
            j = first_row[sid]
            if splits[j] != splits[i]:
                add("split_unique", sid, f"{sid}: in two splits ({splits[j]!r} at row {j}, {splits[i]!r} at row {i})")
            else:
                add("sample_unique", sid, f"{sid}: sample_id occurs twice (rows {j} and {i})")
        else:
            first_row[sid] = i
    image_splits: dict[str, dict[str, str]] = defaultdict(dict)
    for sid, split, path in zip(sids, splits, paths, strict=True):
        if path is None:
            continue
        seen = image_splits[path]
        if split not in seen and seen:
            other_split, other_sid = next(iter(seen.items()))
            add("image_split", sid, f"{sid}: image {path} is also in split {other_split!r} (as {other_sid}); "
                f"this frame is in {split!r}")
        seen.setdefault(split, sid)
    if not allow_subject_overlap:
        by_subject: dict[str, dict[str, list[str]]] = defaultdict(lambda: defaultdict(list))
        for m, sid, split in zip(meta, sids, splits, strict=True):
            if m["subject"] is not None:
                by_subject[m["subject"]][split].append(sid)
        for subject, per_split in sorted(by_subject.items()):
            if len(per_split) > 1:
                names = sorted(per_split, key=lambda s: (-len(per_split[s]), s))
                for split in names[1:]:
                    add("subject_split", per_split[split][0],
                        f"{per_split[split][0]}: subject {subject!r} has frames in {', '.join(repr(s) for s in names)} "
                        f"({', '.join(f'{s} {len(per_split[s])}' for s in names)}); split by subject, or pass "
                        "allow_subject_overlap")
    if manifest is not None and "splits" in manifest:
        counts = Counter(splits)
        declared = {str(k): v for k, v in dict(manifest["splits"]).items()}
        if declared != dict(counts):
            add("manifest_splits", None, f"manifest splits {declared} differ from the samples table {dict(counts)}")

    # --- hands
    m = instances.num_rows
    i_sids = instances.column("sample_id").to_pylist()
    i_ids = _col(instances, "instance_id", m)
    sides = _col(instances, "hand_side", m)
    owners = _col(instances, "owner", m)
    body_ids = _col(instances, "body_id", m)
    i_gesture = _col(instances, "gesture", m)
    review = _col(instances, "review_state", m)
    boxes = column_array(instances, "instances", "bbox_xyxy").astype(np.float64) if m else np.zeros((0, 4))
    row_of = {sid: i for i, sid in reversed(list(enumerate(sids)))}
    tol = cfg.box_tolerance_px
    per_person: dict[tuple[str, str], Counter] = defaultdict(Counter)
    for k in range(m):
        sid, iid = i_sids[k], i_ids[k]
        where = f"{sid} instance {iid}"
        r = row_of.get(sid)
        if r is None:
            add("instance_sample", sid, f"{where}: sample_id not in the samples table", iid)
            continue
        box = boxes[k]
        w, h = widths[r], heights[r]
        if not np.isfinite(box).all() or box[2] <= box[0] or box[3] <= box[1]:
            add("box_inside", sid, f"{where}: box {box.round(1).tolist()} is not a finite box with x0 < x1, y0 < y1", iid)
        else:
            if w and h and (box[0] < -tol or box[1] < -tol or box[2] > w + tol or box[3] > h + tol):
                add("box_inside", sid, f"{where}: box {box.round(1).tolist()} leaves the {w}x{h} image "
                    f"(tolerance {tol:g} px)", iid)
            if w and h:
                frac = (box[2] - box[0]) * (box[3] - box[1]) / (w * h)
                if not cfg.min_box_area_fraction <= frac <= cfg.max_box_area_fraction:
                    add("box_size", sid, f"{where}: box covers {100 * frac:.3g} % of the image (plausible: "
                        f"{100 * cfg.min_box_area_fraction:g}-{100 * cfg.max_box_area_fraction:g} %)", iid)
        if review[k] == "proposed":
            add("review_pending", sid, f"{where}: review_state 'proposed' (a model's proposal nobody reviewed)", iid)
        if kind == "dualhands":
            if sides[k] not in ("left", "right"):
                add("side_known", sid, f"{where}: hand_side {sides[k]!r}; DualHands hands are left or right", iid)
            else:
                person = owners[k] if owners[k] is not None else (
                    f"body {body_ids[k]}" if body_ids[k] is not None else "the frame")
                per_person[(sid, str(person))][sides[k]] += 1
        gesture = i_gesture[k] if i_gesture[k] is not None else s_gesture[r]
        if kind == "3mhand" and gesture is None:
            add("gesture_label", sid, f"{where}: no gesture label (instances.gesture and samples.gesture are null)", iid)
        if labels is not None and gesture is not None and gesture not in labels:
            add("gesture_class", sid, f"{where}: gesture {gesture!r} is not in the class set", iid)
    for (sid, person), counts in per_person.items():
        for side in ("left", "right"):
            if counts[side] > 1:
                add("hands_per_person", sid, f"{sid}: {person} has {counts[side]} {side} hands (at most one each)")
    if kind == "3mhand" and labels is not None:
        hands_of = Counter(i_sids)
        for sid, g in zip(sids, s_gesture, strict=True):
            if g is not None and g not in labels and not hands_of[sid]:
                add("gesture_class", sid, f"{sid}: gesture {g!r} is not in the class set")

    # --- side against the body's wrists
    if bodies is not None and bodies.num_rows and m:
        kp = bodies.column("kp2d").to_pylist()
        st = bodies.column("kp2d_state").to_pylist()
        fmts = bodies.column("format").to_pylist()
        body_rows = dict(zip(bodies.column("body_id").to_pylist(), range(bodies.num_rows), strict=True))
        b_sids = bodies.column("sample_id").to_pylist()
        for k in range(m):
            b = body_rows.get(body_ids[k])
            if b is None or sides[k] not in ("left", "right") or fmts[b] != BODY_FORMAT:
                continue
            if b_sids[b] != i_sids[k]:
                add("side_geometry", i_sids[k], f"{i_sids[k]} instance {i_ids[k]}: body_id {body_ids[k]} belongs to "
                    f"another frame ({b_sids[b]})", i_ids[k])
                continue
            pts, state = np.asarray(kp[b], np.float64).reshape(-1, 2), np.asarray(st[b])
            own, other = BODY_ARM_CHAINS[sides[k]][0], BODY_ARM_CHAINS[SIDE_SWAP[sides[k]]][0]
            if max(own, other) >= len(pts) or state[own] == 0 or state[other] == 0 or not np.isfinite(boxes[k]).all():
                continue
            d_own, d_other = _box_distance(pts[own], boxes[k]), _box_distance(pts[other], boxes[k])
            if d_own > d_other:
                add("side_geometry", i_sids[k], f"{i_sids[k]} instance {i_ids[k]}: a {sides[k]} hand, but the body's "
                    f"{SIDE_SWAP[sides[k]]} wrist is nearer the box ({d_other[0]:.1f} px vs {d_own[0]:.1f} px)", i_ids[k])

    # --- depth at the hand
    if kind == "3mhand" and image_root is not None and m:
        _depth_checks(samples, instances, boxes, row_of, Path(image_root), cfg, add)
    order = {c: i for i, c in enumerate(CHECKS)}
    out.sort(key=lambda f: order[f.check])
    return out


def _depth_checks(samples: pa.Table, instances: pa.Table, boxes: np.ndarray, row_of: dict[str, int], root: Path,
                  cfg: CheckSettings, add) -> None:
    n = samples.num_rows
    dpaths, encs = _col(samples, "depth_path", n), _col(samples, "depth_encoding", n)
    K = column_array(samples, "samples", "K")
    Kd = column_array(samples, "samples", "K_depth")
    T = column_array(samples, "samples", "T_depth_to_color")
    lo, hi = cfg.working_range_mm
    i_sids, i_ids = instances.column("sample_id").to_pylist(), instances.column("instance_id").to_pylist()
    hands: dict[int, list[int]] = defaultdict(list)
    for k, sid in enumerate(i_sids):
        if sid in row_of:
            hands[row_of[sid]].append(k)
    for r, ks in sorted(hands.items()):
        sid = samples.column("sample_id")[r].as_py()
        if dpaths[r] is None:
            continue
        if encs[r] not in (None, "uint16_mm") or not _registered(K[r], Kd[r], T[r]):
            continue  # boxes are colour px; only registered mm depth is looked up
        try:
            path = path_under(root, dpaths[r], f"{sid}: depth_path")
        except ValueError as e:
            add("depth_at_hand", sid, str(e))
            continue
        depth = load_depth_mm(path, "uint16_mm")
        if depth is None:
            add("depth_at_hand", sid, f"{sid}: cannot read depth {path}")
            continue
        h, w = depth.shape[:2]
        for k in ks:
            x0, y0, x1, y1 = boxes[k]
            if not np.isfinite(boxes[k]).all():
                continue
            # the pixels whose centres (integer coordinates) lie in the box
            xa, ya = max(int(np.ceil(x0)), 0), max(int(np.ceil(y0)), 0)
            xb, yb = min(int(np.floor(x1)) + 1, w), min(int(np.floor(y1)) + 1, h)
            patch = depth[ya:yb, xa:xb]
            valid = patch[patch > 0]
            where = f"{sid} instance {i_ids[k]}"
            if valid.size == 0:
                add("depth_at_hand", sid, f"{where}: no valid depth inside the box ({dpaths[r]})", i_ids[k])
                continue
            med = hand_median_depth(valid.astype(np.float64), HAND_GATE_MM)
            if not lo <= med <= hi:
                add("depth_at_hand", sid, f"{where}: the hand's median depth {med:.0f} mm outside the working range "
                    f"{lo:g}-{hi:g} mm ({dpaths[r]})", i_ids[k])


def findings_json(findings: Iterable[Finding]) -> str:
    """The findings as a JSON list (for a build's log or errors file)."""
    return json.dumps([dataclasses.asdict(f) for f in findings], indent=1)
