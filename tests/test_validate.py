"""validate_dataset on a tiny hand-built dataset and on one corruption at a time."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from PIL import Image

from data_tools.fixtures.projected_hands import many_hands_dataset
from handkit.data import schema
from handkit.data.validate import TRAILER_BYTES, Violation, validate_dataset
from handkit.skeleton import BODY_FORMAT, NUM_BODY_KEYPOINTS, NUM_HAND_JOINTS

W, H = 64, 48
K = np.array([[60.0, 0.0, 31.5], [0.0, 62.0, 23.5], [0.0, 0.0, 1.0]])
SPLITS = ("train", "train", "train", "val")


def project(kp3d: np.ndarray) -> np.ndarray:
    p = kp3d @ K.T
    return p[:, :2] / p[:, 2:3]


def make_records(seed: int = 0) -> tuple[list[dict], list[dict], list[dict]]:
    """Four samples (train x3, val), two hands each with exact kp2d = K kp3d / z, one body each."""
    rng = np.random.default_rng(seed)
    samples, instances, bodies = [], [], []
    for i, split in enumerate(SPLITS):
        sid = f"tiny/{i:06d}"
        samples.append(
            {
                "sample_id": sid, "dataset": "tiny", "split": split, "image_path": f"rgb/{i:06d}.png",
                "image_width": W, "image_height": H, "depth_path": f"depth/{i:06d}.png", "depth_encoding": "uint16_mm",
                "depth_width": W, "depth_height": H, "mask_path": f"mask/{i:06d}.png", "K": K,
                "gesture": "open" if i % 2 else "fist",
            }
        )
        for j, side in enumerate(("left", "right")):
            centre = np.array([-40.0 if side == "left" else 40.0, 0.0, 400.0])
            kp3d = (centre + rng.uniform(-25, 25, (NUM_HAND_JOINTS, 3))).astype(np.float32)
            kp2d = project(kp3d.astype(np.float64)).astype(np.float32)
            state = np.full(NUM_HAND_JOINTS, 2, np.uint8)
            if j == 1:
                state[15:] = 0  # ring and little fingers not annotated on the right hand
            box = [*kp2d[state > 0].min(axis=0), *kp2d[state > 0].max(axis=0)]
            instances.append(
                {
                    "sample_id": sid, "instance_id": j, "hand_side": side, "side_source": "synthetic",
                    "bbox_xyxy": box, "bbox_source": "keypoint_extent", "kp2d": kp2d, "kp2d_state": state,
                    "kp3d": kp3d, "kp3d_state": state, "kp3d_frame": "color_camera", "body_id": i,
                }
            )
        body = rng.uniform([5, 5], [W - 5, H - 5], (NUM_BODY_KEYPOINTS, 2)).astype(np.float32)
        bodies.append(
            {
                "body_id": i, "sample_id": sid, "format": BODY_FORMAT, "kp2d": body,
                "kp2d_state": np.full(NUM_BODY_KEYPOINTS, 2, np.uint8),
            }
        )
    # one hand without keypoints
    instances.append(
        {
            "sample_id": "tiny/000003", "instance_id": 2, "hand_side": "unknown", "side_source": "none",
            "bbox_xyxy": [1, 2, 10, 12], "bbox_source": "annotation",
        }
    )
    return samples, instances, bodies


def write_dataset(root: Path, samples, instances, bodies=None, **manifest_edits) -> Path:
    """Write tables, manifest and small PNGs (RGB, uint16 depth, mask) for every sample."""
    sample_tab = schema.table_from_records("samples", samples)
    with schema.atomic_dataset_dir(root) as tmp:
        for s in samples:
            for key, img in (
                ("image_path", np.full((H, W, 3), 90, np.uint8)),
                ("depth_path", np.full((H, W), 400, np.uint16)),
                ("mask_path", np.zeros((H, W), np.uint8)),
            ):
                path = tmp / s[key]
                path.parent.mkdir(parents=True, exist_ok=True)
                cv2.imwrite(str(path), img)
        manifest = schema.make_manifest("tiny", sample_tab)
        manifest.update(manifest_edits)
        schema.write_tables(
            tmp, manifest, sample_tab, schema.table_from_records("instances", instances),
            None if bodies is None else schema.table_from_records("bodies", bodies),
        )
    return root


@pytest.fixture
def tiny(tmp_path: Path) -> Path:
    return write_dataset(tmp_path / "tiny", *make_records())


def only(violations: list[Violation]) -> Violation:
    assert len(violations) == 1, [str(v) for v in violations]
    return violations[0]


def rewrite_column(path: Path, name: str, array: pa.Array) -> None:
    tab = pq.read_table(path)
    pq.write_table(tab.set_column(tab.column_names.index(name), name, array), path)


def test_valid_dataset_has_no_violations(tiny: Path):
    assert validate_dataset(tiny) == []


def test_missing_image_file(tiny: Path):
    (tiny / "rgb" / "000002.png").unlink()
    v = only(validate_dataset(tiny))
    assert (v.table, v.sample_id, v.column) == ("samples", "tiny/000002", "image_path")
    assert validate_dataset(tiny, check_files=False) == []


def test_image_root_resolves_files(tmp_path: Path):
    samples, instances, bodies = make_records()
    root = write_dataset(tmp_path / "ds", samples, instances, bodies, image_root="images")
    assert {v.column for v in validate_dataset(root)} == {"image_path", "depth_path", "mask_path"}
    (root / "images").mkdir()
    for sub in ("rgb", "depth", "mask"):
        (root / sub).rename(root / "images" / sub)
    assert validate_dataset(root) == []


def test_wrong_dtypes(tiny: Path):
    inst = pq.read_table(tiny / "instances.parquet")
    rewrite_column(tiny / "instances.parquet", "kp2d", inst.column("kp2d").cast(pa.list_(pa.float64(), 42)))
    samples = pq.read_table(tiny / "samples.parquet")
    rewrite_column(tiny / "samples.parquet", "image_width", samples.column("image_width").cast(pa.string()))
    found = {(v.table, v.column) for v in validate_dataset(tiny)}
    assert found == {("instances", "kp2d"), ("samples", "image_width")}
    assert all("dtype" in str(v) for v in validate_dataset(tiny))


def test_missing_and_extra_columns(tiny: Path):
    tab = pq.read_table(tiny / "instances.parquet")
    tab = tab.drop_columns(["owner"]).append_column("confidence", pa.array([1.0] * len(tab)))
    pq.write_table(tab, tiny / "instances.parquet")
    messages = sorted(str(v) for v in validate_dataset(tiny))
    assert messages == ["instances.confidence: column not in the schema", "instances.owner: column missing"]


def test_version_1_0_dataset_lacks_the_1_1_columns_and_reads_them_as_null(tiny: Path):
    import json

    from handkit.data.schema import read_dataset

    tab = pq.read_table(tiny / "instances.parquet").drop_columns(["score", "proposal_source", "track_id",
                                                                  "review_state"])
    pq.write_table(tab, tiny / "instances.parquet")
    assert {str(v) for v in validate_dataset(tiny)} == {
        f"instances.{c}: column missing" for c in ("score", "proposal_source", "track_id", "review_state")}
    manifest = json.loads((tiny / "manifest.json").read_text())
    (tiny / "manifest.json").write_text(json.dumps({**manifest, "format_version": "1.0"}))
    assert list(validate_dataset(tiny)) == []  # a 1.0 table has no 1.1 columns
    ds = read_dataset(tiny)
    assert ds.instances.column("review_state").null_count == len(tab)
    assert ds.instances.column_names[-4:] == ["score", "proposal_source", "track_id", "review_state"]


def test_proposal_score_and_review_state_are_checked(tiny: Path):
    tab = pq.read_table(tiny / "instances.parquet")
    n = len(tab)
    rewrite_column(tiny / "instances.parquet", "score", pa.array([1.5] + [0.5] * (n - 1), pa.float32()))
    rewrite_column(tiny / "instances.parquet", "review_state", pa.array(["guessed"] + [None] * (n - 1), pa.string()))
    messages = sorted(str(v) for v in validate_dataset(tiny))
    assert len(messages) == 2 and "1.5 is not a probability" in messages[1] and "'guessed' not in" in messages[0]


def test_reprojection_mismatch(tmp_path: Path):
    samples, instances, bodies = make_records()
    instances[3]["kp2d"][6] += [5.0, 0.0]
    v = only(validate_dataset(write_dataset(tmp_path / "ds", samples, instances, bodies)))
    assert (v.table, v.sample_id, v.instance_id, v.column) == ("instances", "tiny/000001", 1, "kp2d")
    assert str(v).startswith("instances[sample=tiny/000001, instance=1].kp2d: reprojection error 5.0 px > 1 px")
    assert "index_pip" in str(v)
    assert validate_dataset(tmp_path / "ds", reproj_tol_px=6.0) == []


def test_reprojection_ignores_unannotated_joints_and_relative_frames(tmp_path: Path):
    samples, instances, bodies = make_records()
    instances[1]["kp2d"][18] += [9.0, 9.0]  # state 0 joint
    instances[2]["kp2d"][0] += [9.0, 9.0]
    instances[2]["kp3d_frame"] = "root_relative_normalized"
    assert validate_dataset(write_dataset(tmp_path / "ds", samples, instances, bodies)) == []


def test_box_outside_image(tmp_path: Path):
    samples, instances, bodies = make_records()
    instances[4]["bbox_xyxy"] = [10, 10, W + 10, 20]
    instances[5]["bbox_xyxy"] = [30, 10, 20, 20]
    found = {(v.sample_id, v.instance_id, v.column) for v in validate_dataset(
        write_dataset(tmp_path / "ds", samples, instances, bodies)
    )}
    assert found == {("tiny/000002", 0, "bbox_xyxy"), ("tiny/000002", 1, "bbox_xyxy")}


def test_state_inconsistency(tmp_path: Path):
    samples, instances, bodies = make_records()
    instances[8]["kp3d"] = None  # states stay 2: kp3d null but annotated
    instances[8]["kp3d_state"] = np.full(NUM_HAND_JOINTS, 2, np.uint8)
    instances[0]["kp2d"][4] = np.nan  # annotated joint without a value
    instances[2]["kp2d_state"] = np.full(NUM_HAND_JOINTS, 7, np.uint8)
    found = {(v.sample_id, v.instance_id, v.column) for v in validate_dataset(
        write_dataset(tmp_path / "ds", samples, instances, bodies)
    )}
    assert found == {
        ("tiny/000003", 2, "kp3d_state"),
        ("tiny/000000", 0, "kp2d"),
        ("tiny/000001", 0, "kp2d_state"),
    }


def test_unknown_side_and_sources(tmp_path: Path):
    samples, instances, bodies = make_records()
    instances[1]["hand_side"] = "middle"
    instances[2]["side_source"] = "guess"
    samples[3]["depth_encoding"] = "png"
    found = {(v.table, v.sample_id, v.column) for v in validate_dataset(
        write_dataset(tmp_path / "ds", samples, instances, bodies)
    )}
    assert found == {
        ("instances", "tiny/000000", "hand_side"),
        ("instances", "tiny/000001", "side_source"),
        ("samples", "tiny/000003", "depth_encoding"),
    }


def test_duplicate_sample_id_and_dangling_references(tmp_path: Path):
    samples, instances, bodies = make_records()
    samples[2]["sample_id"] = "tiny/000001"
    bodies[0]["sample_id"] = "tiny/999999"
    found = {(v.table, v.sample_id, v.column) for v in validate_dataset(
        write_dataset(tmp_path / "ds", samples, instances, bodies)
    )}
    assert found == {
        ("samples", "tiny/000001", "sample_id"),
        ("instances", "tiny/000002", "sample_id"),
        ("bodies", "tiny/000002", "sample_id"),
        ("bodies", "tiny/999999", "sample_id"),
    }


def test_manifest_split_counts_and_version(tmp_path: Path):
    samples, instances, bodies = make_records()
    root = write_dataset(tmp_path / "ds", samples, instances, bodies, splits={"train": 4}, format_version="0.9")
    found = {(v.table, v.column) for v in validate_dataset(root)}
    assert found == {("manifest", "splits"), ("manifest", "format_version")}
    (root / "manifest.json").write_text("{not json")
    assert [v.table for v in validate_dataset(root)] == ["manifest"]
    manifest = schema.make_manifest("tiny", schema.table_from_records("samples", samples))
    del manifest["image_root"]
    (root / "manifest.json").write_text(json.dumps(manifest))
    assert [(v.table, v.column) for v in validate_dataset(root)] == [("manifest", "image_root")]


def test_body_lengths(tmp_path: Path):
    samples, instances, bodies = make_records()
    bodies[1]["kp2d"] = bodies[1]["kp2d"][:7]
    v = only(validate_dataset(write_dataset(tmp_path / "ds", samples, instances, bodies)))
    assert (v.table, v.sample_id, v.instance_id, v.column) == ("bodies", "tiny/000001", 1, "kp2d")
    assert str(v).startswith("bodies[sample=tiny/000001, body=1].kp2d:")


def test_one_bad_hand_among_thousands_is_named(tmp_path: Path):
    """One bad reprojection among 4000 hands is found and named (speed: benchmarks/bench_validate.py)."""
    root, bad = many_hands_dataset(tmp_path / "big", n_samples=1_000, per_sample=4, bad_index=777)
    violations = validate_dataset(root, check_files=False)
    assert [(v.sample_id, v.instance_id, v.column) for v in violations] == [bad]


# ---------------------------------------------------------------- referenced files: contents and paths
def png_chunks(data: bytes) -> list[tuple[bytes, int, int]]:
    """(type, start of its data, end of its data) for each chunk of a PNG file."""
    chunks, pos = [], 8
    while pos + 8 <= len(data):
        length = int.from_bytes(data[pos:pos + 4], "big")
        chunks.append((data[pos + 4:pos + 8], pos + 8, pos + 8 + length))
        pos += 12 + length
    return chunks


def copy_of(dataset: Path, tmp_path: Path) -> Path:
    out = tmp_path / dataset.name
    shutil.copytree(dataset, out)
    return out


def test_synth_dataset_is_valid_in_both_modes(synth_crops: Path):
    assert validate_dataset(synth_crops) == []
    assert validate_dataset(synth_crops, deep=True) == []


def test_png_truncated_inside_idat(synth_crops: Path, tmp_path: Path):
    """Cut in the middle of the IDAT data: PIL's header read alone does not notice (size and mode
    come from IHDR); header mode catches it by the missing IEND trailer, deep mode by decoding."""
    root = copy_of(synth_crops, tmp_path)
    path = root / "images" / "000005.png"
    data = path.read_bytes()
    _, start, end = next(c for c in png_chunks(data) if c[0] == b"IDAT")
    path.write_bytes(data[: (start + end) // 2])
    with Image.open(path) as im:
        assert im.size == (64, 64)  # the header read succeeds on the cut file
    for deep in (False, True):
        v = only(validate_dataset(root, deep=deep))
        assert (v.table, v.sample_id, v.column) == ("samples", "synth_crops/000005", "image_path")
        assert str(path.resolve()) in v.message
    assert "truncated PNG (no IEND chunk" in only(validate_dataset(root)).message
    assert "unreadable image" in only(validate_dataset(root, deep=True)).message


def test_corrupt_pixel_data_of_the_same_length_needs_deep(synth_crops: Path, tmp_path: Path):
    """Bytes overwritten inside IDAT keep the header and the IEND trailer: header mode passes the
    file (documented limit); deep mode decodes it (libpng's CRC check fails, as cv2.imread would)."""
    root = copy_of(synth_crops, tmp_path)
    path = root / "depth" / "000007.png"
    data = bytearray(path.read_bytes())
    _, start, end = next(c for c in png_chunks(bytes(data)) if c[0] == b"IDAT")
    mid = (start + end) // 2
    data[mid:mid + 16] = bytes(255 - b for b in data[mid:mid + 16])
    path.write_bytes(bytes(data))
    assert validate_dataset(root) == []
    v = only(validate_dataset(root, deep=True))
    assert (v.table, v.sample_id, v.column) == ("samples", "synth_crops/000007", "depth_path")
    assert str(path.resolve()) in v.message


def test_jpeg_cut_short_and_jpeg_with_trailing_bytes(tiny: Path):
    """A cut JPEG lacks its end-of-image marker (header mode) and fails to decode (deep). Extra bytes
    after the marker (beyond TRAILER_BYTES) look like a cut file to header mode only (documented)."""
    rgb = cv2.imencode(".jpg", np.random.default_rng(0).integers(0, 255, (H, W, 3), dtype=np.uint8))[1].tobytes()
    (tiny / "rgb" / "cut.jpg").write_bytes(rgb[: len(rgb) // 2])
    (tiny / "rgb" / "padded.jpg").write_bytes(rgb + bytes(TRAILER_BYTES + 1))
    rewrite_column(tiny / "samples.parquet", "image_path", pa.array(
        ["rgb/000000.png", "rgb/cut.jpg", "rgb/padded.jpg", "rgb/000003.png"], pa.string()))
    found = {v.sample_id: v.message for v in validate_dataset(tiny)}
    assert set(found) == {"tiny/000001", "tiny/000002"}
    assert "truncated JPEG (no end-of-image marker" in found["tiny/000001"]
    v = only(validate_dataset(tiny, deep=True))
    assert v.sample_id == "tiny/000001" and "image file is truncated" in v.message


def test_unreadable_file_names_sample_column_file_and_reason(tiny: Path):
    (tiny / "mask" / "000003.png").write_bytes(b"not an image at all")
    (tiny / "rgb" / "000000.png").write_bytes(b"")
    found = {(v.sample_id, v.column): v.message for v in validate_dataset(tiny)}
    assert set(found) == {("tiny/000003", "mask_path"), ("tiny/000000", "image_path")}
    assert found[("tiny/000003", "mask_path")].startswith(f"{(tiny / 'mask' / '000003.png').resolve()}: unreadable image (")
    assert "cannot identify image file" in found[("tiny/000000", "image_path")]


def test_image_depth_and_mask_of_another_size_than_the_table(tiny: Path):
    cv2.imwrite(str(tiny / "rgb" / "000002.png"), np.zeros((H, W + 1, 3), np.uint8))
    cv2.imwrite(str(tiny / "depth" / "000001.png"), np.zeros((H // 2, W // 2), np.uint16))
    cv2.imwrite(str(tiny / "mask" / "000003.png"), np.zeros((H - 1, W), np.uint8))
    found = {(v.sample_id, v.column): str(v) for v in validate_dataset(tiny)}
    assert set(found) == {("tiny/000002", "image_path"), ("tiny/000001", "depth_path"), ("tiny/000003", "mask_path")}
    assert f"{W + 1}x{H} px but image_width x image_height say {W}x{H}" in found[("tiny/000002", "image_path")]
    assert f"{W // 2}x{H // 2} px but depth_width x depth_height say {W}x{H}" in found[("tiny/000001", "depth_path")]
    # depth of its own size is fine when the table says so, and not compared when the size is null
    rewrite_column(tiny / "samples.parquet", "depth_width", pa.array([W, W // 2, W, None], pa.int32()))
    rewrite_column(tiny / "samples.parquet", "depth_height", pa.array([H, H // 2, H, None], pa.int32()))
    cv2.imwrite(str(tiny / "depth" / "000003.png"), np.zeros((7, 9), np.uint16))
    assert {(v.sample_id, v.column) for v in validate_dataset(tiny)} == {
        ("tiny/000002", "image_path"), ("tiny/000003", "mask_path"),
    }


def test_depth_bit_depth_must_match_its_encoding(tiny: Path):
    cv2.imwrite(str(tiny / "depth" / "000000.png"), np.full((H, W), 40, np.uint8))  # 8-bit, uint16_mm declared
    v = only(validate_dataset(tiny))
    assert (v.table, v.sample_id, v.column) == ("samples", "tiny/000000", "depth_path")
    assert "PIL mode 'L', but depth_encoding 'uint16_mm' needs a 16-bit single-channel image" in v.message
    # the same 8-bit file declared 'unknown' passes; a 16-bit file declared RHD's RG8 packing does not
    rewrite_column(tiny / "samples.parquet", "depth_encoding",
                   pa.array(["unknown", "rhd_rg8_5m", "uint16_mm", "uint16_mm"], pa.string()))
    v = only(validate_dataset(tiny))
    assert (v.sample_id, v.column) == ("tiny/000001", "depth_path")
    assert "'rhd_rg8_5m' needs an 8-bit 3-channel image" in v.message
    cv2.imwrite(str(tiny / "depth" / "000001.png"), np.zeros((H, W, 3), np.uint8))
    assert validate_dataset(tiny) == []


def test_channels_of_image_and_mask(tiny: Path):
    """A 3-channel PNG mask is refused (a colour rendering, not labels); an RGB JPEG mask (how
    FreiHAND ships grey masks) and grey / RGBA images pass; a 16-bit grey 'image' (a depth map) fails."""
    cv2.imwrite(str(tiny / "mask" / "000002.png"), np.zeros((H, W, 3), np.uint8))
    v = only(validate_dataset(tiny))
    assert (v.sample_id, v.column) == ("tiny/000002", "mask_path")
    assert "PIL mode 'RGB' is not a single-channel label mask" in v.message
    cv2.imwrite(str(tiny / "mask" / "000002.jpg"), np.zeros((H, W, 3), np.uint8))
    cv2.imwrite(str(tiny / "rgb" / "000000.png"), np.zeros((H, W), np.uint8))
    cv2.imwrite(str(tiny / "rgb" / "000001.png"), np.zeros((H, W, 4), np.uint8))
    cv2.imwrite(str(tiny / "rgb" / "000003.png"), np.zeros((H, W), np.uint16))
    masks = [f"mask/{i:06d}.{'jpg' if i == 2 else 'png'}" for i in range(4)]
    rewrite_column(tiny / "samples.parquet", "mask_path", pa.array(masks, pa.string()))
    v = only(validate_dataset(tiny))
    assert (v.sample_id, v.column) == ("tiny/000003", "image_path")
    assert "PIL mode 'I;16' is not an 8-bit grey or colour image" in v.message


def test_paths_leaving_the_image_root(tiny: Path):
    """'../x.png' and absolute paths are violations even where the file exists (and without
    opening files); they are never opened, and never crash. A '..' that stays inside is fine."""
    cv2.imwrite(str(tiny.parent / "x.png"), np.zeros((H, W, 3), np.uint8))
    paths = [f"rgb/{i:06d}.png" for i in range(4)]
    paths[1] = "../x.png"
    paths[3] = str(tiny / "rgb" / "000003.png")  # absolute, though inside the root
    rewrite_column(tiny / "samples.parquet", "image_path", pa.array(paths, pa.string()))
    rewrite_column(tiny / "samples.parquet", "depth_path", pa.array(
        [str(tiny.parent / "x.png"), "depth/000001.png", "depth/000002.png", "depth/000003.png"], pa.string()))
    rewrite_column(tiny / "samples.parquet", "mask_path", pa.array(
        ["mask/000000.png", "mask/../mask/000001.png", "mask/../../mask/x.png", None], pa.string()))
    for check_files in (True, False):
        found = {(v.sample_id, v.column): v.message for v in validate_dataset(tiny, check_files=check_files)}
        assert set(found) == {
            ("tiny/000001", "image_path"), ("tiny/000003", "image_path"), ("tiny/000000", "depth_path"),
            ("tiny/000002", "mask_path"),
        }
        assert "'../x.png' leaves" in found[("tiny/000001", "image_path")]
        assert "absolute or '..' paths are refused" in found[("tiny/000002", "mask_path")]
        assert found[("tiny/000003", "image_path")].startswith(f"absolute path {paths[3]!r}")


def test_manifest_image_root_leaving_the_dataset_folder(tiny: Path):
    manifest = json.loads((tiny / "manifest.json").read_text())
    manifest["image_root"] = "../elsewhere"
    (tiny / "manifest.json").write_text(json.dumps(manifest))
    v = only(validate_dataset(tiny))
    assert (v.table, v.column) == ("manifest", "image_root")
    assert "'../elsewhere' leaves" in v.message
    manifest["image_root"] = str(tiny)  # an absolute root declares an external folder
    (tiny / "manifest.json").write_text(json.dumps(manifest))
    assert validate_dataset(tiny) == []


def test_duplicate_sample_id_is_reported_once(tmp_path: Path):
    """A sample written twice with its hands (as a converter that emits a frame twice would): one
    violation naming the id and the two rows; no duplicate instance_id or dangling hands follow."""
    samples, instances, bodies = make_records()
    samples.insert(3, dict(samples[1]))
    instances += [dict(inst) for inst in instances if inst["sample_id"] == "tiny/000001"]
    v = only(validate_dataset(write_dataset(tmp_path / "ds", samples, instances, bodies), deep=True))
    assert (v.table, v.sample_id, v.instance_id, v.column) == ("samples", "tiny/000001", None, "sample_id")
    assert v.message == "duplicate sample_id: 2 rows share it (rows 1, 3)"


def test_duplicate_sample_id_of_another_size_causes_no_box_errors(tmp_path: Path):
    """The second row of a shared id is a larger image; its hands lie outside the first row's size.
    Which row they belong to is ambiguous, so they are not checked against either."""
    samples, instances, bodies = make_records()
    big = dict(samples[1], image_path="rgb/big.png", image_width=2 * W, image_height=2 * H,
               mask_path="mask/big.png", depth_path="depth/big.png", depth_width=2 * W, depth_height=2 * H, K=None)
    samples.append(big)
    instances.append(dict(instances[-1], sample_id="tiny/000001", instance_id=5,
                          bbox_xyxy=[W + 5, H + 5, 2 * W - 5, 2 * H - 5]))
    root = write_dataset(tmp_path / "ds", samples, instances, bodies)
    cv2.imwrite(str(root / "rgb" / "big.png"), np.zeros((2 * H, 2 * W, 3), np.uint8))
    cv2.imwrite(str(root / "depth" / "big.png"), np.zeros((2 * H, 2 * W), np.uint16))
    cv2.imwrite(str(root / "mask" / "big.png"), np.zeros((2 * H, 2 * W), np.uint8))
    v = only(validate_dataset(root))
    assert (v.sample_id, v.column, v.message) == ("tiny/000001", "sample_id", "duplicate sample_id: 2 rows share it (rows 1, 4)")
