"""RHD converter on a tiny fixture in the published layout (protocol-2 pickle, RG8 depth, label masks)."""

import codecs
import csv
import json
import os
import pickle
import struct
import zlib

import cv2
import numpy as np
import pytest

from data_tools.convert import ConversionError, create_converter, run_conversion
from data_tools.convert.rhd import ALLOWED_GLOBALS, RHD, RHD_TO_CANON
from handkit.data.schema import read_dataset
from handkit.data.validate import validate_dataset

K = {("training", 0): [[299.0, 0, 160], [0, 299.0, 160], [0, 0, 1]],
     ("training", 1): [[305.9, 0, 160], [0, 305.9, 160], [0, 0, 1]],
     ("evaluation", 0): [[263.2, 0, 160], [0, 263.2, 160], [0, 0, 1]]}
# visible canonical joints of each (split, id, side); a hand with none is absent
VISIBLE = {("training", 0, "left"): range(0, 21, 2), ("training", 0, "right"): range(5),
           ("training", 1, "left"): [], ("training", 1, "right"): range(21),
           ("evaluation", 0, "left"): range(1, 21), ("evaluation", 0, "right"): []}
# hand pixels drawn into the mask (x0, y0, x1, y1 inclusive) and their label
MASK_BOXES = {("training", 0): [("left", 5, (40, 50, 139, 169)), ("right", 25, (200, 210, 229, 249))],
              ("training", 1): [("right", 33, (100, 60, 180, 140))]}


def canon_kp3d(split, sid, side):
    """(21, 3) mm, canonical order."""
    rng = np.random.default_rng(zlib.crc32(f"{split}/{sid}/{side}".encode()))
    centre = np.array([-60.0 if side == "left" else 60.0, 10.0, 600.0])
    return centre + rng.uniform(-40, 40, (21, 3))


def project(K_, kp3d):
    uvw = kp3d @ np.asarray(K_).T
    return uvw[:, :2] / uvw[:, 2:]


def rhd_rows(canon):
    """Canonical (21, D) -> RHD per-hand row order (the map is its own inverse)."""
    out = np.empty_like(canon)
    out[list(RHD_TO_CANON)] = canon
    return out


class Py2Pickler(pickle._Pickler):
    """Writes the bytes of a Python 2 ``cPickle.dump(anno, f, 2)`` of RHD's dict of numpy arrays: every
    byte string (Python 2 ``str``: the dict keys, numpy's raw array data) as BINSTRING, and numpy's array
    reconstructor under its Python 2 module ``numpy.core.multiarray``."""

    dispatch = pickle._Pickler.dispatch.copy()

    def save_py2_str(self, obj):
        if len(obj) < 256:
            self.write(pickle.SHORT_BINSTRING + bytes([len(obj)]) + obj)
        else:
            self.write(pickle.BINSTRING + struct.pack("<i", len(obj)) + obj)
        self.memoize(obj)

    dispatch[bytes] = save_py2_str

    def save_global(self, obj, name=None):
        if obj is np.zeros(0).__reduce__()[0]:
            self.write(pickle.GLOBAL + b"numpy.core.multiarray\n_reconstruct\n")
            self.memoize(obj)
        else:
            super().save_global(obj, name)


