"""ONNX export of the detectors with in-graph decoding: ONNX Runtime agrees with PyTorch, the
HandDetNet graph has no corner head, files are written atomically, ``handkit-export`` works from a
model config and from a run checkpoint."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch
import yaml
from torch import nn

from handkit.cli.export import main as export_main
from handkit.export import DetectorWithDecoding, export_onnx
from handkit.models import create_model, list_models
from handkit.onnx_metadata import DETECTOR_CLASSES, imagenet_input, read_metadata
from handkit.outputs import LEDGER, OutputError

DETECTORS = {"centernet": 1, "handdetnet": 1, "duhandlocnet": 2}  # name -> num_classes tested
TINY = {"width": 0.25, "head_channels": 16, "input_size": 64}
#: the FK and handedness settings have no code defaults (conf/model/duhandlocnet.yaml holds them)
TINY_BODY = {"body_backbone": "resnet18", "body_width": 0.25, "body_channels": 16,
             "fk_ratio": 0.3, "gate_px": 64.0, "body_beta": 100.0}
K = 10


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """Tiny graphs run fastest on one thread (two threads thrash when the cores are shared)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def tiny(name: str, num_classes: int = 1) -> nn.Module:
    torch.manual_seed(0)
    body = TINY_BODY if name == "duhandlocnet" else {}
    model = create_model(name, num_classes=num_classes, **TINY, **body)
    if name == "duhandlocnet":
        # SimpleBaseline's N(0, 0.001) init gives flat body heatmaps: both FK hand points sit at
        # the image centre and every side is a distance tie. Kaiming weights spread them apart.
        for m in model.body_net.head.modules():
            if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)):
                nn.init.kaiming_normal_(m.weight)
    return model


def run_onnx(path, images: torch.Tensor) -> dict[str, np.ndarray]:
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1  # no spinning threads on the shared test machine
    session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    names = [o.name for o in session.get_outputs()]
    return dict(zip(names, session.run(None, {"images": images.numpy()})))


def assert_same_detections(got: dict[str, np.ndarray], ref: dict[str, torch.Tensor]) -> None:
    """Equal on the real peaks (score > 0): ranks beyond them are zero-score ties in any order."""
    scores = ref["scores"]
    peak = scores > 0
    assert peak[:, :3].all(), "fewer than 3 peaks: the comparison would be vacuous"
    gaps = (scores[:, :-1] - scores[:, 1:])[peak[:, 1:]]
    assert gaps.min() > 1e-5, "near-tied peaks: their order is not defined"
    for name in ("boxes", "scores"):
        assert np.allclose(got[name][peak.numpy()], ref[name][peak].numpy(), atol=1e-4), name
    for name in ("classes", "sides"):
        if name in ref:
            assert got[name].dtype == np.int64
            assert np.array_equal(got[name][peak.numpy()], ref[name][peak].numpy()), name


def test_all_detectors_covered():
    assert set(DETECTORS) <= set(list_models())


@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> dict[str, tuple[nn.Module, Path]]:
    """Each detector (exported from training mode) and its ONNX file at 64x64, k = K."""
    folder = tmp_path_factory.mktemp("onnx")
    torch.manual_seed(0)  # the weights decide the peaks' spacing: fixed, not whatever earlier tests left
    models = {name: tiny(name, num_classes).train() for name, num_classes in DETECTORS.items()}
    paths = {name: export_onnx(model, folder / f"{name}.onnx", 64, k=K) for name, model in models.items()}
    # no temporaries left over; the folder's output ledger lists the files
    assert sorted(p.name for p in folder.iterdir() if p.name != LEDGER) == sorted(p.name for p in paths.values())
    return {name: (models[name], paths[name]) for name in DETECTORS}


@pytest.mark.parametrize("name", DETECTORS)
def test_onnx_runtime_matches_pytorch(name, exported):
    model, path = exported[name]
    assert model.training  # export_onnx restores the caller's mode
    images = torch.randn(2, 3, 64, 64, generator=torch.Generator().manual_seed(1))  # exported at batch 1
    got = run_onnx(path, images)
    wrapper = DetectorWithDecoding(model.eval(), k=K)
    with torch.no_grad():
        ref = dict(zip(wrapper.output_names, wrapper(images)))
    expected = ["boxes", "scores", "classes"] + (["sides", "hand_points"] if name == "duhandlocnet" else [])
    assert list(got) == expected == list(ref)
    assert got["boxes"].shape == (2, K, 4) and got["scores"].shape == (2, K)
    assert_same_detections(got, ref)
    if name == "duhandlocnet":
        assert got["hand_points"].shape == (2, 2, 2)
        apart = (ref["hand_points"][:, 0] - ref["hand_points"][:, 1]).norm(dim=-1)
        assert apart.min() > 2.0  # the FK points are distinct: sides are no distance ties
        assert np.allclose(got["hand_points"], ref["hand_points"].numpy(), atol=1e-4)
        assert set(np.unique(got["sides"])) <= {-1, 0, 1}
    graph = onnx.load(path)
    assert {"MaxPool", "TopK", "GatherElements"} <= {n.op_type for n in graph.graph.node}  # decoding in-graph
    meta = read_metadata(ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]), path, "detection", name)
    assert (meta.network, meta.input_size, meta.outputs) == (type(model).__name__, (64, 64), tuple(expected))
    assert meta.values["k"] == str(K) and meta.values["stride"] == "4" and meta.values["fusion"] == "rgb"
    assert meta.names("classes") == DETECTOR_CLASSES[DETECTORS[name]] and meta.inputs["images"] == imagenet_input()


