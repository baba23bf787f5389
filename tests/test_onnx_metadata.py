"""The handkit metadata of an ONNX graph round-trips through graph_metadata -> metadata_props ->
read_metadata, and the reader refuses, naming the file and the key, a graph without handkit
metadata, of another version or task, lacking a key, disagreeing with its own inputs / outputs,
normalised otherwise than handkit's preprocessing, or contradicting a setting the caller fixes."""

from __future__ import annotations

from pathlib import Path

import onnx
import pytest
from onnx import TensorProto, helper

from handkit.onnx_metadata import (
    VERSION,
    VERSION_KEY,
    InputSpec,
    graph_metadata,
    imagenet_input,
    onnx_session,
    read_metadata,
)

SETTINGS = {"heatmap_stride": 4, "crop_enlarge": 1.2, "scale_bone": "middle_mcp_pip", "canonical_side": None}


def write_graph(path: Path, meta: dict[str, str], size: tuple[int, int] = (16, 24), channels: int = 3) -> Path:
    """A one-node graph (``images`` (batch, C, H, W) -> Identity -> ``kp3d_norm``, + a constant
    ``heatmaps``) carrying ``meta``."""
    x = helper.make_tensor_value_info("images", TensorProto.FLOAT, ["batch", channels, *size])
    y = helper.make_tensor_value_info("kp3d_norm", TensorProto.FLOAT, ["batch", channels, *size])
    h = helper.make_tensor_value_info("heatmaps", TensorProto.FLOAT, [1])
    nodes = [helper.make_node("Identity", ["images"], ["kp3d_norm"]),
             helper.make_node("Constant", [], ["heatmaps"], value=helper.make_tensor("c", TensorProto.FLOAT, [1], [0.0]))]
    model = helper.make_model(helper.make_graph(nodes, "g", [x], [y, h]), opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    for key, value in meta.items():
        model.metadata_props.add(key=key, value=value)
    onnx.save(model, str(path))
    return path


def pose_meta(**changes) -> dict[str, str]:
    meta = graph_metadata("pose3d", "Pose3DNet", (16, 24), {"images": imagenet_input()},
                          {"kp3d_norm": "joints", "heatmaps": "maps"}, SETTINGS)
    return {k: v for k, v in (meta | changes).items() if v is not None}


def read(path: Path, task: str = "pose3d", **kwargs):
    return read_metadata(onnx_session(path, "backend.pose"), path, task, "backend.pose", **kwargs)


def test_metadata_round_trips(tmp_path):
    meta = read(write_graph(tmp_path / "g.onnx", pose_meta()))
    assert (meta.task, meta.network, meta.input_size, meta.outputs) == ("pose3d", "Pose3DNet", (16, 24),
                                                                         ("kp3d_norm", "heatmaps"))
    assert meta.values[VERSION_KEY] == VERSION and meta.values["input_layout"] == "NCHW"
    assert meta.inputs == {"images": imagenet_input()}
    assert meta.inputs["images"].channels == ("R", "G", "B") and meta.inputs["images"].mean[0] == pytest.approx(0.485)
    assert meta.number("crop_enlarge", 1, 4) == 1.2 and meta.number("heatmap_stride", 1, 16, integer=True) == 4.0
    assert meta.values["scale_bone"] == "middle_mcp_pip" and meta.values["canonical_side"] == "none"
    assert read(write_graph(tmp_path / "e.onnx", pose_meta()), expect={"crop_enlarge": 1.2, "heatmap_stride": 4,
                                                                         "canonical_side": None})


@pytest.mark.parametrize(("changes", "message"), [
    ({VERSION_KEY: None}, r"g\.onnx has no handkit metadata \(no 'handkit_onnx_version' key\).*re-export"),
    ({VERSION_KEY: "9"}, r"g\.onnx: handkit metadata version '9'; this handkit reads version '1'"),
    ({"task": "detection"}, r"g\.onnx is a 'detection' graph \(Pose3DNet\), not a 'pose3d' graph"),
    ({"canonical_side": None}, r"g\.onnx: the handkit metadata lacks 'canonical_side'; re-export"),
    ({"inputs": None, "crop_enlarge": None}, r"lacks 'inputs' \(and \['crop_enlarge'\]\)"),
    ({"input_layout": "NHWC"}, r"input_layout 'NHWC'; handkit feeds NCHW"),
    ({"input_size": "16x16"}, r"graph input 'images' has shape \['batch', 3, 16, 24\].*input_size 16x16"),
    ({"outputs": '{"kp3d_norm": "j"}'}, r"graph outputs \['kp3d_norm', 'heatmaps'\] differ from its metadata"),
    ({"inputs": '{"rgb": {}}'}, r"unreadable metadata"),
])
def test_reader_names_the_file_and_the_key(tmp_path, changes, message):
    path = write_graph(tmp_path / "g.onnx", pose_meta(**changes))
    with pytest.raises(ValueError, match=r"^backend\.pose: .*" + message):
        read(path)


def test_explicit_settings_must_agree(tmp_path):
    path = write_graph(tmp_path / "g.onnx", pose_meta())
    with pytest.raises(ValueError, match=r"g\.onnx: metadata crop_enlarge='1\.2' contradicts the configured "
                                         r"crop_enlarge=1\.5"):
        read(path, expect={"crop_enlarge": 1.5})
    with pytest.raises(ValueError, match=r"canonical_side='none' contradicts the configured canonical_side='right'"):
        read(path, expect={"canonical_side": "right"})
    with pytest.raises(ValueError, match=r"has no 'fusion' to check"):
        read(path, expect={"fusion": "rgb"})


def test_normalisation_and_numbers_are_checked(tmp_path):
    other = InputSpec(("R", "G", "B"), "uint8 / 255", (0.5, 0.5, 0.5), (0.5, 0.5, 0.5))
    meta = graph_metadata("pose3d", "Pose3DNet", (16, 24), {"images": other}, {"kp3d_norm": "", "heatmaps": ""},
                          SETTINGS | {"crop_enlarge": "wide"})
    got = read(write_graph(tmp_path / "g.onnx", meta))
    with pytest.raises(ValueError, match=r"g\.onnx: input 'images' expects channels \['R', 'G', 'B'\] with mean "
                                         r"\[0\.5, 0\.5, 0\.5\].*handkit's preprocessing makes"):
        got.check_input("images", imagenet_input())
    with pytest.raises(ValueError, match=r"g\.onnx: metadata crop_enlarge='wide' is not a finite number"):
        got.number("crop_enlarge", 1, 4)
    with pytest.raises(ValueError, match=r"g\.onnx: input_size 16x24: handkit's capture chain feeds square inputs"):
        got.square_size()
    with pytest.raises(ValueError, match="not pose3d metadata keys"):
        graph_metadata("pose3d", "Pose3DNet", (16, 24), {}, {}, {"fusion": "rgb"})
    with pytest.raises(FileNotFoundError, match=r"backend\.pose: .*missing\.onnx not found"):
        onnx_session(tmp_path / "missing.onnx", "backend.pose")



@pytest.mark.parametrize(("changes", "message"), [
    ({"crop_enlarge": "1e30"}, r"metadata crop_enlarge='1e30' is not a number in \[1, 4\]"),
    ({"heatmap_stride": "0"}, r"metadata heatmap_stride='0' is not an integer in \[1, 16\]"),
    ({"heatmap_stride": "2.5"}, r"metadata heatmap_stride='2.5' is not an integer"),
])
def test_finite_but_absurd_pose_metadata_is_refused_when_the_estimator_loads(tmp_path, changes, message):
    from handkit.capture.estimators import load_estimator

    size = (16, 16)
    meta = graph_metadata("pose3d", "Pose3DNet", size, {"images": imagenet_input()},
                          {"kp3d_norm": "joints", "heatmaps": "maps"}, SETTINGS)
    path = write_graph(tmp_path / "g.onnx", {**meta, **changes}, size=size)
    with pytest.raises(ValueError, match=r"^backend\.pose: .*g\.onnx: " + message):
        load_estimator(path, what="backend.pose")