def make_rhd(root, bad_uv_at=None, py2=False):
    """RHD_published_v2 with training 0, 1 and evaluation 0; evaluation 0 has no mask. ``py2``: the
    pickles as Python 2 wrote them (str keys and array data as byte strings, see :class:`Py2Pickler`)."""
    annos = {}
    for (split, sid), K_ in K.items():
        xyz, uv_vis = [], []
        for side in ("left", "right"):
            kp3d = canon_kp3d(split, sid, side)
            vis = np.zeros(21)
            vis[list(VISIBLE[(split, sid, side)])] = 1
            xyz.append(rhd_rows(kp3d) / 1000.0)
            uv_vis.append(rhd_rows(np.column_stack([project(K_, kp3d), vis])))
        entry = {"xyz": np.concatenate(xyz), "uv_vis": np.concatenate(uv_vis), "K": np.array(K_)}
        if (split, sid) == bad_uv_at:
            entry["uv_vis"] = entry["uv_vis"][:41]
        annos.setdefault(split, {})[sid] = entry
        for sub in ("color", "depth", "mask"):
            (root / split / sub).mkdir(parents=True, exist_ok=True)
        name = f"{sid:05d}.png"
        cv2.imwrite(str(root / split / "color" / name), np.full((320, 320, 3), 120, np.uint8))
        code = round(0.6 / 5.0 * 65535)  # 0.6 m -> R = high byte, G = low byte
        rgb = np.zeros((320, 320, 3), np.uint8)
        rgb[..., 0], rgb[..., 1] = code >> 8, code & 255
        cv2.imwrite(str(root / split / "depth" / name), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        if (split, sid) in MASK_BOXES:
            mask = np.zeros((320, 320), np.uint8)
            mask[:30] = 1  # person pixels count for neither hand
            for _, label, (x0, y0, x1, y1) in MASK_BOXES[(split, sid)]:
                mask[y0:y1 + 1, x0:x1 + 1] = label
            cv2.imwrite(str(root / split / "mask" / name), mask)
    for split, anno in annos.items():
        with open(root / split / f"anno_{split}.pickle", "wb") as f:
            if py2:
                anno = {sid: {k.encode(): v for k, v in entry.items()} for sid, entry in anno.items()}
                Py2Pickler(f, protocol=2).dump(anno)
            else:
                pickle.dump(anno, f, protocol=2)
    return root


def test_converts_exact_values_and_validates(tmp_path):
    src = make_rhd(tmp_path / "RHD_published_v2")
    summary = run_conversion(create_converter("rhd"), src, tmp_path / "out", progress=False)
    assert (summary.written, summary.skipped) == (3, 0)
    ds = read_dataset(tmp_path / "out")
    assert ds.samples.column("sample_id").to_pylist() == ["rhd/training/00000", "rhd/training/00001",
                                                          "rhd/evaluation/00000"]
    assert ds.manifest["splits"] == {"evaluation": 1, "training": 2}
    inst = ds.instances.to_pydict()
    keys = [("training", 0, "left"), ("training", 0, "right"), ("training", 1, "right"), ("evaluation", 0, "left")]
    assert list(zip(inst["sample_id"], inst["instance_id"], inst["hand_side"])) == [
        ("rhd/training/00000", 0, "left"), ("rhd/training/00000", 1, "right"),
        ("rhd/training/00001", 0, "right"), ("rhd/evaluation/00000", 0, "left")]
    assert set(inst["side_source"]) == {"annotation"}
    kp3d, kp2d = ds.array("instances", "kp3d"), ds.array("instances", "kp2d")
    states = ds.array("instances", "kp2d_state")
    Ks = ds.array("samples", "K")
    srow = {"rhd/training/00000": 0, "rhd/training/00001": 1, "rhd/evaluation/00000": 2}
    for i, key in enumerate(keys):
        assert np.allclose(kp3d[i], canon_kp3d(*key), atol=1e-3)  # m -> mm, canonical order
        assert np.allclose(Ks[srow[inst["sample_id"][i]]], K[key[:2]])
        assert np.allclose(kp2d[i], project(K[key[:2]], kp3d[i]), atol=1e-3)  # uv_vis == K xyz
        expected = np.ones(21)
        expected[list(VISIBLE[key])] = 2
        assert (states[i] == expected).all()
    assert (ds.array("instances", "kp3d_state") == states).all()
    # RHD row 1 (left thumb tip) is canonical 4 (thumb_tip); right-hand row 21 + 17 (little tip) is 20
    with open(src / "training" / "anno_training.pickle", "rb") as f:
        anno = pickle.load(f, encoding="latin1")
    assert np.allclose(kp3d[0][4], anno[0]["xyz"][1] * 1000, atol=1e-3)
    assert np.allclose(kp3d[1][20], anno[0]["xyz"][21 + 17] * 1000, atol=1e-3)
    assert inst["bbox_source"] == ["mask_extent", "mask_extent", "mask_extent", "keypoint_extent"]
    boxes = ds.array("instances", "bbox_xyxy")
    # pixel-edge extent of the mask pixels (centres +-0.5)
    assert np.allclose(boxes[:3], [[39.5, 49.5, 139.5, 169.5], [199.5, 209.5, 229.5, 249.5], [99.5, 59.5, 180.5, 140.5]])
    vis = kp2d[3][list(VISIBLE[keys[3]])]
    assert np.allclose(boxes[3], np.concatenate([vis.min(0), vis.max(0)]).clip(0, 320), atol=1e-3)
    samples = ds.samples.to_pydict()
    assert samples["mask_path"] == ["training/mask/00000.png", "training/mask/00001.png", None]
    assert samples["depth_path"][2] == "evaluation/depth/00000.png"
    assert set(samples["depth_encoding"]) == {"rhd_rg8_5m"} and set(samples["image_width"]) == {320}
    assert json.loads(samples["extra"][0]) == {"mask_pixels_left": 100 * 120, "mask_pixels_right": 30 * 40}
    assert ds.manifest["hands"] == "visible" and len(ds.manifest["source_files_sha256"]) == 2
    assert validate_dataset(tmp_path / "out") == []


def test_dominant_hand_option(tmp_path):
    src = make_rhd(tmp_path / "raw")
    run_conversion(RHD(hands="dominant"), src, tmp_path / "out", progress=False)
    inst = read_dataset(tmp_path / "out").instances.to_pydict()
    # training 0: left has more mask pixels; training 1: right only; evaluation 0: no mask, more visible left
    assert list(zip(inst["sample_id"], inst["hand_side"], inst["side_source"])) == [
        ("rhd/training/00000", "left", "mask_pixels"), ("rhd/training/00001", "right", "mask_pixels"),
        ("rhd/evaluation/00000", "left", "visible_count")]
    assert validate_dataset(tmp_path / "out") == []
    # the option is part of the conversion state: switching it rebuilds the same output folder
    summary = run_conversion(RHD(), src, tmp_path / "out", progress=False)
    assert not summary.up_to_date and read_dataset(tmp_path / "out").instances.num_rows == 4
    with pytest.raises(ValueError, match="hands must be one of"):
        RHD(hands="both")


def test_bad_record_named_and_skip_writes_the_rest(tmp_path):
    src = make_rhd(tmp_path / "raw", bad_uv_at=("training", 1))
    with pytest.raises(ConversionError, match=r"anno_training.pickle: record 1: field uv_vis"):
        run_conversion(create_converter("rhd"), src, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()
    summary = run_conversion(create_converter("rhd"), src, tmp_path / "out", on_error="skip", progress=False)
    assert (summary.written, summary.skipped) == (2, 1)
    with open(tmp_path / "out" / "errors.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(r["record"], r["field"]) for r in rows] == [("1", "uv_vis")]
    assert rows[0]["file"].endswith("anno_training.pickle")
    assert validate_dataset(tmp_path / "out") == []


def _globals(path):
    """(module, name) of every GLOBAL opcode in a pickle."""
    import pickletools

    return {tuple(arg.split(" ")) for op, arg, _ in pickletools.genops(path.read_bytes()) if op.name == "GLOBAL"}


def test_python2_pickle_loads_through_the_restricted_unpickler(tmp_path):
    """The published files are Python-2 protocol-2 pickles: they load, with the same result."""
    py2 = make_rhd(tmp_path / "py2", py2=True)
    assert _globals(py2 / "training" / "anno_training.pickle") == {
        ("numpy.core.multiarray", "_reconstruct"), ("numpy", "ndarray"), ("numpy", "dtype")}
    py3 = make_rhd(tmp_path / "py3")  # Python 3's protocol 2 also uses _codecs.encode for the array bytes
    assert ("_codecs", "encode") in _globals(py3 / "training" / "anno_training.pickle")
    run_conversion(create_converter("rhd"), py2, tmp_path / "out2", progress=False)
    run_conversion(create_converter("rhd"), py3, tmp_path / "out3", progress=False)
    a, b = read_dataset(tmp_path / "out2"), read_dataset(tmp_path / "out3")
    assert a.instances.equals(b.instances) and a.samples.drop(["extra"]).num_rows == 3
    assert set(ALLOWED_GLOBALS) == {("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
                                    ("numpy", "ndarray"), ("numpy", "dtype"), ("_codecs", "encode")}


class _Payload:
    """Pickles as a call of ``func(*args)``: what a crafted pickle runs on a plain ``pickle.load``."""

    def __init__(self, func, *args):
        self.func, self.args = func, args

    def __reduce__(self):
        return self.func, self.args


@pytest.mark.parametrize("make_payload, refused", [
    (lambda marker: _Payload(os.system, f"touch {marker}"), rf"refused global {os.system.__module__}\.system"),
    (lambda marker: _Payload(exec, f"open({str(marker)!r}, 'w').close()"), r"refused global __builtin__\.exec"),
    (lambda marker: _Payload(open, str(marker), "w"), r"refused global io\.open"),
    (lambda marker: _Payload(codecs.encode, "abc", "rot13"), r"_codecs\.encode with codec 'rot13'"),
])
@pytest.mark.parametrize("where", ["entry", "top"])
def test_crafted_pickle_is_refused_and_nothing_runs(tmp_path, make_payload, refused, where):
    src = make_rhd(tmp_path / "raw")
    marker = tmp_path / "pwned"
    path = src / "training" / "anno_training.pickle"
    with open(path, "rb") as f:
        anno = pickle.load(f, encoding="latin1")
    if where == "entry":  # hidden in one sample, next to real arrays
        anno[1]["K"] = make_payload(marker)
    else:
        anno = make_payload(marker)
    path.write_bytes(pickle.dumps(anno, protocol=2))
    with pytest.raises(ConversionError, match=rf"anno_training.pickle: record -: field pickle: .*{refused}"):
        run_conversion(create_converter("rhd"), src, tmp_path / "out", on_error="skip", progress=False)
    assert not marker.exists()
    assert not (tmp_path / "out").exists()


def _random_garbage(n, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        body = rng.integers(0, 256, int(rng.integers(1, 200)), dtype=np.uint8).tobytes()
        out.append((b"\x80\x02" if i % 2 else b"") + body)
    return out


GARBAGE = {
    # a huge length prefix: the C unpickler allocates it up front (MemoryError) before reading
    "binbytes8-huge-length": b"\x80\x04\x8e" + (2 ** 62).to_bytes(8, "little") + b"x",
    "binunicode8-huge-length": b"\x80\x04\x8d" + (2 ** 62).to_bytes(8, "little") + b"x",
    "binstring-huge-length": b"\x80\x02T\xff\xff\xff\x7f" + b"x" * 10,
    "invalid-utf8": b"\x80\x03X\x02\x00\x00\x00\xff\xfe.",
    "truncated": pickle.dumps({0: {"K": np.eye(3)}}, protocol=2)[:-7],
    "empty": b"",
    "text": b"not a pickle at all\n",
    "global-of-unknown-module": b"\x80\x02cno_such_module\nthing\n)R.",
    "deep-nesting": b"\x80\x02" + b"]" * 200000 + b".",
}


@pytest.mark.parametrize("content", list(GARBAGE.values()) + _random_garbage(60), ids=list(GARBAGE) +
                         [f"random{i}" for i in range(60)])
def test_garbage_pickle_is_a_named_error(tmp_path, content):
    src = make_rhd(tmp_path / "raw")
    (src / "evaluation" / "anno_evaluation.pickle").write_bytes(content)
    with pytest.raises(ConversionError, match=r"anno_evaluation.pickle: record -: field pickle: "):
        run_conversion(create_converter("rhd"), src, tmp_path / "out", on_error="skip", progress=False)


def test_oversized_pickle_is_refused_unread(tmp_path):
    src = make_rhd(tmp_path / "raw")
    conv = RHD()
    conv.max_pickle_bytes = 100
    with pytest.raises(ConversionError, match=r"anno_training.pickle: record -: field pickle: \d+ bytes, more than the 100"):
        run_conversion(conv, src, tmp_path / "out", progress=False)


@pytest.mark.parametrize("key", ["../../etc/x", -1, 1.5, True, None])
def test_sample_ids_must_be_non_negative_ints(tmp_path, key):
    """Image paths are built from the pickle's sample ids: anything but an int id is refused."""
    src = make_rhd(tmp_path / "raw")
    path = src / "training" / "anno_training.pickle"
    with open(path, "rb") as f:
        anno = pickle.load(f, encoding="latin1")
    anno[key] = anno.pop(1)
    path.write_bytes(pickle.dumps(anno, protocol=2))
    with pytest.raises(ConversionError, match=r"anno_training.pickle: record .*: field pickle: sample id .* is not a "
                       r"non-negative int"):
        run_conversion(create_converter("rhd"), src, tmp_path / "out", progress=False)


def test_ragged_array_field_is_named(tmp_path):
    src = make_rhd(tmp_path / "raw")
    path = src / "training" / "anno_training.pickle"
    with open(path, "rb") as f:
        anno = pickle.load(f, encoding="latin1")
    anno[1]["K"] = [[1.0, 0.0, 160.0], [0.0, 1.0], [0.0, 0.0, 1.0]]
    path.write_bytes(pickle.dumps(anno, protocol=2))
    summary = run_conversion(create_converter("rhd"), src, tmp_path / "out", on_error="skip", progress=False)
    assert (summary.written, summary.skipped) == (2, 1)
    with open(tmp_path / "out" / "errors.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(r["record"], r["field"]) for r in rows] == [("1", "K")]
