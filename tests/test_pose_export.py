"""3DHandPoseNet exports to ONNX (its FC pooling is a plain average pool at divisible sizes),
ONNX Runtime matches PyTorch at any batch size, and the graph's metadata carries the crop the
capture estimator applies."""

from __future__ import annotations

import cv2
import numpy as np
import onnx
import pytest
import torch
import torch.nn.functional as F
from omegaconf import OmegaConf

from handkit.capture.estimators import load_estimator
from handkit.config import compose_config
from handkit.export import POSE_SCALING, export_pose_onnx
from handkit.models import create_model
from handkit.onnx_metadata import imagenet_input, read_metadata


def _model(experiment: str):
    cfg = compose_config("train", [f"experiment={experiment}", "preset=cpu"])
    model = OmegaConf.to_container(cfg.model, resolve=True)
    torch.manual_seed(0)
    return create_model(**{k: v for k, v in model.items() if k != "_target_"}).eval(), int(cfg.data.input_size)


def test_fc_pooling_is_adaptive_pooling():
    net, _ = _model("pose3d_full")
    x = torch.randn(2, 5, 16, 16)
    torch.testing.assert_close(net._flatten(x), F.adaptive_avg_pool2d(x, net.fc_grid).flatten(1))
    odd = torch.randn(2, 5, 13, 13)  # not divisible: the adaptive pool itself
    torch.testing.assert_close(net._flatten(odd), F.adaptive_avg_pool2d(odd, net.fc_grid).flatten(1))


@pytest.mark.parametrize("experiment", ["pose3d_full", "pose3d_baseline"])
def test_onnx_runtime_matches_pytorch(experiment, tmp_path):
    import onnxruntime as ort

    net, size = _model(experiment)
    crop = {"crop_enlarge": 1.2, "scale_bone": "middle_mcp_pip", "canonical_side": None}
    path = export_pose_onnx(net, tmp_path / "pose.onnx", size, crop=crop)
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    meta = read_metadata(session, path, "pose3d", "pose", expect=crop | {"heatmap_stride": 4})
    assert (meta.network, meta.input_size, meta.outputs) == ("Pose3DNet", (size, size), ("kp3d_norm", "heatmaps"))
    assert meta.inputs["images"] == imagenet_input(scaling=POSE_SCALING)
    x = torch.randn(3, 3, size, size)  # exported at batch 1: the batch axis is dynamic
    with torch.no_grad():
        out = net(x)
    kp3d, heat = session.run(None, {"images": x.numpy()})
    np.testing.assert_allclose(kp3d, out["kp3d_norm"].numpy(), atol=1e-4)
    np.testing.assert_allclose(heat, out["heatmaps"][-1].numpy(), atol=1e-4)
    with pytest.raises(ValueError, match="multiple of"):
        export_pose_onnx(net, tmp_path / "bad.onnx", size + 4)


def test_exported_pose_graph_drives_the_capture_estimator(tmp_path):
    """handkit-export of a pose run -> load_estimator(.onnx) crops and scores as the checkpoint does."""
    from handkit.cli.export import main as export_main
    from handkit.data.synth import generate_dataset
    from tests.conftest import compose_config as run_config

    cfg = run_config("train", ["experiment=pose3d_full", "preset=cpu", "data.input_size=64", "data.crop_enlarge=1.4",
                               f"data.root={tmp_path / 'none'}"], tmp_path / "run")
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    torch.manual_seed(0)
    net = create_model(**{k: v for k, v in OmegaConf.to_container(cfg.model, resolve=True).items() if k != "_target_"})
    torch.save({"state_dict": {f"model.{k}": v for k, v in net.state_dict().items()}}, run / "checkpoints" / "last.ckpt")
    ckpt = run / "checkpoints" / "last.ckpt"
    assert export_main([f"ckpt_path={ckpt}"]) == 0
    torch_est, onnx_est = load_estimator(ckpt), load_estimator(ckpt.with_suffix(".onnx"))
    for key in ("input_size", "heatmap_stride", "crop_enlarge", "scale_bone", "canonical_side"):
        assert getattr(onnx_est, key) == getattr(torch_est, key), key
    assert (onnx_est.crop_enlarge, onnx_est.canonical_side) == (1.4, "right")  # the run's, not a default
    data = generate_dataset(tmp_path / "crops", n=4, seed=1, kind="crops", image_size=64, progress=False)
    rgb = np.ascontiguousarray(cv2.imread(str(next((data / "images").rglob("*.png"))))[..., ::-1])  # a hand crop, RGB
    boxes, sides = np.array([[8.0, 8.0, 56.0, 56.0], [4.0, 10.0, 40.0, 50.0]]), ["right", "left"]
    a, b = torch_est.estimate(rgb, boxes, sides), onnx_est.estimate(rgb, boxes, sides)
    np.testing.assert_allclose(b[0], a[0], atol=1e-3)  # mm
    np.testing.assert_allclose(b[1], a[1], atol=1e-6)  # heatmap-argmax px
    # a graph lacking one crop setting (exported without them, or edited) is refused by name
    graph = onnx.load(str(ckpt.with_suffix(".onnx")))
    kept = [p for p in graph.metadata_props if p.key != "canonical_side"]
    del graph.metadata_props[:]
    graph.metadata_props.extend(kept)
    onnx.save(graph, str(tmp_path / "old.onnx"))
    with pytest.raises(ValueError, match=r"^pose checkpoint: .*old\.onnx: the handkit metadata lacks 'canonical_side'"):
        load_estimator(tmp_path / "old.onnx")
    with pytest.raises(SystemExit):  # a pose net exports at its own crop size only
        export_main([f"ckpt_path={ckpt}", "--input-size", "128", "--out", str(tmp_path / "x.onnx")])
