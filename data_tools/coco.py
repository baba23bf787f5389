"""COCO keypoint JSON export / import of a unified dataset (for CVAT, Label Studio, FiftyOne).

Export writes one image per sample and one annotation per hand: ``bbox`` [x, y, w, h] px,
``keypoints`` 21 x (x, y, v) in canonical order with COCO visibility (0 not labelled, 1 labelled
but occluded, 2 labelled and visible; handkit's state 3 "visibility unknown" exports as 2), and
the hand side either as the category (``left`` / ``right`` / ``unknown``) or as an attribute of
one ``hand`` category. What COCO has no field for travels in ``attributes`` (annotations) and
``handkit`` (images): the exact keypoint states, side source, 3D joints, intrinsics, split,
proposal source / score / review state, so that import restores the dataset it came from. Bodies
(and ``body_id``) are not exported. On import an edit made in a labelling tool wins over those
copies: the category over ``attributes.side`` (sides as categories), a changed visibility flag over
``attributes.kp2d_state`` (:func:`parse_coco`). Import reads the images from ``image_root`` (a relative
one from the current working directory) and refuses a file whose image paths are not files there.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Collection
from pathlib import Path
from typing import Any

import numpy as np

from data_tools.convert.base import json_kind, read_utf8_text
from handkit.data import schema
from handkit.outputs import atomic_output_file
from handkit.skeleton import HAND_BONES, HAND_JOINT_NAMES, NUM_HAND_JOINTS, SIDES

SIDE_MODES = ("category", "attribute")
#: handkit keypoint state -> COCO visibility flag.
STATE_TO_COCO = np.array([0, 1, 2, 2], np.int64)
_SAMPLE_KEYS = ("sample_id", "dataset", "split", "sequence", "frame_index", "depth_path", "depth_encoding",
                "depth_width", "depth_height", "mask_path", "K", "K_depth", "T_depth_to_color", "gesture",
                "gesture_vocab", "extra")
_INSTANCE_KEYS = ("instance_id", "hand_side", "side_source", "owner", "bbox_source", "obb", "polygon",
                  "kp2d_state", "kp3d", "kp3d_state", "kp3d_frame", "mano", "gesture", "is_difficult",
                  "score", "proposal_source", "track_id", "review_state")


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


def export_coco(root: str | os.PathLike, out: str | os.PathLike, side_mode: str = "category",
                force: bool = False, sample_ids: Collection[str] | None = None,
                tool: str = "handkit-data export-coco") -> dict[str, int]:
    """Write ``out`` (COCO JSON) from the dataset at ``root`` (only the samples ``sample_ids``, in
    dataset order, when given); returns counts. ``out`` may overwrite only a file a handkit tool
    wrote (``force``: any file) and never lies inside the dataset or its images."""
    if side_mode not in SIDE_MODES:
        raise ValueError(f"side_mode must be one of {SIDE_MODES}, got {side_mode!r}")
    ds = schema.read_dataset(root)
    samples = ds.samples.to_pylist()
    if sample_ids is not None:
        samples = [s for s in samples if s["sample_id"] in sample_ids]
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
        if inst["sample_id"] not in image_id:
            continue
        x0, y0, x1, y1 = boxes[k]
        vis = STATE_TO_COCO[states[k]]
        kps = np.column_stack([kp2d[k].astype(np.float64), vis]).reshape(-1)
        side = inst["hand_side"]
        anns.append(
            {
                "id": len(anns) + 1,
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
    with atomic_output_file(out, tool, inputs=[root, ds.image_root], force=force) as tmp:
        tmp.write_text(json.dumps(coco), encoding="utf-8")
    return {"images": len(images), "annotations": len(anns)}


def json_field(d: dict, key: str, where: str) -> Any:
    if key not in d:
        raise ValueError(f"{where}: missing field {key!r}")
    return d[key]


def read_json(path: Path) -> Any:
    """The parsed UTF-8 JSON file ``path`` (a leading BOM is allowed); ValueError naming the file otherwise."""
    text = read_utf8_text(path, "the COCO file", hint="; COCO files are UTF-8 JSON")
    try:
        return json.loads(text)
    except ValueError as e:  # JSONDecodeError, or an integer literal past Python's digit limit
        raise ValueError(f"{path}: invalid JSON ({e})") from e
    except RecursionError as e:
        raise ValueError(f"{path}: invalid JSON (nested too deeply)") from e


# A malformed file is a ValueError (the CLI reports those as errors), also for a value of the wrong type.
def json_object(v: Any, where: str) -> dict:
    if isinstance(v, dict):
        return v
    raise ValueError(f"{where}: is {json_kind(v)}, expected an object")


def json_list(v: Any, where: str) -> list:
    if isinstance(v, list):
        return v
    raise ValueError(f"{where}: is {json_kind(v)}, expected a list")


def _id(d: dict, key: str, where: str) -> int | str:
    """A COCO id (an int; a string is accepted too) from field ``key``."""
    v = json_field(d, key, where)
    if isinstance(v, (int, str)) and not isinstance(v, bool):
        return v
    raise ValueError(f"{where}: field {key!r} is {json_kind(v)}, expected an integer id")


def _numbers(d: dict, key: str, n: int, where: str) -> np.ndarray:
    """Field ``key``: a list of exactly ``n`` finite numbers, as float64."""
    v = json_field(d, key, where)
    if not isinstance(v, list) or len(v) != n:
        raise ValueError(f"{where}: field {key!r} is {json_kind(v)}, expected a list of {n} numbers")
    bad = next((k for k, x in enumerate(v) if isinstance(x, bool) or not isinstance(x, (int, float))), None)
    if bad is not None:
        raise ValueError(f"{where}: field {key!r}: entry {bad} is {json_kind(v[bad])}, expected a number")
    try:
        a = np.asarray(v, np.float64)
    except OverflowError as e:
        raise ValueError(f"{where}: field {key!r}: number out of range ({e})") from e
    if not np.isfinite(a).all():
        raise ValueError(f"{where}: field {key!r} contains NaN or inf")
    return a


def _size(d: dict, key: str, where: str) -> int:
    v = json_field(d, key, where)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or (isinstance(v, float) and not v.is_integer()) or v <= 0:
        raise ValueError(f"{where}: field {key!r} is {v!r}, expected a positive integer")
    return int(v)


def _relpath(v: Any, key: str, where: str) -> str:
    """An image-relative path from the file: a non-empty string that stays under the image root."""
    if not isinstance(v, str) or not v:
        raise ValueError(f"{where}: field {key!r} is {json_kind(v) if v != '' else 'empty'}, expected a relative path")
    try:
        schema.path_under(Path("/image_root"), v, f"{where}: field {key!r}:")
    except ValueError as e:
        raise ValueError(f"{where}: field {key!r} {v!r} is not a path under the image root (absolute or '..' "
                         "paths are refused)") from e
    return v


def _states(attrs: dict, flags: np.ndarray, where: str) -> np.ndarray:
    """The keypoint states: ``attributes.kp2d_state`` where it agrees with the COCO visibility flag
    (so handkit's state 3 comes back), the flag elsewhere (a labelling tool changed it)."""
    flags = flags.astype(np.uint8)
    state = attrs.get("kp2d_state")
    if state is None:
        return flags
    if (not isinstance(state, list) or len(state) != NUM_HAND_JOINTS
            or any(isinstance(v, bool) or v not in (0, 1, 2, 3) for v in state)):
        raise ValueError(f"{where}: field 'attributes.kp2d_state' is {json_kind(state)}, expected a list of "
                         f"{NUM_HAND_JOINTS} states 0..3")
    state = np.asarray(state, np.uint8)
    return np.where(STATE_TO_COCO[state] == flags, state, flags).astype(np.uint8)


@dataclasses.dataclass
class CocoFile:
    """A parsed COCO keypoint file: samples / instances rows in file order (``instance_id`` is None
    where the file has none) beside the image and annotation entries they came from."""

    path: Path
    manifest: dict[str, Any]
    samples: list[dict[str, Any]]
    instances: list[dict[str, Any]]
    images: list[dict[str, Any]]
    annotations: list[dict[str, Any]]


def parse_coco(path: str | os.PathLike) -> CocoFile:
    """Read COCO JSON ``path`` (a handkit export or a labelling tool's file in the same layout).

    The side is the category (``left`` / ``right`` / ``unknown``) unless the file was written with
    sides as an attribute (``info.handkit_side_mode``) or the category is no side; keypoint states
    are the visibility flags, refined to handkit's exact state where ``attributes.kp2d_state``
    agrees. A malformed file is a ValueError naming the file and the entry (``images[i]`` /
    ``annotations[i]``) and field: not UTF-8 JSON, a missing or wrong-typed field, a repeated image id,
    an annotation whose ``image_id`` is no image's, ``bbox`` / ``keypoints`` of the wrong length, and an
    image path (``file_name``, ``depth_path``, ``mask_path``) that is absolute or climbs out of the
    image root with ``..``."""
    path = Path(path)
    coco = json_object(read_json(path), str(path))
    manifest_in = json_object(coco.get("handkit_manifest", {}), f"{path}: field 'handkit_manifest'")
    info = coco.get("info")
    side_mode = info.get("handkit_side_mode", "category") if isinstance(info, dict) else "category"
    cats = {}
    for i, c in enumerate(json_list(json_field(coco, "categories", str(path)), f"{path}: field 'categories'")):
        where = f"{path}: categories[{i}]"
        cats[_id(json_object(c, where), "id", where)] = c.get("name")
    samples, images, by_image, first, seen = [], [], {}, {}, {}
    for i, img in enumerate(json_list(json_field(coco, "images", str(path)), f"{path}: field 'images'")):
        where = f"{path}: images[{i}]"
        img = json_object(img, where)
        image_id = _id(img, "id", where)
        if image_id in first:
            raise ValueError(f"{where}: field 'id': image id {image_id!r} repeats images[{first[image_id]}]")
        first[image_id] = i
        hk = json_object(img.get("handkit", {}), f"{where}: field 'handkit'")
        sid = hk.get("sample_id") or f"coco/{image_id}"
        if not isinstance(sid, str) or sid in seen:
            what = f"is {json_kind(sid)}, expected a string" if not isinstance(sid, str) else \
                f"{sid!r} repeats images[{seen[sid]}]"
            raise ValueError(f"{where}: field 'handkit.sample_id' {what}")
        seen[sid] = i
        by_image[image_id] = sid
        row = {k: hk.get(k) for k in _SAMPLE_KEYS}
        for key in ("depth_path", "mask_path"):
            if row[key] is not None:
                _relpath(row[key], f"handkit.{key}", where)
        row.update(sample_id=sid, dataset=hk.get("dataset") or "coco", split=hk.get("split") or "train",
                   image_path=_relpath(json_field(img, "file_name", where), "file_name", where),
                   image_width=_size(img, "width", where), image_height=_size(img, "height", where))
        samples.append(row)
        images.append(img)
    instances, annotations = [], []
    for i, ann in enumerate(json_list(json_field(coco, "annotations", str(path)), f"{path}: field 'annotations'")):
        where = f"{path}: annotations[{i}]"
        ann = json_object(ann, where)
        attrs = json_object(ann.get("attributes", {}), f"{where}: field 'attributes'")
        image_id = _id(ann, "image_id", where)
        if image_id not in by_image:
            raise ValueError(f"{where}: field 'image_id': {image_id!r} is not the id of any image in {path}")
        kps = _numbers(ann, "keypoints", 3 * NUM_HAND_JOINTS, where).reshape(-1, 3)
        if not np.isin(kps[:, 2], (0, 1, 2)).all():
            raise ValueError(f"{where}: field 'keypoints': visibility flags must be 0, 1 or 2")
        x, y, w, h = _numbers(ann, "bbox", 4, where)
        if w < 0 or h < 0:
            raise ValueError(f"{where}: field 'bbox' {[x, y, w, h]} has a negative width or height")
        category = ann.get("category_id")
        cat_side = cats.get(category) if isinstance(category, (int, str)) else None
        if side_mode == "attribute" or cat_side not in SIDES:
            side = attrs.get("side") or cat_side
        else:
            side = cat_side
        row = {k: attrs.get(k) for k in _INSTANCE_KEYS}
        row.update(
            sample_id=by_image[image_id],
            hand_side=side if side in SIDES else "unknown",
            side_source=attrs.get("side_source") or "annotation",
            bbox_xyxy=[x, y, x + w, y + h],
            bbox_source=attrs.get("bbox_source") or "annotation",
            kp2d=kps[:, :2] if (kps[:, 2] > 0).any() else None,
            kp2d_state=_states(attrs, kps[:, 2], where),
            kp3d_state=attrs.get("kp3d_state") or np.zeros(NUM_HAND_JOINTS, np.uint8),
            is_difficult=bool(attrs.get("is_difficult", False)),
        )
        instances.append(row)
        annotations.append(ann)
    return CocoFile(path, manifest_in, samples, instances, images, annotations)


def _image_root(parsed: CocoFile, image_root: str | os.PathLike | None) -> Path:
    """The absolute folder the file's image paths are relative to: ``image_root`` (a relative one from
    the current working directory), else the exporting manifest's ``image_root`` (a relative one from
    the COCO file's folder); ValueError when neither is given, FileNotFoundError when it is no folder."""
    path = parsed.path
    if image_root is not None:
        root = Path(image_root).expanduser().resolve()
    else:
        declared = parsed.manifest.get("image_root")
        if declared is None:
            raise ValueError(f"{path}: the file names no image root (no 'handkit_manifest.image_root'); pass "
                             "--image-root, the folder its file_name paths are relative to")
        if not isinstance(declared, str):
            raise ValueError(f"{path}: field 'handkit_manifest.image_root' is {json_kind(declared)}, expected a path")
        root = (path.parent / declared).resolve()
    if not root.is_dir():
        raise FileNotFoundError(f"{path}: image root {root} is not a folder"
                                + ("" if image_root is not None else " (from 'handkit_manifest.image_root'; pass --image-root)"))
    return root


def _check_images(parsed: CocoFile, root: Path) -> None:
    """FileNotFoundError naming the COCO file, the first ``images[i]`` entry whose ``file_name`` (or
    handkit depth / mask path) is not a file under ``root``, the path tried and how many more are missing."""
    missing = []
    for i, (row, img) in enumerate(zip(parsed.samples, parsed.images)):
        for field, key in (("file_name", "image_path"), ("handkit.depth_path", "depth_path"),
                           ("handkit.mask_path", "mask_path")):
            if row[key] is not None:
                tried = schema.path_under(root, row[key], f"{parsed.path}: images[{i}]: field {field!r}:")
                if not tried.is_file():
                    missing.append((i, img.get("id"), field, row[key], tried))
    if missing:
        i, image_id, field, name, tried = missing[0]
        more = f" ({len(missing) - 1} more image paths are missing)" if len(missing) > 1 else ""
        raise FileNotFoundError(f"{parsed.path}: images[{i}] (id {image_id!r}): field {field!r} {name!r}: no such "
                                f"file {tried}{more}; --image-root must be the folder the paths are relative to")


def import_coco(path: str | os.PathLike, out: str | os.PathLike, image_root: str | os.PathLike | None = None,
                force: bool = False) -> dict[str, int]:
    """Build a unified dataset at ``out`` from COCO JSON ``path`` (:func:`parse_coco`; a hand without
    ``attributes.instance_id`` gets its annotation index). ``image_root`` is the folder the image
    paths are relative to (a relative one is taken from the current working directory); it defaults
    to the exporting manifest's. Every referenced image must exist there (:func:`_check_images`);
    the manifest records the absolute root."""
    parsed = parse_coco(path)
    path = parsed.path
    instances = [dict(row, instance_id=i if row["instance_id"] is None else row["instance_id"])
                 for i, row in enumerate(parsed.instances)]
    tables = {}
    for name, rows, entries in (("samples", parsed.samples, "images"), ("instances", instances, "annotations")):
        try:
            tables[name] = schema.table_from_records(name, rows)
        except (ValueError, TypeError, OverflowError) as e:  # a wrong-typed handkit field passed through
            raise ValueError(f"{path}: {entries}: a field does not fit the {name} table ({e})") from e
    sam, ins = tables["samples"], tables["instances"]
    root = _image_root(parsed, image_root)
    _check_images(parsed, root)
    manifest = schema.make_manifest(parsed.manifest.get("dataset", "coco"), sam, image_root=str(root), imported_from=str(path))
    with schema.atomic_dataset_dir(out, "handkit-data import-coco", inputs=[path, root], force=force) as tmp:
        schema.write_tables(tmp, manifest, sam, ins)
    return {"samples": len(parsed.samples), "instances": len(instances)}