def test_handdetnet_graph_has_no_corner_head(exported):
    hand, base = onnx.load(exported["handdetnet"][1]), onnx.load(exported["centernet"][1])
    assert not [i.name for i in hand.graph.initializer if "corner" in i.name]
    assert not [n.name for n in hand.graph.node if "corner" in n.name]

    def convs(graph: onnx.ModelProto) -> int:
        return sum(n.op_type == "Conv" for n in graph.graph.node)

    def weights(graph: onnx.ModelProto) -> int:
        return sum(int(np.prod(i.dims)) for i in graph.graph.initializer)

    assert convs(hand) == convs(base) > 0
    assert weights(hand) == weights(base)


def test_export_rejects_bad_sizes_and_keeps_old_file(tmp_path):
    target = tmp_path / "model.onnx"
    target.write_bytes(b"previous")
    with pytest.raises(ValueError, match="input_size"):
        export_onnx(tiny("centernet"), target, 48)
    with pytest.raises(ValueError, match="k must be"):
        export_onnx(tiny("centernet"), target, 64, k=0)
    assert target.read_bytes() == b"previous" and len(list(tmp_path.iterdir())) == 1


def test_export_never_overwrites_a_file_it_did_not_write(tmp_path):
    target = tmp_path / "model.onnx"
    target.write_bytes(b"someone else's model")
    with pytest.raises(OutputError, match="--force"):
        export_onnx(tiny("centernet"), target, 64)
    assert target.read_bytes() == b"someone else's model"
    export_onnx(tiny("centernet"), target, 64, force=True)
    export_onnx(tiny("centernet"), target, 64)  # now it is handkit's own output
    assert onnx.load(target).graph.node


def test_capture_detector_runs_the_exported_input_size(tmp_path):
    """A detector trained at 64 px and exported at 96 x 96: the capture detector letterboxes frames
    into the graph's 96 px (its metadata), not the model's 64, and maps the boxes back to the frame."""
    from handkit.capture.estimators import detector_input, load_detector
    from handkit.data.fusion import RGBDFusion
    from handkit.data.transforms import letterbox_affine, to_tensor_image, warp_boxes

    model = tiny("centernet").eval()
    path = export_onnx(model, tmp_path / "wide.onnx", 96, k=K)
    detector = load_detector(path, score_threshold=0.0)
    assert detector.input_size == 96 and model.input_size == 64
    seen, run = [], detector._run
    detector._run = lambda x: (seen.append(x.shape), run(x))[1]
    rgb = np.random.default_rng(0).integers(0, 256, (60, 120, 3), np.uint8)
    boxes, scores, sides = detector.detect(rgb)
    assert seen == [(1, 3, 96, 96)] and len(boxes) == K and set(sides) == {-1}
    # the same network run by PyTorch on the frame letterboxed into 96 px, its boxes mapped back
    affine = letterbox_affine(120, 60, 96)
    image = torch.from_numpy(to_tensor_image(detector_input(rgb, None, affine, 96, RGBDFusion()))[None])
    wrapper = DetectorWithDecoding(model, k=K)
    with torch.no_grad():
        ref = dict(zip(wrapper.output_names, wrapper(image)))
    np.testing.assert_allclose(scores, ref["scores"][0].numpy(), atol=1e-5)
    inverse = np.linalg.inv(np.vstack([affine, [0.0, 0.0, 1.0]]))[:2]
    np.testing.assert_allclose(boxes, warp_boxes(inverse, ref["boxes"][0].numpy()), atol=1e-3)  # frame px


TINY_OVERRIDES = ["experiment=det_centernet", "preset=cpu", "data.input_size=64", "model.head_channels=8"]


def test_cli_from_config(tmp_path, capsys):
    out = tmp_path / "sub" / "centernet.onnx"
    assert export_main([*TINY_OVERRIDES, "--out", str(out), "--k", "7"]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    got = run_onnx(out, torch.zeros(1, 3, 64, 64))
    assert got["boxes"].shape == (1, 7, 4) and list(got) == ["boxes", "scores", "classes"]


def test_cli_from_checkpoint_loads_the_run_weights(tmp_path):
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    model_cfg = {"_target_": "handkit.models.create_model", "name": "handdetnet", "num_classes": 2, **TINY}
    (run / "config.yaml").write_text(yaml.safe_dump({"model": model_cfg}))
    trained = tiny("handdetnet", 2)
    with torch.no_grad():  # weights no fresh model has: a random-init export would not match
        trained.center_head[-1].bias.copy_(torch.tensor([0.5, -1.0]))
        trained.size_head[-1].weight.mul_(3.0)
    ckpt = run / "checkpoints" / "last.ckpt"
    torch.save({"state_dict": {f"model.{k}": v for k, v in trained.state_dict().items()}, "epoch": 3}, ckpt)
    assert export_main([f"ckpt_path={ckpt}", "--k", str(K)]) == 0
    images = torch.randn(1, 3, 64, 64, generator=torch.Generator().manual_seed(2))
    got = run_onnx(ckpt.with_suffix(".onnx"), images)
    wrapper = DetectorWithDecoding(trained.eval(), k=K)
    with torch.no_grad():
        ref = dict(zip(wrapper.output_names, wrapper(images)))
    assert_same_detections(got, ref)

    torch.save({"state_dict": {"other.weight": torch.zeros(1)}}, ckpt)
    with pytest.raises(KeyError, match="model"):
        export_main([f"ckpt_path={ckpt}"])
    with pytest.raises(SystemExit):
        export_main([f"ckpt_path={ckpt}", "preset=cpu"])
