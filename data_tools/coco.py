"""COCO keypoint JSON export / import of a unified dataset (for CVAT, Label Studio, FiftyOne).

Export writes one image per sample and one annotation per hand: ``bbox`` [x, y, w, h] px,
``keypoints`` 21 x (x, y, v) in canonical order with COCO visibility (0 not labelled, 1 labelled
but occluded, 2 labelled and visible; handkit's state 3 "visibility unknown" exports as 2), and
the hand side either as the category (``left`` / ``right`` / ``unknown``) or as an attribute of
one ``hand`` category. What COCO has no field for travels in ``attributes`` (annotations) and
``handkit`` (images): the exact keypoint states, side source, 3D joints, intrinsics, split, so that
import restores the dataset it came from. Bodies are not exported.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from handkit.data import schema
from handkit.skeleton import HAND_BONES, HAND_JOINT_NAMES, NUM_HAND_JOINTS, SIDES

SIDE_MODES = ("category", "attribute")
#: handkit keypoint state -> COCO visibility flag.
STATE_TO_COCO = np.array([0, 1, 2, 2], np.int64)
_SAMPLE_KEYS = ("sample_id", "dataset", "split", "sequence", "frame_index", "depth_path", "depth_encoding",
                "depth_width", "depth_height", "mask_path", "K", "K_depth", "T_depth_to_color", "gesture",
                "gesture_vocab", "extra")
_INSTANCE_KEYS = ("instance_id", "hand_side", "side_source", "owner", "bbox_source", "obb", "polygon",
                  "kp2d_state", "kp3d", "kp3d_state", "kp3d_frame", "mano", "gesture", "is_difficult")


def _categories(side_mode: str) -> list[dict[str, Any]]:
    names = SIDES if side_mode == "category" else ("hand",)
    return [
        {
            "id": i + 1,
            "name": n,
            "supercategory": "hand",
            "keypoints": list(HAND_JOINT_NAMES),
            "skeleton": [[a + 1, b + 1] for a, b in HAND_BONES],
        }
        for i, n in enumerate(names)
    ]


def _plain(v: Any) -> Any:
    """Arrow / numpy values -> JSON values (fixed-shape columns stay flat lists)."""
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v


def export_coco(root: str | os.PathLike, out: str | os.PathLike, side_mode: str = "category") -> dict[str, int]:
    """Write ``out`` (COCO JSON) from the dataset at ``root``; returns counts."""
    if side_mode not in SIDE_MODES:
        raise ValueError(f"side_mode must be one of {SIDE_MODES}, got {side_mode!r}")
    ds = schema.read_dataset(root)
    samples = ds.samples.to_pylist()
    image_id = {s["sample_id"]: i + 1 for i, s in enumerate(samples)}
    images = [
        {
            "id": image_id[s["sample_id"]],
            "file_name": s["image_path"],
            "width": s["image_width"],
            "height": s["image_height"],
            "handkit": {k: _plain(s[k]) for k in _SAMPLE_KEYS},
        }
        for s in samples
    ]
    kp2d = np.nan_to_num(ds.array("instances", "kp2d"), nan=0.0)
    states = ds.array("instances", "kp2d_state").astype(np.int64)
    boxes = ds.array("instances", "bbox_xyxy").astype(np.float64)
    anns = []
    for k, inst in enumerate(ds.instances.to_pylist()):
        x0, y0, x1, y1 = boxes[k]
        vis = STATE_TO_COCO[states[k]]
        kps = np.column_stack([kp2d[k].astype(np.float64), vis]).reshape(-1)
        side = inst["hand_side"]
        anns.append(
            {
                "id": k + 1,
                "image_id": image_id[inst["sample_id"]],
                "category_id": SIDES.index(side) + 1 if side_mode == "category" else 1,
                "bbox": [x0, y0, x1 - x0, y1 - y0],
                "area": float((x1 - x0) * (y1 - y0)),
                "iscrowd": 0,
                "keypoints": kps.tolist(),
                "num_keypoints": int((vis > 0).sum()),
                "attributes": {"side": side, **{k2: _plain(inst[k2]) for k2 in _INSTANCE_KEYS}},
            }
        )
    coco = {
        "info": {"description": f"handkit export of {ds.manifest['dataset']}", "handkit_side_mode": side_mode},
        "handkit_manifest": {**ds.manifest, "image_root": str(ds.image_root)},
        "images": images,
        "annotations": anns,
        "categories": _categories(side_mode),
    }
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text(json.dumps(coco))
    tmp.replace(out)
    return {"images": len(images), "annotations": len(anns)}


def _need(d: dict, key: str, where: str) -> Any:
    if key not in d:
        raise ValueError(f"{where}: missing field {key!r}")
    return d[key]


def import_coco(path: str | os.PathLike, out: str | os.PathLike, image_root: str | None = None) -> dict[str, int]:
    """Build a unified dataset at ``out`` from COCO JSON ``path`` (a handkit export or a labelling
    tool's file in the same layout). ``image_root`` defaults to the exporting manifest's."""
    path = Path(path)
    coco = json.loads(path.read_text())
    manifest_in = coco.get("handkit_manifest", {})
    cats = {c["id"]: c["name"] for c in _need(coco, "categories", str(path))}
    samples, by_image = [], {}
    for i, img in enumerate(_need(coco, "images", str(path))):
        where = f"{path}: images[{i}]"
        hk = img.get("handkit", {})
        sid = hk.get("sample_id") or f"coco/{_need(img, 'id', where)}"
        by_image[_need(img, "id", where)] = sid
        row = {k: hk.get(k) for k in _SAMPLE_KEYS}
        row.update(sample_id=sid, dataset=hk.get("dataset") or "coco", split=hk.get("split") or "train",
                   image_path=_need(img, "file_name", where), image_width=_need(img, "width", where),
                   image_height=_need(img, "height", where))
        samples.append(row)
    instances = []
    for i, ann in enumerate(_need(coco, "annotations", str(path))):
        where = f"{path}: annotations[{i}]"
        attrs = ann.get("attributes", {})
        kps = np.asarray(_need(ann, "keypoints", where), np.float64).reshape(-1, 3)
        if kps.shape[0] != NUM_HAND_JOINTS:
            raise ValueError(f"{where}: field 'keypoints' has {kps.shape[0]} points, expected {NUM_HAND_JOINTS}")
        x, y, w, h = _need(ann, "bbox", where)
        side = attrs.get("side") or cats.get(ann.get("category_id"), "unknown")
        row = {k: attrs.get(k) for k in _INSTANCE_KEYS}
        state = attrs.get("kp2d_state")
        row.update(
            sample_id=by_image[_need(ann, "image_id", where)],
            instance_id=attrs.get("instance_id", i),
            hand_side=side if side in SIDES else "unknown",
            side_source=attrs.get("side_source") or "annotation",
            bbox_xyxy=[x, y, x + w, y + h],
            bbox_source=attrs.get("bbox_source") or "annotation",
            kp2d=kps[:, :2] if (kps[:, 2] > 0).any() else None,
            kp2d_state=state if state is not None else kps[:, 2].astype(np.uint8),
            kp3d_state=attrs.get("kp3d_state") or np.zeros(NUM_HAND_JOINTS, np.uint8),
            is_difficult=bool(attrs.get("is_difficult", False)),
        )
        instances.append(row)
    sam = schema.table_from_records("samples", samples)
    ins = schema.table_from_records("instances", instances)
    root = image_root if image_root is not None else manifest_in.get("image_root", ".")
    manifest = schema.make_manifest(manifest_in.get("dataset", "coco"), sam, image_root=str(root), imported_from=str(path))
    with schema.atomic_dataset_dir(out) as tmp:
        schema.write_tables(tmp, manifest, sam, ins)
    return {"samples": len(samples), "instances": len(instances)}
